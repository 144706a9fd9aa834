"""The planning-speed field (hopopt.gravity.fast): accuracy against the exact polyhedral field,
internal consistency (tensor and potential against finite differences), exactness at theta = 0,
and the documented handling of bad input."""

from __future__ import annotations

import math

import numpy as np
import pytest

from hopopt import bodies
from hopopt.gravity import GravityComparison, compare
from hopopt.gravity.fast import DEFAULT_EPS, DEFAULT_ORDER, DEFAULT_THETA, FastGravity

SHELL_N = 2000


def shell_points(body, n=SHELL_N, seed=0, h_max=100.0):
    """Area-weighted surface samples lifted along their facet normal by U(0, h_max) [m]."""
    rng = np.random.default_rng(seed)
    p, f = body.sample_surface(n, seed=seed)
    return p + body.mesh.face_normals[f] * rng.uniform(0.0, h_max, n)[:, None]


def rel(a, b, axis=1):
    return np.linalg.norm(a - b, axis=axis) / np.linalg.norm(b, axis=axis)


@pytest.fixture(scope="session")
def full_shell(itokawa_full):
    """2,000 shell points on the full model and their exact field (computed once per session)."""
    pts = shell_points(itokawa_full)
    return pts, itokawa_full.gravity.evaluate(pts, True)


@pytest.fixture(scope="session")
def fast_4k(itokawa_4k):
    return itokawa_4k.with_gravity("fast")


# ------------------------------------------------------------------------------------------ accuracy
def test_shell_error_4k(itokawa_4k, fast_4k):
    pts = shell_points(itokawa_4k, seed=1)
    c = compare(fast_4k, itokawa_4k, pts, tensor=True)
    assert isinstance(c, GravityComparison) and c.n == SHELL_N
    assert c.acc_rel_max <= 1e-2
    assert c.acc_rel_median <= 1e-3
    assert c.pot_rel_max <= 1e-2
    assert c.tensor_rel_median <= 1e-2


@pytest.mark.slow
@pytest.mark.data
def test_shell_error_full(itokawa_full, full_shell):
    pts, ref = full_shell
    fast = itokawa_full.with_gravity("fast")
    ev = fast.evaluate(pts, tensor=True)
    ea = rel(ev.acceleration, ref.acceleration)
    assert ea.max() <= 1e-2, f"max relative acceleration error {ea.max():.2e}"
    assert np.median(ea) <= 1e-3, f"median relative acceleration error {np.median(ea):.2e}"
    eu = np.abs(ev.potential - ref.potential) / np.abs(ref.potential)
    assert eu.max() <= 1e-2
    et = rel(ev.gradient, ref.gradient, axis=(1, 2))
    assert np.median(et) <= 1e-2
    assert fast.gravity.fallbacks == 0  # the whole shell stays on the fast path
    # the tree did the work: far fewer exact facet terms than a full sum
    assert fast.gravity.near_facets < 0.01 * len(itokawa_full.mesh.faces) * len(pts)


@pytest.mark.slow
@pytest.mark.data
def test_looser_settings_fail_the_target(itokawa_full, full_shell):
    """The error targets are not met by accident: a crude tree (monopoles, wide angle) misses them."""
    pts, ref = full_shell
    crude = FastGravity(itokawa_full, theta=0.9, order=0, eps=math.inf)
    ea = rel(crude.evaluate(pts[:500]).acceleration, ref.acceleration[:500])
    assert ea.max() > 1e-2


def test_far_field(itokawa_4k, fast_4k):
    rng = np.random.default_rng(5)
    d = rng.normal(size=(300, 3))
    d /= np.linalg.norm(d, axis=1)[:, None]
    pts = d * rng.uniform(1.3, 30.0, 300)[:, None] * itokawa_4k.radius
    c = compare(fast_4k, itokawa_4k, pts)
    assert c.acc_rel_max <= 2e-3
    assert c.pot_rel_max <= 2e-3


def test_sphere_against_closed_form():
    b = bodies.sphere(100.0, subdivisions=4)
    fast = b.with_gravity("fast")
    rng = np.random.default_rng(2)
    d = rng.normal(size=(200, 3))
    d /= np.linalg.norm(d, axis=1)[:, None]
    pts = d * rng.uniform(102.0, 400.0, 200)[:, None]
    c = compare(fast, b, pts)
    assert c.acc_rel_max <= 1e-3
    g = fast.acceleration(pts)
    gm = b.gm
    r = np.linalg.norm(pts, axis=1)
    # polyhedral sphere vs point mass: the faceting, not the tree, limits this one
    assert np.max(np.abs(np.linalg.norm(g, axis=1) * r**2 / gm - 1)) < 1e-2


@pytest.mark.parametrize("order", [0, 1, 2, 3])
def test_theta_zero_is_exact(itokawa_1k, order):
    rng = np.random.default_rng(3)
    pts = np.vstack([shell_points(itokawa_1k, 300, seed=4), rng.normal(size=(20, 3)) * 2000.0])
    fast = FastGravity(itokawa_1k, theta=0.0, order=order)
    a = fast.evaluate(pts, True)
    e = itokawa_1k.gravity.evaluate(pts, True)
    assert rel(a.acceleration, e.acceleration).max() <= 1e-10
    assert (np.abs(a.potential - e.potential) / np.abs(e.potential)).max() <= 1e-10
    assert rel(a.gradient, e.gradient, axis=(1, 2)).max() <= 1e-10
    assert fast.far_nodes == 0 and fast.near_facets == len(pts) * len(itokawa_1k.mesh.faces)


def test_error_falls_with_theta_and_order(itokawa_1k):
    pts = shell_points(itokawa_1k, 400, seed=6)
    ref = itokawa_1k.gravity.evaluate(pts).acceleration

    def err(**kw):
        return np.median(rel(FastGravity(itokawa_1k, eps=math.inf, leaf_size=4, **kw).evaluate(pts).acceleration,
                             ref))

    assert err(theta=0.3, order=3) < err(theta=0.6, order=3) < err(theta=0.6, order=1)
    assert err(theta=0.6, order=2) < err(theta=0.6, order=0)


# ------------------------------------------------------------------------------------------ consistency
def test_tensor_matches_finite_differences_of_fast_g(fast_4k, itokawa_4k):
    pts = shell_points(itokawa_4k, 100, seed=7) + 0.0
    pts = pts + itokawa_4k.surface_normal(pts) * 1.0  # at least 1 m up: away from the surface's kinks
    h = 1e-3
    ev = fast_4k.evaluate(pts, tensor=True)
    T = np.empty((len(pts), 3, 3))
    for j in range(3):
        d = np.zeros(3)
        d[j] = h
        T[:, :, j] = (fast_4k.acceleration(pts + d) - fast_4k.acceleration(pts - d)) / (2 * h)
    e = rel(T, ev.gradient, axis=(1, 2))
    # equal up to the (symmetrised) expansion error, ~1e-4
    assert np.median(e) <= 1e-3 and np.percentile(e, 95) <= 1e-2
    assert np.allclose(ev.gradient, ev.gradient.transpose(0, 2, 1))
    np.testing.assert_allclose(ev.laplacian, 0.0)


def test_potential_gradient_is_g(fast_4k, itokawa_4k):
    pts = shell_points(itokawa_4k, 100, seed=8)
    pts = pts + itokawa_4k.surface_normal(pts) * 1.0
    h = 1e-3
    g = np.empty((len(pts), 3))
    for j in range(3):
        d = np.zeros(3)
        d[j] = h
        g[:, j] = (fast_4k.potential(pts + d) - fast_4k.potential(pts - d)) / (2 * h)
    e = rel(g, fast_4k.acceleration(pts))
    assert np.median(e) <= 1e-3 and np.percentile(e, 95) <= 1e-2


@pytest.mark.parametrize("blend, smooth", [(0.2, True), (0.0, False)])
def test_field_is_smooth_along_a_path(itokawa_4k, blend, smooth):
    """The blended acceptance keeps g smooth (adaptive integrators need that); a hard switch jumps."""
    fast = FastGravity(itokawa_4k, blend=blend)
    p, f = itokawa_4k.sample_surface(2, seed=13)
    worst = 0.0
    for i in range(2):
        d = itokawa_4k.mesh.face_normals[f[i]] + np.array([0.3, -0.2, 0.1])
        d /= np.linalg.norm(d)
        g = fast.evaluate(p[i] + np.arange(1.0, 120.0, 0.01)[:, None] * d).acceleration
        d2 = np.linalg.norm(g[2:] - 2 * g[1:-1] + g[:-2], axis=1) / np.linalg.norm(g[1:-1], axis=1)
        worst = max(worst, d2.max())
    # smooth: h^2 |g''| / |g| ~ 1e-8..1e-7 at h = 1 cm; a jump of the expansion error (~1e-5..1e-4) shows
    assert (worst < 2e-6) if smooth else (worst > 1e-5), worst


def test_single_point_equals_batch(fast_4k, itokawa_4k):
    pts = shell_points(itokawa_4k, 50, seed=9)
    batch = fast_4k.evaluate(pts, True)
    for i in (0, 17, 49):
        one = fast_4k.evaluate(pts[i], True)
        assert np.array_equal(one.acceleration[0], batch.acceleration[i])
        assert np.array_equal(one.gradient[0], batch.gradient[i])
    assert np.array_equal(fast_4k.acceleration(pts[3]), batch.acceleration[3])


# ------------------------------------------------------------------------------------------ interface
def test_interface_and_options(itokawa_1k):
    b = itokawa_1k.with_gravity("fast", theta=0.4, order=2, leaf_size=8)
    m = b.gravity
    assert m.name == "fast" and (m.theta, m.order, m.leaf_size) == (0.4, 2, 8)
    d = itokawa_1k.with_gravity("fast").gravity
    assert (d.theta, d.order, d.eps) == (DEFAULT_THETA, DEFAULT_ORDER, DEFAULT_EPS)
    ev = b.evaluate(np.array([[400.0, 0, 0], [0, 300, 0]]))
    assert ev.potential.shape == (2,) and ev.acceleration.shape == (2, 3) and ev.gradient is None
    assert np.all(ev.potential > 0)


def test_copy_and_pickle(fast_4k):
    import copy
    import pickle

    m = fast_4k.gravity
    exact = m.exact  # build the fallback model (it holds a ctypes library): it must not block copying
    r = np.array([[350.0, 40.0, 20.0]])
    want = m.evaluate(r, True)
    inside = np.array([[0.0, 0.0, 0.0]])
    for other in (copy.deepcopy(m), pickle.loads(pickle.dumps(m))):
        assert other._p_nodes != m._p_nodes  # its own arrays, not the original's addresses
        got = other.evaluate(r, True)
        assert np.array_equal(got.acceleration, want.acceleration) and np.array_equal(got.gradient, want.gradient)
        # the copy's exact fallback is a working copy of the field, not a dangling library handle
        assert np.array_equal(other.exact.evaluate(inside).potential, exact.evaluate(inside).potential)


def test_casadi_callback_wraps_fast(fast_4k):
    pytest.importorskip("casadi")
    import casadi as ca

    from hopopt.gravity import symbolic

    f = symbolic.gravity_function(fast_4k, "callback", name="gravity_fast_test")
    r = np.array([350.0, 40.0, 20.0])
    U, g = f(r)
    ev = fast_4k.evaluate(r, True)
    assert abs(float(U) - ev.potential[0]) <= 1e-15 * abs(ev.potential[0]) + 1e-18
    np.testing.assert_allclose(np.asarray(g).ravel(), ev.acceleration[0], rtol=1e-14)
    x = ca.MX.sym("x", 3)
    J = ca.Function("J", [x], [ca.jacobian(f(x)[1], x)])
    np.testing.assert_allclose(np.asarray(J(r)), ev.gradient[0], rtol=1e-12, atol=1e-20)


def test_compare_detects_a_bad_field(itokawa_1k):
    pts = shell_points(itokawa_1k, 200, seed=10)
    c = compare(itokawa_1k.with_gravity("point_mass"), itokawa_1k, pts)
    assert c.acc_rel_max > 1e-2  # a point mass is far off near an elongated body
    assert c.acc_rel.shape == (200,)
    with pytest.raises(ValueError, match="Body or a GravityModel"):
        compare(object(), itokawa_1k, pts)


# ------------------------------------------------------------------------------------------ bad input
def test_inside_points_fall_back_to_exact(itokawa_4k):
    fast = itokawa_4k.with_gravity("fast", on_inside="exact")
    p, f = itokawa_4k.sample_surface(20, seed=11)
    inside = p - itokawa_4k.mesh.face_normals[f] * 2.0
    outside = p + itokawa_4k.mesh.face_normals[f] * 2.0
    pts = np.vstack([outside, inside, [[0.0, 0.0, 0.0]]])
    ev = fast.evaluate(pts, True)
    ex = itokawa_4k.gravity.evaluate(pts, True)
    k = slice(20, None)
    np.testing.assert_array_equal(ev.acceleration[k], ex.acceleration[k])
    np.testing.assert_array_equal(ev.gradient[k], ex.gradient[k])
    np.testing.assert_allclose(ev.laplacian[k], -4 * math.pi * fast.gravity.grho)
    assert fast.gravity.fallbacks == 21
    assert rel(ev.acceleration[:20], ex.acceleration[:20]).max() < 1e-2


def test_inside_points_on_the_tree_by_default(itokawa_4k):
    fast = itokawa_4k.with_gravity("fast")
    assert fast.gravity.on_inside == "fast"
    rng = np.random.default_rng(14)
    p, f = itokawa_4k.sample_surface(300, seed=14)
    pts = p - itokawa_4k.mesh.face_normals[f] * rng.uniform(0.5, 30.0, 300)[:, None]
    pts = pts[itokawa_4k.contains(pts)]
    ev = fast.evaluate(pts, True)
    ex = itokawa_4k.gravity.evaluate(pts, True)
    assert fast.gravity.fallbacks == 0
    ea = rel(ev.acceleration, ex.acceleration)
    assert np.median(ea) <= 1e-3 and ea.max() <= 1e-2
    np.testing.assert_allclose(ev.laplacian, -4 * math.pi * fast.gravity.grho, rtol=1e-14)
    assert np.mean(np.linalg.norm(ev.acceleration - ex.acceleration, axis=1) > 0) > 0.9  # not the exact field


def test_inside_points_raise_when_asked(itokawa_1k):
    fast = itokawa_1k.with_gravity("fast", on_inside="raise")
    with pytest.raises(ValueError, match=r"inside the body .*row 1"):
        fast.acceleration(np.array([[500.0, 0, 0], [1.0, 2.0, 3.0]]))


def test_surface_points_stay_fast(itokawa_4k):
    """Launch/landing points on the mesh (round-off puts half a hair inside) are not 'inside'."""
    fast = itokawa_4k.with_gravity("fast", on_inside="raise")
    p, f = itokawa_4k.sample_surface(200, seed=12)
    n = itokawa_4k.mesh.face_normals[f]
    for h in (0.0, -1e-9, 1e-9):
        ev = fast.evaluate(p + n * h)
        ex = itokawa_4k.gravity.evaluate(p + n * h)
        assert rel(ev.acceleration, ex.acceleration).max() < 1e-2
        np.testing.assert_allclose(ev.laplacian, -2 * math.pi * fast.gravity.grho)
    ev = fast.evaluate(itokawa_4k.mesh.vertices[:100])  # vertices too
    assert np.isfinite(ev.acceleration).all()
    with pytest.raises(ValueError, match="inside"):
        fast.evaluate(p - n * 1e-3)


@pytest.mark.parametrize("bad", [np.array([1.0, np.nan, 0.0]), np.array([[np.inf, 0, 0]])])
def test_non_finite_points_raise(fast_4k, bad):
    with pytest.raises(ValueError, match="non-finite"):
        fast_4k.acceleration(bad)
    with pytest.raises(ValueError, match="non-finite"):
        fast_4k.gravity.evaluate(np.atleast_2d(bad))


def test_bad_shape_raises(fast_4k):
    with pytest.raises(ValueError, match=r"shape \(n, 3\)"):
        fast_4k.gravity.evaluate(np.zeros((4, 2)))


@pytest.mark.parametrize("kw, msg", [
    ({"theta": 1.0}, "theta"), ({"theta": -0.1}, "theta"), ({"theta": "x"}, "theta"),
    ({"order": 4}, "order"), ({"leaf_size": 0}, "leaf_size"), ({"leaf_size": 2.5}, "leaf_size"),
    ({"eps": 0.0}, "eps"), ({"on_inside": "ignore"}, "on_inside"), ({"surface_tol": -1.0}, "surface_tol"),
    ({"blend": 1.0}, "blend"), ({"blend": -0.5}, "blend"),
])
def test_bad_options_raise(itokawa_1k, kw, msg):
    with pytest.raises(ValueError, match=msg):
        FastGravity(itokawa_1k, **kw)


def test_no_native_library_is_a_clear_error(itokawa_1k, monkeypatch):
    from hopopt import _native

    monkeypatch.setenv("HOPOPT_NO_NATIVE", "1")
    _native.reset()
    try:
        with pytest.raises(RuntimeError, match="native library.*with_gravity\\('exact'\\)"):
            FastGravity(itokawa_1k)
    finally:
        monkeypatch.delenv("HOPOPT_NO_NATIVE")
        _native.reset()
    assert FastGravity(itokawa_1k).name == "fast"


def test_translation_invariance(itokawa_1k):
    """The potential charges are taken about the centre of mass: moving the body far from the origin changes nothing."""
    import trimesh

    from hopopt import Body

    off = np.array([3.0e6, -2.0e6, 1.0e6])
    moved = Body(trimesh.Trimesh(itokawa_1k.mesh.vertices + off, itokawa_1k.mesh.faces, process=False),
                 itokawa_1k.density, itokawa_1k.rotation_period)
    pts = shell_points(itokawa_1k, 200, seed=15)
    a = itokawa_1k.with_gravity("fast").evaluate(pts)
    b = moved.with_gravity("fast").evaluate(pts + off)
    assert (np.abs(b.potential - a.potential) / a.potential).max() < 1e-7
    assert rel(b.acceleration, a.acceleration).max() < 1e-6
