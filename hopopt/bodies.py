"""Built-in bodies: analytic shapes, a generated Itokawa-like body, and the real Gaskell Itokawa model."""

from __future__ import annotations

import logging
from functools import lru_cache
from pathlib import Path

import numpy as np
import trimesh
from scipy import optimize

from ._validate import positive
from .body import Body
from .data import data_dir

log = logging.getLogger(__name__)

#: Itokawa's published figures (Fujiwara et al. 2006; Gaskell model volume).
ITOKAWA_DENSITY = 1950.0  # kg/m^3
ITOKAWA_PERIOD = 12.132 * 3600.0  # s

_ITOKAWA_FILES = {
    "full": "itokawa_gaskell64q_m.obj",
    "4k": "itokawa_gaskell64q_dec4k_m.obj",
    "1k": "itokawa_gaskell64q_dec1k_m.obj",
}


def sphere(radius: float = 100.0, subdivisions: int = 3, *, density: float = 2000.0,
           rotation_period: float = float("inf")) -> Body:
    """Icosphere of circumscribed ``radius`` [m] (vertices on the sphere), 20 * 4**subdivisions facets."""
    radius = positive(radius, "radius", "m")
    mesh = trimesh.creation.icosphere(subdivisions=int(subdivisions), radius=radius)
    return Body(mesh, density, rotation_period, name=f"sphere{radius:g}m")


def ellipsoid(a: float, b: float, c: float, subdivisions: int = 3, *, density: float = 2000.0,
              rotation_period: float = float("inf")) -> Body:
    """Triaxial ellipsoid with semi-axes ``a``, ``b``, ``c`` [m] along x, y, z (vertices on the surface)."""
    axes = np.array([positive(a, "a", "m"), positive(b, "b", "m"), positive(c, "c", "m")])
    mesh = trimesh.creation.icosphere(subdivisions=int(subdivisions), radius=1.0)
    mesh = trimesh.Trimesh(mesh.vertices * axes, mesh.faces, process=False)
    return Body(mesh, density, rotation_period, name=f"ellipsoid{a:g}x{b:g}x{c:g}m")


def cube(side: float = 100.0, *, density: float = 2000.0, rotation_period: float = float("inf")) -> Body:
    """Cube of edge ``side`` [m] centred on the origin, 12 facets."""
    side = positive(side, "side", "m")
    mesh = trimesh.creation.box(extents=(side, side, side))
    return Body(mesh, density, rotation_period, name=f"cube{side:g}m")


def itokawa(path=None, resolution: str = "full", *, density: float = ITOKAWA_DENSITY,
            rotation_period: float = ITOKAWA_PERIOD) -> Body:
    """The Gaskell Itokawa shape model (Q=64, metres) from ``$HOPOPT_DATA/itokawa/``.

    Parameters
    ----------
    path : str or Path, optional
        An explicit file; default ``$HOPOPT_DATA/itokawa/<file for resolution>``.
    resolution : {"full", "4k", "1k"}
        49,152 facets, or the 4,000 / 1,000-facet decimations (tests only).

    Raises
    ------
    FileNotFoundError
        When the file is absent; the message names the file expected.
    """
    if resolution not in _ITOKAWA_FILES:
        raise ValueError(f"resolution={resolution!r}: use one of {sorted(_ITOKAWA_FILES)}")
    p = Path(path) if path is not None else data_dir() / "itokawa" / _ITOKAWA_FILES[resolution]
    if not p.exists():
        where = ("" if path is not None else
                 f" Expected {_ITOKAWA_FILES[resolution]} under $HOPOPT_DATA/itokawa/ (default ../shared/data "
                 "beside the repo).")
        raise FileNotFoundError(
            f"Itokawa shape model not found at {p}.{where} The Gaskell Itokawa shape model is public NASA "
            "PDS data (HAY-A-AMICA-5-ITOKAWASHAPE-V1.0, ver64q; OBJ, .tab plate or ICQ files are read). "
            "hopopt.bodies.itokawa_like() needs no data file.")
    return Body.from_file(p, density=density, rotation_period=rotation_period, units="m",
                          name=f"itokawa_{resolution}")


# ---------------------------------------------------------------------------------------------
# A generated Itokawa-like body (no data file needed)
# ---------------------------------------------------------------------------------------------

#: Itokawa's published overall dimensions [m] (Fujiwara et al. 2006, Science 312, 1330) and volume [m^3].
ITOKAWA_DIMENSIONS = (535.0, 294.0, 209.0)
ITOKAWA_VOLUME = 1.84e7

# Two superellipsoid lobes, semi-axes as fractions of the overall dimensions (L, W, H): the body lobe
# touches the -x end, the head lobe the +x end (as in the Gaskell model's frame); both contain the
# ray origin, which lies in their overlap (the neck).
_LIKE_BODY_LOBE = (185.0 / 535.0, 0.5, 0.5)
_LIKE_HEAD_LOBE = (105.0 / 535.0, 110.0 / 294.0, 85.0 / 209.0)
#: sharpness k of the log-sum-exp smooth union (larger: sharper neck)
_LIKE_SHARPNESS = 15.0
#: superellipsoid exponent that gives Itokawa's volume at Itokawa's dimensions (solved again at run time)
_LIKE_EXPONENT_GUESS = 2.3997581849687
_LIKE_EXPONENT_RANGE = (1.5, 8.0)
_BISECTION_STEPS = 44  # 2e3 m / 2**44 ~ 1e-10 m


def _lobes(dims: np.ndarray) -> list[tuple[np.ndarray, np.ndarray]]:
    """(centre (3,), semi-axes (3,)) [m] of the body and head lobes for overall dimensions ``dims``."""
    body = np.array(_LIKE_BODY_LOBE) * dims
    head = np.array(_LIKE_HEAD_LOBE) * dims
    return [(np.array([-dims[0] / 2 + body[0], 0.0, 0.0]), body),
            (np.array([dims[0] / 2 - head[0], 0.0, 0.0]), head)]


def _smooth_union(points: np.ndarray, lobes, exponent: float, sharpness: float) -> np.ndarray:
    """Implicit function (n,) of the smooth union of superellipsoids: < 0 inside, > 0 outside.

    Each lobe's function ``||(p - c) / a||_exponent - 1`` is convex, and the log-sum-exp soft
    minimum has positive weights, so along any ray from a point inside every lobe the union's
    function increases wherever it vanishes: the surface is star-shaped from that point.
    """
    f = np.stack([(np.abs((points - c) / a) ** exponent).sum(-1) ** (1.0 / exponent) - 1.0 for c, a in lobes])
    fmin = f.min(0)
    return fmin - np.log(np.exp(-sharpness * (f - fmin)).sum(0)) / sharpness


def _signed_volume(vertices: np.ndarray, faces: np.ndarray) -> float:
    a, b, c = (vertices[faces[:, i]] for i in range(3))
    return float(np.einsum("ij,ij->i", a, np.cross(b, c)).sum() / 6.0)


def _star_mesh(sphere: trimesh.Trimesh, dims: np.ndarray, exponent: float) -> np.ndarray:
    """Vertices (nv, 3) [m] of ``sphere``'s connectivity placed on the two-lobe surface, bounding box = dims."""
    lobes = _lobes(dims)
    (c1, a1), (c2, a2) = lobes
    # ray origin: middle of the lobes' overlap on the x axis (inside both lobes)
    origin = np.array([0.5 * ((c2[0] - a2[0]) + (c1[0] + a1[0])), 0.0, 0.0])
    # directions towards an ellipsoid with the overall dimensions: spreads vertices along the long axis
    d = sphere.vertices * (dims / 2.0) - origin
    d /= np.linalg.norm(d, axis=1)[:, None]
    lo = np.zeros(len(d))
    hi = np.full(len(d), 2.0 * float(np.linalg.norm(dims)))  # beyond both lobes' boxes (+ blend growth)
    for _ in range(_BISECTION_STEPS):
        mid = 0.5 * (lo + hi)
        inside = _smooth_union(origin + mid[:, None] * d, lobes, exponent, _LIKE_SHARPNESS) < 0.0
        lo = np.where(inside, mid, lo)
        hi = np.where(inside, hi, mid)
    v = origin + (0.5 * (lo + hi))[:, None] * d
    lo_b, hi_b = v.min(0), v.max(0)
    return (v - 0.5 * (lo_b + hi_b)) * (dims / (hi_b - lo_b))  # bounding box exactly dims, centred


@lru_cache(maxsize=8)
def _itokawa_like_mesh(subdivisions: int, dims: tuple, volume: float) -> tuple[np.ndarray, np.ndarray]:
    sphere = trimesh.creation.icosphere(subdivisions=subdivisions, radius=1.0)
    faces = np.ascontiguousarray(sphere.faces, dtype=np.int64)
    dims_a = np.asarray(dims, dtype=float)

    def mesh_and_excess(p):
        v = _star_mesh(sphere, dims_a, p)
        return v, _signed_volume(v, faces) / volume - 1.0

    # secant on the exponent from the stored guess (1 mesh for the defaults, 3-5 otherwise)
    lo, hi = _LIKE_EXPONENT_RANGE
    p1 = _LIKE_EXPONENT_GUESS
    v, e1 = mesh_and_excess(p1)
    if abs(e1) >= 1e-10:
        p0, e0 = p1, e1
        p1 = p0 * 1.001
        v, e1 = mesh_and_excess(p1)
    for _ in range(20):
        if abs(e1) < 1e-10 or e1 == e0:
            break
        p0, p1, e0 = p1, p1 - e1 * (p1 - p0) / (e1 - e0), e1
        if not lo <= p1 <= hi:
            break
        v, e1 = mesh_and_excess(p1)
    if not (lo <= p1 <= hi and abs(e1) < 1e-10):  # far from the guess (other figures): bracket and bisect
        e_lo, e_hi = mesh_and_excess(lo)[1], mesh_and_excess(hi)[1]
        if not (e_lo < 0.0 < e_hi):
            box = float(np.prod(dims_a))
            raise ValueError(
                f"volume={volume:.4g} m^3 cannot be reached with dimensions={dims} m by the two-lobe shape: "
                f"reachable {(e_lo + 1) * volume:.4g} .. {(e_hi + 1) * volume:.4g} m^3 "
                f"({(e_lo + 1) * volume / box:.2f} .. {(e_hi + 1) * volume / box:.2f} of the bounding box)")
        p1 = optimize.brentq(lambda p: mesh_and_excess(p)[1], lo, hi, xtol=1e-13, rtol=1e-13)
        v, e1 = mesh_and_excess(p1)
    log.debug("itokawa_like: subdivisions=%d exponent=%.13f volume error %.2e", subdivisions, p1, e1)
    v = v - trimesh.Trimesh(v, faces, process=False).center_mass  # origin at the centre of mass
    v.setflags(write=False)
    faces.setflags(write=False)
    return v, faces


def itokawa_like(subdivisions: int = 4, *, dimensions=ITOKAWA_DIMENSIONS, volume: float = ITOKAWA_VOLUME,
                 density: float = ITOKAWA_DENSITY, rotation_period: float = ITOKAWA_PERIOD) -> Body:
    """A generated bilobed ("sea otter") body with Itokawa's published figures; needs no data file.

    A larger body lobe (towards -x) and a smaller head lobe (towards +x), two superellipsoids joined
    by a smooth (log-sum-exp) union with a neck between them. The vertices of an icosphere are put
    on that surface by bisection along rays from a point in the neck (the surface is star-shaped from
    there, so the mesh is closed, consistently wound, genus 0 and never folds). The bounding box is
    then scaled to ``dimensions`` exactly, the lobes' superellipsoid exponent is solved so that the
    enclosed volume is ``volume`` (to 1e-9), and the mesh is translated so that the centre of mass is
    the origin. The shape is mirror-symmetric in y and z, so x, y, z are its principal axes (long
    axis x, spin axis z = shortest axis). Deterministic, about 0.2 s on first use, then cached.

    Parameters
    ----------
    subdivisions : int
        Icosphere subdivisions: 20 * 4**subdivisions facets (4 -> 5,120 facets, 2,562 vertices).
    dimensions : (3,) float [m]
        Bounding box along x, y, z; default Itokawa's 535 x 294 x 209 m (Fujiwara et al. 2006).
    volume : float [m^3]
        Default 1.84e7 m^3 (Fujiwara et al. 2006); with the default density the mass is 3.59e10 kg.
    density : float [kg/m^3]
        Default 1950 kg/m^3.
    rotation_period : float [s]
        Default 12.132 h.

    Returns
    -------
    Body
        Named ``"itokawa_like"``. ``data/itokawa_like.obj`` in the repository is this mesh for the
        defaults (see :func:`write_builtin_shapes`).

    Examples
    --------
    >>> from hopopt import bodies
    >>> b = bodies.itokawa_like()
    >>> len(b.mesh.faces), [round(float(e), 3) for e in b.mesh.extents]
    (5120, [535.0, 294.0, 209.0])
    """
    try:
        subdivisions = int(subdivisions)
    except (TypeError, ValueError):
        raise ValueError(f"subdivisions must be an integer in 1..7, got {subdivisions!r}") from None
    if not 1 <= subdivisions <= 7:
        raise ValueError(f"subdivisions must be in 1..7 (20 * 4**n facets), got {subdivisions!r}")
    dims = np.asarray(dimensions, dtype=float)
    if dims.shape != (3,):
        raise ValueError(f"dimensions must be 3 lengths (x, y, z) [m], got {dimensions!r}")
    dims = tuple(positive(d, f"dimensions[{i}]", "m") for i, d in enumerate(dims))
    if not dims[0] >= dims[1] >= dims[2]:
        raise ValueError(f"dimensions must be ordered x >= y >= z (long axis x, spin axis z), got {dimensions!r}")
    volume = positive(volume, "volume", "m^3")
    v, f = _itokawa_like_mesh(subdivisions, dims, volume)
    mesh = trimesh.Trimesh(v.copy(), f.copy(), process=False)
    return Body(mesh, density, rotation_period, name="itokawa_like")


def _obj_text(vertices: np.ndarray, faces: np.ndarray, header: str) -> str:
    lines = [f"# {h}" for h in header.splitlines()]
    v = np.round(np.asarray(vertices, dtype=float), 6) + 0.0  # no "-0.000000"
    lines += [f"v {x:.6f} {y:.6f} {z:.6f}" for x, y, z in v]
    lines += [f"f {i} {j} {k}" for i, j, k in (np.asarray(faces) + 1)]
    return "\n".join(lines) + "\n"


def write_builtin_shapes(folder) -> list[Path]:
    """Write the generated built-in shapes as OBJ files (metres, 1-based ``f i j k``) into ``folder``.

    Currently ``itokawa_like.obj`` (defaults of :func:`itokawa_like`). The repository's ``data/`` holds
    the output, regenerated with ``python -m hopopt.io`` (a test checks that it matches).

    Returns
    -------
    list of Path
        The files written.
    """
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    b = itokawa_like()
    m = b.mesh
    header = (
        "itokawa_like: generated by hopopt.bodies.itokawa_like() (python -m hopopt.io); units: metres\n"
        "bilobed smooth union of two superellipsoids scaled to Itokawa's published figures\n"
        f"{len(m.vertices)} vertices, {len(m.faces)} facets; bounding box "
        f"{m.extents[0]:.3f} x {m.extents[1]:.3f} x {m.extents[2]:.3f} m; volume {m.volume:.6e} m^3; "
        "origin at the centre of mass")
    path = folder / "itokawa_like.obj"
    path.write_text(_obj_text(m.vertices, m.faces, header))
    log.info("wrote %s", path)
    return [path]

