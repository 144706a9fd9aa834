"""Surface queries (hopopt.geometry): exact closest points and the arc-clearance minimum."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from hopopt import bodies
from hopopt.geometry import SurfaceQuery, min_signed_height


@pytest.fixture(scope="module")
def like():
    return bodies.itokawa_like()


def _reference_distance(mesh, p):
    _, d, _ = trimesh.proximity.closest_point(mesh, p)
    return d


def test_closest_matches_trimesh_at_all_heights(like):
    rng = np.random.default_rng(3)
    s, _ = like.sample_surface(300, seed=5)
    n = s / np.linalg.norm(s, axis=1)[:, None]
    p = s + n * rng.uniform(-40, 150, len(s))[:, None]
    q, d, f = like.surface.closest(p)
    np.testing.assert_allclose(d, _reference_distance(like.mesh, p), atol=1e-9)
    # the returned facet holds the returned point
    tri = like.mesh.triangles[f]
    assert np.abs(np.einsum("ij,ij->i", q - tri[:, 0], like.mesh.face_normals[f])).max() < 1e-9


def test_large_facets_get_extra_search_points():
    # a box whose top face stays two big triangles while the rest is finely subdivided
    box = trimesh.creation.box(extents=(100.0, 100.0, 100.0))
    top = np.flatnonzero(box.triangles_center[:, 2] > 49.0)
    rest = np.setdiff1d(np.arange(len(box.faces)), top)
    v, f = box.vertices, box.faces
    for _ in range(4):
        keep = np.flatnonzero(np.isin(np.arange(len(f)), rest))
        v, f = trimesh.remesh.subdivide(v, f, face_index=keep)
        rest = np.flatnonzero(np.abs(trimesh.Trimesh(v, f, process=False).triangles_center[:, 2] - 50.0) > 1e-9)
    mesh = trimesh.Trimesh(v, f, process=False)
    sq = SurfaceQuery(mesh)
    rho = np.linalg.norm(sq.tri - sq.centroids[:, None], axis=2).max(1)
    assert len(sq._spts) > len(sq.tri)  # the big facets are represented by sub-facet centroids
    assert sq.circum < 0.5 * rho.max()  # so the exactness bound is set by typical facets
    rng = np.random.default_rng(0)
    p = np.column_stack([rng.uniform(-60, 60, 400), rng.uniform(-60, 60, 400), rng.uniform(30, 80, 400)])
    _, d, _ = sq.closest(p)
    np.testing.assert_allclose(d, _reference_distance(mesh, p), atol=1e-9)


@pytest.mark.parametrize("seed", range(6))
def test_min_signed_height_equals_the_minimum_of_signed_heights(like, seed):
    rng = np.random.default_rng(seed)
    a, b = like.sample_surface(2, seed=100 + seed)[0]
    t = np.linspace(0, 1, 300)[:, None]
    up = (a + b) / np.linalg.norm(a + b)
    lift = rng.uniform(-40, 90)  # negative: the arc dives through the body
    pts = a + (b - a) * t + lift * np.sin(np.pi * t) * up
    pts = pts[5:-5]  # away from the two surface end points
    h, _ = like.surface.signed_height(pts)
    m, i = min_signed_height(like.surface, pts)
    assert m == pytest.approx(h.min(), abs=1e-9)
    assert h[i] == pytest.approx(m, abs=1e-9)
