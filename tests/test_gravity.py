"""Correctness of the exact polyhedral gravity and its CasADi forms.

References used here, each independent of the code under test:

* a ball (closed form) and the icosphere inside it, with two-sided bounds from
  the volume the icosphere misses;
* a cube: the potential at its centre, U = G rho a^2 (3 ln(2 + sqrt 3) - pi/2)
  (the integral of 1/r over a unit cube, e.g. Waldvogel 1976; MacMillan,
  "The Theory of the Potential", 1930), g at a face centre by integrating the
  attraction of the face-normal columns, and the right-prism formulas of
  Nagy, Papp & Benedek (2000, J. Geodesy 74, 552) at generic points;
* Gauss/Poisson: the Laplacian is -4 pi G rho inside and 0 outside;
* the ESA ``polyhedral-gravity`` package (Schuhmacher et al., Tsoulis's
  line-integral formulation) on the real Itokawa models;
* finite differences, CasADi AD, and the far-field point mass.
"""

from __future__ import annotations

import numpy as np
import pytest

from hopopt import _config, bodies
from hopopt.gravity.pointmass import PointMassGravity
from hopopt.gravity.polyhedral import PolyhedralGravity

ca = pytest.importorskip("casadi")
symbolic = pytest.importorskip("hopopt.gravity.symbolic")

FOUR_PI = 4.0 * np.pi


def _directions(n, seed):
    d = np.random.default_rng(seed).normal(size=(n, 3))
    return d / np.linalg.norm(d, axis=1)[:, None]


def _relmax(a, b):
    """max |a - b| / max |b| (errors relative to the largest reference value)."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    return float(np.abs(a - b).max() / np.abs(b).max())


# ---------------------------------------------------------------------- sphere
def test_icosphere_converges_to_ball_within_volume_deficit_bounds():
    """U, g of icospheres (subdivisions 2..5) vs the enclosing ball's point mass.

    The icosphere P lies inside the ball B of radius R (its vertices are on the
    sphere), so outside B, with delta = (V_B - V_P) / V_B and d = |r|:
      U_B - U_P = G rho int_{B \\ P} dV / |r - r'|  in  [U_B delta d / (d + R), U_B delta d / (d - R)],
      |g_B - g_P| <= G rho int_{B \\ P} dV / |r - r'|^2 <= |g_B| delta d^2 / (d - R)^2.
    Both bounds must hold, and the error must shrink as the facets multiply.
    """
    R, rho = 100.0, 2000.0
    gm_ball = _config.G * rho * FOUR_PI / 3 * R**3
    dirs = _directions(12, seed=3)
    worst_prev = np.inf
    for sub in (2, 3, 4, 5):
        body = bodies.sphere(R, sub, density=rho)
        delta = 1.0 - body.volume / (FOUR_PI / 3 * R**3)
        assert 0 < delta < 0.05
        worst = 0.0
        for k in (1.5, 3.0):
            d = k * R
            ev = body.evaluate(dirs * d)
            U_ball = gm_ball / d
            dU = (U_ball - ev.potential) / U_ball
            assert np.all(dU >= delta * d / (d + R) * (1 - 1e-9)), (sub, k, dU.min(), delta)
            assert np.all(dU <= delta * d / (d - R) * (1 + 1e-9)), (sub, k, dU.max(), delta)
            g_ball = -gm_ball * dirs * d / d**3
            dg = np.linalg.norm(ev.acceleration - g_ball, axis=1) / (gm_ball / d**2)
            assert np.all(dg <= delta * d**2 / (d - R) ** 2), (sub, k, dg.max(), delta)
            worst = max(worst, dU.max(), dg.max())
        assert worst < 0.7 * worst_prev, (sub, worst, worst_prev)  # ~4x fewer missing volume per level
        worst_prev = worst
    assert worst_prev < 2e-3  # subdivision 5: 20,480 facets


# ---------------------------------------------------------------------- cube
def _prism(p, b, grho):
    """U, g at a generic point p of the cube [-b, b]^3 (Nagy, Papp & Benedek 2000)."""
    U, g = 0.0, np.zeros(3)
    for i, x in enumerate((-b - p[0], b - p[0])):
        for j, y in enumerate((-b - p[1], b - p[1])):
            for k, z in enumerate((-b - p[2], b - p[2])):
                s = (-1) ** (i + j + k + 1)
                r = np.sqrt(x * x + y * y + z * z)
                U += s * (x * y * np.log(z + r) + y * z * np.log(x + r) + z * x * np.log(y + r)
                          - 0.5 * x * x * np.arctan(y * z / (x * r)) - 0.5 * y * y * np.arctan(z * x / (y * r))
                          - 0.5 * z * z * np.arctan(x * y / (z * r)))
                g[0] += s * (y * np.log(z + r) + z * np.log(y + r) - x * np.arctan(y * z / (x * r)))
                g[1] += s * (z * np.log(x + r) + x * np.log(z + r) - y * np.arctan(z * x / (y * r)))
                g[2] += s * (x * np.log(y + r) + y * np.log(x + r) - z * np.arctan(x * y / (z * r)))
    return grho * U, -grho * g


@pytest.fixture(scope="module")
def cube():
    return bodies.cube(10.0, density=2000.0)


def test_cube_centre_and_face_centre_closed_forms(cube):
    a = 10.0
    grho = _config.G * 2000.0
    # int over [-1/2, 1/2]^3 of dV/|r| = 3 ln(2 + sqrt 3) - pi/2 = 2.38007736...
    c_centre = 3 * np.log(2 + np.sqrt(3)) - np.pi / 2
    assert abs(c_centre - 2.3800773639795) < 1e-12
    ev = cube.evaluate(np.zeros(3), tensor=True)
    assert abs(ev.potential[0] / (grho * a**2) - c_centre) < 1e-13
    np.testing.assert_allclose(ev.acceleration[0], 0, atol=1e-18)
    # centre: T = -(4 pi / 3) G rho I by symmetry + Poisson
    np.testing.assert_allclose(ev.gradient[0], -FOUR_PI / 3 * grho * np.eye(3), rtol=0, atol=1e-13 * grho)

    # Face centre (0, 0, a/2): g_z = -G rho int_square [1/rho - 1/sqrt(rho^2 + a^2)] dA, with
    # int_{[0,X]x[0,Y]} dA / sqrt(x^2 + y^2 + h^2) = X ln((Y+R)/sqrt(X^2+h^2)) + Y ln((X+R)/sqrt(Y^2+h^2))
    #                                               - h atan(XY/(hR)),  R = sqrt(X^2 + Y^2 + h^2).
    def F(X, Y, h):
        R = np.sqrt(X * X + Y * Y + h * h)
        return X * np.log((Y + R) / np.sqrt(X * X + h * h)) + Y * np.log((X + R) / np.sqrt(Y * Y + h * h)) \
            - h * np.arctan(X * Y / (h * R))

    gz = -grho * (4 * a * np.log(1 + np.sqrt(2)) - 4 * F(a / 2, a / 2, a))
    for axis in range(3):
        for sign in (1, -1):
            p = np.zeros(3)
            p[axis] = sign * a / 2
            ev = cube.evaluate(p)
            want = np.zeros(3)
            want[axis] = sign * gz
            np.testing.assert_allclose(ev.acceleration[0], want, rtol=0, atol=1e-13 * abs(gz))
            _, g_nagy = _prism(p + 1e-3 * np.array([0.31, 0.17, 0.23]), a / 2, grho)  # Nagy beside it
            assert abs(g_nagy[axis] - sign * gz) < 1e-4 * abs(gz)


def test_cube_matches_prism_formula_at_generic_points(cube):
    grho = _config.G * 2000.0
    rng = np.random.default_rng(11)
    pts = np.concatenate([rng.uniform(-4.9, 4.9, (10, 3)), rng.uniform(-20, 20, (10, 3)),
                          _directions(5, 1) * 5.0 * np.sqrt(3) * 1.01])
    ev = cube.evaluate(pts)
    for p, U, g in zip(pts, ev.potential, ev.acceleration, strict=True):
        U_ref, g_ref = _prism(p, 5.0, grho)
        assert abs(U - U_ref) <= 1e-12 * abs(U_ref)
        assert np.linalg.norm(g - g_ref) <= 1e-11 * np.linalg.norm(g_ref)


@pytest.mark.parametrize("where", ["face", "edge", "vertex"])
def test_cube_surface_points_are_finite_and_continuous(cube, where):
    """On a face, edge or vertex: finite U, g equal to the limit from 1e-9 m outside.

    The Laplacian there is -4 pi G rho times the fraction of a small sphere inside the cube
    (1/2 on a face, 1/4 on an edge, 1/8 at a vertex): the facets through the point count zero.
    """
    b = 5.0
    fraction = {"face": 0.5, "edge": 0.25, "vertex": 0.125}[where]
    pts = {"face": [[b, 1.3, -2.2], [0.4, -b, 3.9]],
           "edge": [[b, b, 0.7], [-b, 2.1, -b]],
           "vertex": [[b, b, b], [-b, b, -b]]}[where]
    for kind in ("c", "numpy"):
        model = PolyhedralGravity(cube.mesh.vertices, cube.mesh.faces, 2000.0, backend=kind)
        for p in np.array(pts):
            out = np.sign(p) * (np.abs(p) == b)
            out = out / np.linalg.norm(out)
            on = model.evaluate(p[None], True)
            off = model.evaluate((p + 1e-9 * out)[None], False)
            assert np.all(np.isfinite(on.potential)) and np.all(np.isfinite(on.acceleration))
            assert np.all(np.isfinite(on.gradient)) and np.all(np.isfinite(on.laplacian))
            lap = -FOUR_PI * _config.G * 2000.0
            assert abs(on.laplacian[0] - fraction * lap) <= 1e-12 * abs(lap)
            assert abs(np.trace(on.gradient[0]) - fraction * lap) <= 1e-12 * abs(lap)
            # U to first order (U_off - g.n 1e-9), g directly: g is continuous, its jump is O(d log d)
            U_lim = off.potential[0] - off.acceleration[0] @ out * 1e-9
            assert abs(on.potential[0] - U_lim) <= 1e-14 * U_lim
            assert np.linalg.norm(on.acceleration - off.acceleration) <= 1e-8 * np.linalg.norm(off.acceleration)
    # the symbolic form too (values; its derivatives are singular exactly at a vertex)
    f = symbolic.gravity_function(cube, "symbolic")
    tf = symbolic.tensor_function(cube, "symbolic")
    for p in np.array(pts):
        U, g = f(p)
        ev = cube.evaluate(p, tensor=True)
        assert abs(float(U) - ev.potential[0]) <= 1e-13 * ev.potential[0]
        np.testing.assert_allclose(np.array(g).ravel(), ev.acceleration[0], rtol=0,
                                   atol=1e-13 * np.linalg.norm(ev.acceleration[0]))
        T = np.array(tf(p)[2])
        np.testing.assert_allclose(T, ev.gradient[0], rtol=0, atol=1e-12 * np.abs(ev.gradient[0]).max())


# ---------------------------------------------------------------------- Laplacian
def _classified_points(body, n, seed, margin):
    """Random points in the (enlarged) bounding box, at least ``margin`` m from the surface."""
    rng = np.random.default_rng(seed)
    lo, hi = body.mesh.bounds
    c, h = (lo + hi) / 2, (hi - lo) / 2 * 1.3
    pts = rng.uniform(c - h, c + h, (n, 3))
    _, dist, _ = body.closest_point(pts)
    pts = pts[dist > margin]
    return pts, body.contains(pts)


@pytest.mark.parametrize("which", ["sphere", "itokawa_4k"])
def test_laplacian_is_minus_4_pi_g_rho_inside_zero_outside(which, request):
    body = bodies.sphere(100.0, 3) if which == "sphere" else request.getfixturevalue("itokawa_4k")
    pts, inside = _classified_points(body, 400, seed=5, margin=0.5)
    assert inside.sum() > 30 and (~inside).sum() > 30
    ev = body.evaluate(pts, tensor=True)
    ref = -FOUR_PI * _config.G * body.density
    want = np.where(inside, ref, 0.0)
    assert np.abs(ev.laplacian - want).max() <= 1e-10 * abs(ref)
    trace = np.trace(ev.gradient, axis1=1, axis2=2)
    assert np.abs(trace - want).max() <= 1e-10 * abs(ref)


# ---------------------------------------------------------------------- polyhedral-gravity
def _reference_points(body, n_each, seed):
    """Exterior (1-4 radii), near-surface (|h| <= 1 m along the normal, 10 % exactly on facets), interior."""
    rng = np.random.default_rng(seed)
    R = body.radius
    ext = _directions(n_each, seed) * R * rng.uniform(1.0, 4.0, (n_each, 1))
    # Feet inside facets: where a point's projection on a facet plane falls on that facet's edge
    # (e.g. closest_point feet on edges + normal offsets) polyhedral-gravity is off by up to 1e-5;
    # those points are checked against a 40-digit sum in test_edge_projected_points_vs_mpmath.
    foot, face = body.sample_surface(n_each, seed=seed)
    h = rng.uniform(-1.0, 1.0, (n_each, 1))
    h[: n_each // 10] = 0.0
    near = foot + h * body.mesh.face_normals[face]
    box = rng.uniform(body.mesh.bounds[0], body.mesh.bounds[1], (4 * n_each, 3))
    inner = box[body.contains(box)][:n_each]
    assert len(inner) == n_each
    return {"exterior": ext, "near": near, "interior": inner}


def _pg_eval(body, pts, parallel=True):
    pg = pytest.importorskip("polyhedral_gravity")
    poly = pg.Polyhedron((body.mesh.vertices, body.mesh.faces), body.density,
                         integrity_check=pg.PolyhedronIntegrity.DISABLE)
    out = pg.GravityEvaluable(poly)(pts, parallel=parallel)
    U = np.array([o[0] for o in out])
    g = np.array([o[1] for o in out])
    t = np.array([o[2] for o in out])  # xx yy zz xy xz yz
    T = np.stack([t[:, [0, 3, 4]], t[:, [3, 1, 5]], t[:, [4, 5, 2]]], axis=1)
    return U, g, T


@pytest.mark.data
@pytest.mark.parametrize("fixture,n_each", [("itokawa_1k", 400), ("itokawa_4k", 400),
                                             pytest.param("itokawa_full", 340, marks=pytest.mark.slow)])
def test_agrees_with_polyhedral_gravity_package(fixture, n_each, request):
    """U per point and g relative to the largest |g| of each set, both <= 1e-10; tensor off the surface <= 1e-8."""
    pytest.importorskip("polyhedral_gravity")
    body = request.getfixturevalue(fixture)
    sets = _reference_points(body, n_each, seed=7)
    for name, pts in sets.items():
        U_ref, g_ref, T_ref = _pg_eval(body, pts)
        ev = body.evaluate(pts, tensor=True)
        eU = np.abs(ev.potential - U_ref) / np.abs(U_ref)
        eg = np.linalg.norm(ev.acceleration - g_ref, axis=1) / np.linalg.norm(g_ref, axis=1).max()
        assert eU.max() <= 1e-10, (name, eU.max())
        assert eg.max() <= 1e-10, (name, eg.max())
        off = np.ones(len(pts), bool) if name != "near" else np.arange(len(pts)) >= len(pts) // 10
        eT = np.abs(ev.gradient[off] - T_ref[off]).max() / np.abs(T_ref[off]).max()
        assert eT <= 1e-8, (name, eT)


def _mp_potential(P, grho, p, dps=40):
    """Werner & Scheeres U at p summed with mpmath at ``dps`` digits (independent of the C/NumPy code)."""
    mp = pytest.importorskip("mpmath")
    with mp.workdps(dps):
        V = [[mp.mpf(float(c)) - mp.mpf(float(q)) for c, q in zip(v, p, strict=True)] for v in P.vertices]
        d = [mp.sqrt(x * x + y * y + z * z) for x, y, z in V]

        def dot(u, v):
            return u[0] * v[0] + u[1] * v[1] + u[2] * v[2]

        ue = mp.mpf(0)
        for (i, j), D, le in zip(P.edges, P.edge_dyads, P.edge_lengths, strict=True):
            D = [mp.mpf(float(t)) for t in D]
            E = [[D[0], D[1], D[2]], [D[1], D[3], D[4]], [D[2], D[4], D[5]]]
            s = d[i] + d[j]
            if s - le > 0:
                ue += dot(V[i], [dot(row, V[i]) for row in E]) * mp.log((s + le) / (s - le))
        uf = mp.mpf(0)
        for (a, b, c), n in zip(P.faces, P.normals, strict=True):
            p1, p2, p3 = V[a], V[b], V[c]
            num = dot(p1, [p2[1] * p3[2] - p2[2] * p3[1], p2[2] * p3[0] - p2[0] * p3[2], p2[0] * p3[1] - p2[1] * p3[0]])
            dd = d[a] * d[b] * d[c] + d[a] * dot(p2, p3) + d[b] * dot(p3, p1) + d[c] * dot(p1, p2)
            w = 2 * mp.atan2(num, dd) if num != 0 else 0
            h = dot([mp.mpf(float(t)) for t in n], p1)
            uf += h * h * w
        return float(grho * (ue - uf) / 2)


@pytest.mark.data
def test_edge_projected_points_vs_mpmath(itokawa_1k):
    """Points whose projection on a facet plane lies on a facet edge (closest_point feet + normal offsets)."""
    body = itokawa_1k
    rng = np.random.default_rng(7)
    raw = rng.uniform(body.mesh.bounds[0], body.mesh.bounds[1], (60, 3))
    foot, _, face = body.closest_point(raw)
    pts = foot + rng.uniform(-1.0, 1.0, (60, 1)) * body.mesh.face_normals[face]
    tri = body.mesh.triangles[face]
    # distance of the foot from its facet's edges: pick the two closest to an edge
    edge_d = np.stack([np.linalg.norm(np.cross(tri[:, (k + 1) % 3] - tri[:, k], foot - tri[:, k]), axis=1)
                       / np.linalg.norm(tri[:, (k + 1) % 3] - tri[:, k], axis=1) for k in range(3)]).min(0)
    sel = np.argsort(edge_d)[:2]
    assert edge_d[sel].max() < 1e-6
    model = body.gravity
    U = body.potential(pts[sel])
    for p, u in zip(pts[sel], U, strict=True):
        assert abs(u / _mp_potential(model.data, model.grho, p) - 1) <= 1e-13


@pytest.mark.data
def test_long_double_range_vs_mpmath(itokawa_1k):
    """Between 20 and 1000 radii the direct sum runs in long double: U within 3e-12 of a 40-digit sum.

    Measured: 2e-14 at 150 R, 6e-13 at 500 R; the float64 sum (NumPy backend) is off by 2e-11 and
    1.6e-9 at the same kinds of points, as its cancellation error grows ~ (d/R)^2.
    """
    body = itokawa_1k
    model = body.gravity
    for k, d in zip((150.0, 500.0), _directions(2, 12), strict=True):
        p = d * k * body.radius
        assert abs(body.potential(p) / _mp_potential(model.data, model.grho, p) - 1) <= 3e-12


# ---------------------------------------------------------------------- tensor
@pytest.fixture(scope="module")
def tensor_points(itokawa_1k):
    body = itokawa_1k
    R = body.radius
    ext = _directions(4, 21) * R * np.array([[1.2], [1.5], [2.5], [6.0]])
    pts, inside = _classified_points(body, 60, seed=9, margin=5.0)
    return body, np.concatenate([ext, pts[inside][:3], pts[~inside][:3]])


def test_tensor_equals_finite_differences_symmetric_trace_is_laplacian(tensor_points):
    body, pts = tensor_points
    step = 0.02  # [m] central differences: truncation ~ step^2 |d^3 g| ~ 1e-8 relative here
    ev = body.evaluate(pts, tensor=True)
    for p, T, lap in zip(pts, ev.gradient, ev.laplacian, strict=True):
        fd = np.empty((3, 3))
        for j in range(3):
            e = np.zeros(3)
            e[j] = step
            fd[:, j] = (body.acceleration(p + e) - body.acceleration(p - e)) / (2 * step)
        assert _relmax(T, fd) <= 1e-6, _relmax(T, fd)
        assert np.abs(T - T.T).max() <= 1e-14 * np.abs(T).max()
        assert abs(np.trace(T) - lap) <= 1e-10 * FOUR_PI * _config.G * body.density


@pytest.mark.parametrize("kind", symbolic.KINDS)
def test_casadi_jacobian_is_the_tensor(tensor_points, kind):
    body, pts = tensor_points
    f = symbolic.gravity_function(body, kind)
    assert f.name() == "gravity" and f.name_out() == ["U", "g"]
    r = ca.MX.sym("r", 3)
    U, g = f(r)
    J = ca.Function("J", [r], [U, g, ca.jacobian(g, r), ca.gradient(U, r)])
    tf = symbolic.tensor_function(body, kind)
    ev = body.evaluate(pts, tensor=True)
    for p, U0, g0, T0 in zip(pts, ev.potential, ev.acceleration, ev.gradient, strict=True):
        Uc, gc, Tc, dU = (np.array(v) for v in J(p))
        assert abs(Uc.item() - U0) <= 1e-12 * abs(U0)
        assert _relmax(gc.ravel(), g0) <= 1e-12
        assert _relmax(Tc, T0) <= 1e-10, (kind, _relmax(Tc, T0))
        assert _relmax(dU.ravel(), g0) <= 1e-10
        Ut, gt, Tt = (np.array(v) for v in tf(p))
        assert abs(Ut.item() - U0) <= 1e-12 * abs(U0) and _relmax(Tt, T0) <= 1e-10


def test_symbolic_is_fully_differentiable():
    """Second derivative of the symbolic g (AD of AD) equals finite differences of the AD tensor."""
    body = bodies.sphere(100.0, 2)
    f = symbolic.gravity_function(body, "symbolic")
    r = ca.MX.sym("r", 3)
    _, g = f(r)
    T = ca.jacobian(g, r)
    d3 = ca.Function("d3", [r], [T, ca.jacobian(T[:, 0], r)])
    p = np.array([130.0, -40.0, 25.0])
    T0, D0 = (np.array(v) for v in d3(p))
    h = 0.05
    fd = np.stack([(np.array(d3(p + h * e)[0])[:, 0] - np.array(d3(p - h * e)[0])[:, 0]) / (2 * h)
                   for e in np.eye(3)], axis=1)
    assert _relmax(D0, fd) <= 1e-5


def test_callback_works_in_integrator_and_nlpsol():
    body = bodies.sphere(100.0, 1, density=2000.0)  # 80 facets: the interpreted symbolic graph is slow
    x0 = np.array([150.0, 0.0, 10.0, 0.0, 0.05, 0.0])
    finals, sens = [], []
    for kind in symbolic.KINDS:
        f = symbolic.gravity_function(body, kind)
        x = ca.MX.sym("x", 6)
        _, g = f(x[:3])
        integ = ca.integrator("I", "cvodes", {"x": x, "ode": ca.vertcat(x[3:], g)}, 0.0, 120.0,
                              {"abstol": 1e-12, "reltol": 1e-12})
        xs = ca.MX.sym("x0", 6)
        S = ca.Function("S", [xs], [integ(x0=xs)["xf"], ca.jacobian(integ(x0=xs)["xf"], xs)])
        xf, J = S(x0)
        finals.append(np.array(xf).ravel())
        sens.append(np.array(J))
        # nlpsol: find the point on the x axis where |g| has a given value (uses the Jacobian of g)
        z = ca.MX.sym("z")
        _, gz = f(ca.vertcat(z, 0, 0))
        target = body.gm / 180.0**2 * 0.999
        nlp = ca.nlpsol("s", "ipopt", {"x": z, "f": (1e6 * (ca.norm_2(gz) - target)) ** 2},
                        {"ipopt.print_level": 0, "print_time": False, "ipopt.tol": 1e-14,
                         "ipopt.hessian_approximation": "limited-memory" if kind == "callback" else "exact"})
        sol = nlp(x0=160.0, lbx=110.0, ubx=400.0)
        assert nlp.stats()["success"], nlp.stats()["return_status"]
        zs = float(sol["x"])
        assert abs(np.linalg.norm(body.acceleration([zs, 0, 0])) / target - 1) < 1e-7
    # the same trajectory and sensitivities from both kinds
    np.testing.assert_allclose(finals[0], finals[1], rtol=0, atol=1e-8)
    assert _relmax(sens[0], sens[1]) <= 1e-6
    # energy is conserved along the integrated arc
    e0 = 0.5 * x0[3:] @ x0[3:] - body.potential(x0[:3])
    e1 = 0.5 * finals[0][3:] @ finals[0][3:] - body.potential(finals[0][:3])
    assert abs(e1 - e0) <= 1e-9 * abs(e0)


def test_callback_wraps_any_gravity_model_and_symbolic_refuses_non_polyhedral():
    body = bodies.sphere(100.0, 2).with_gravity("point_mass")
    f = symbolic.gravity_function(body, "callback")
    p = np.array([300.0, 50.0, -20.0])
    r = ca.MX.sym("r", 3)
    _, g = f(r)
    T = np.array(ca.Function("T", [r], [ca.jacobian(g, r)])(p))
    np.testing.assert_allclose(T, body.gravity_gradient(p), rtol=1e-14, atol=0)
    with pytest.raises(ValueError, match="symbolic"):
        symbolic.gravity_function(body, "symbolic")
    with pytest.raises(ValueError, match="kind"):
        symbolic.gravity_function(body, "spline")
    assert symbolic.gravity_function(body, "callback") is f  # cached, callbacks kept alive


def test_callback_survives_garbage_collection():
    """The Python callbacks stay alive after every user reference to the Function is dropped."""
    import gc

    body = bodies.sphere(100.0, 1)
    r = ca.MX.sym("r", 3)
    _, g = symbolic.gravity_function(body, "callback", name="gc_probe")(r)
    outer = ca.Function("outer", [r], [ca.jacobian(g, r), g])
    del g
    assert symbolic.release(body) >= 1  # forgets the cache entry, not the callbacks
    gc.collect()
    T, g1 = (np.array(v) for v in outer([150.0, 20.0, -5.0]))
    np.testing.assert_allclose(T, body.gravity_gradient([150.0, 20.0, -5.0]), rtol=1e-14, atol=0)
    np.testing.assert_allclose(g1.ravel(), body.acceleration([150.0, 20.0, -5.0]), rtol=1e-14, atol=0)


# ---------------------------------------------------------------------- far field
@pytest.mark.data
def test_far_field_tends_to_point_mass(itokawa_4k):
    """|U - U_pm| / U_pm <= (R/d)^2 (quadrupole) + 1e-13, and the error falls by ~100x per decade."""
    body = itokawa_4k
    pm = PointMassGravity(body.gm, body.center_of_mass)
    R = body.radius
    dirs = _directions(6, 4)
    prev = None
    for k in (1e2, 1e3, 1e4, 1e6):
        pts = dirs * k * R
        ev = body.evaluate(pts, tensor=True)
        ref = pm.evaluate(pts, True)
        eU = np.abs(ev.potential - ref.potential) / ref.potential
        eg = np.linalg.norm(ev.acceleration - ref.acceleration, axis=1) / np.linalg.norm(ref.acceleration, axis=1)
        eT = np.abs(ev.gradient - ref.gradient).max(axis=(1, 2)) / np.abs(ref.gradient).max(axis=(1, 2))
        bound = (1 / k) ** 2
        assert eU.max() <= bound + 1e-13 and eg.max() <= 3 * bound + 1e-13 and eT.max() <= 10 * bound + 1e-12
        if prev is not None and k <= 1e4:
            assert eU.max() < prev / 30  # quadrupole-dominated: (1/10)^2 per decade
        prev = eU.max()
    # the symbolic form agrees at 1e2 (double direct sum) and beyond the multipole radius
    f = symbolic.gravity_function(body, "symbolic")
    for k, tol in ((1e2, 1e-10), (1e4, 1e-13)):
        p = dirs[0] * k * R
        U, g = f(p)
        assert abs(float(U) / body.potential(p) - 1) <= tol
        assert _relmax(np.array(g).ravel(), body.acceleration(p)) <= 10 * tol


@pytest.mark.data
def test_continuous_across_long_double_and_multipole_switches(itokawa_4k):
    body = itokawa_4k
    R = body.radius
    dirs = _directions(5, 8)
    for factor, tol in ((_config.GRAVITY_LONG_DOUBLE_FACTOR, 1e-11),  # double-sum error at 20 R: ~4e-12
                        (_config.GRAVITY_MULTIPOLE_FACTOR, 1e-9)):
        a = body.evaluate(dirs * factor * R * (1 - 1e-12), tensor=True)
        b = body.evaluate(dirs * factor * R * (1 + 1e-12), tensor=True)
        assert np.abs(a.potential / b.potential - 1).max() <= tol
        assert _relmax(a.acceleration, b.acceleration) <= 3 * tol
        assert _relmax(a.gradient, b.gradient) <= 30 * tol


# ---------------------------------------------------------------------- backends, input checks
@pytest.mark.data
def test_numpy_backend_equals_c_backend(itokawa_1k):
    body = itokawa_1k
    V, F = body.mesh.vertices, body.mesh.faces
    c = PolyhedralGravity(V, F, body.density, backend="c")
    py = PolyhedralGravity(V, F, body.density, backend="numpy")
    assert c.backend == "c" and py.backend == "numpy"
    rng = np.random.default_rng(2)
    pts = np.concatenate([_directions(10, 2) * body.radius * rng.uniform(0.2, 15, (10, 1)),
                          body.sample_surface(5, seed=1)[0]])
    a, b = c.evaluate(pts, True), py.evaluate(pts, True)
    assert _relmax(a.potential, b.potential) <= 1e-12
    assert _relmax(a.acceleration, b.acceleration) <= 1e-12
    assert _relmax(a.gradient, b.gradient) <= 1e-12
    assert np.abs(a.laplacian - b.laplacian).max() <= 1e-12 * FOUR_PI * _config.G * body.density
    # one point (edges and facets split over threads) equals the batch path
    one = c.evaluate(pts[:1], True)
    assert _relmax(one.acceleration, a.acceleration[:1]) <= 1e-13


@pytest.mark.data
def test_every_vertex_and_edge_midpoint_is_finite(itokawa_1k):
    """Singular points of the formulas (r on a vertex: |r_i| = 0; on an edge: log argument 0) stay finite."""
    body = itokawa_1k
    model = body.gravity
    V, E = model.data.vertices, model.data.edges
    pts = np.concatenate([V, 0.5 * (V[E[:, 0]] + V[E[:, 1]])])
    lap = FOUR_PI * _config.G * body.density
    py = PolyhedralGravity(V, model.data.faces, body.density, backend="numpy")
    for m, sel in ((model, slice(None)), (py, slice(None, None, 25))):
        ev = m.evaluate(pts[sel], tensor=True)
        for a in (ev.potential, ev.acceleration, ev.gradient, ev.laplacian):
            assert np.all(np.isfinite(a))
        # -4 pi G rho times the fraction of a small sphere inside the body: in [0, 1]. A rounded
        # edge midpoint sits a hair off the adjacent facet planes; within PLANE_TOL they count 0
        # (mean of the one-sided limits), else they would count +-pi and the fraction leave [0, 1].
        frac = ev.laplacian / -lap
        assert np.all((frac >= -1e-12) & (frac <= 1 + 1e-12)), (frac.min(), frac.max())
    # and equal to the limit from just inside (g is continuous)
    n = body.mesh.vertex_normals
    inside = model.evaluate(V - 1e-7 * n, False)
    on = model.evaluate(V, False)
    assert _relmax(on.acceleration, inside.acceleration) <= 1e-6


@pytest.mark.parametrize("bad", [[np.nan, 0.0, 0.0], [0.0, np.inf, 1.0]])
def test_non_finite_point_raises_value_error(cube, bad):
    with pytest.raises(ValueError, match="non-finite"):
        cube.evaluate(bad)
    with pytest.raises(ValueError, match="non-finite"):
        cube.gravity.evaluate(np.array([bad]))
    with pytest.raises(ValueError, match="non-finite"):
        cube.potential(np.array([[1.0, 2.0, 30.0], bad]))
    f = symbolic.gravity_function(cube, "callback")
    with pytest.raises(RuntimeError, match="non-finite"):
        f(bad)


def test_without_the_native_library_falls_back_to_numpy_with_a_warning(monkeypatch):
    """No native library: the exact field warns once, runs on NumPy and gives the compiled values."""
    from hopopt import _native
    from hopopt.gravity.polyhedral import PolyhedralGravity

    b = bodies.ellipsoid(120.0, 80.0, 60.0, subdivisions=2)
    pts = np.array([[200.0, 10.0, -5.0], [30.0, 20.0, 10.0], [0.0, 0.0, 90.0]])
    ref = PolyhedralGravity(b.mesh.vertices, b.mesh.faces, b.density).evaluate(pts, True)
    monkeypatch.setenv("HOPOPT_NO_NATIVE", "1")
    _native.reset()
    try:
        with pytest.warns(RuntimeWarning, match="NumPy path.*HOPOPT_NO_NATIVE"):
            model = PolyhedralGravity(b.mesh.vertices, b.mesh.faces, b.density)
        assert model.backend == "numpy"
        got = model.evaluate(pts, True)
    finally:
        monkeypatch.delenv("HOPOPT_NO_NATIVE")
        _native.reset()
    # components that vanish by symmetry are compared at the scale of the largest one
    np.testing.assert_allclose(got.acceleration, ref.acceleration, rtol=1e-12,
                               atol=1e-12 * np.abs(ref.acceleration).max())
    np.testing.assert_allclose(got.gradient, ref.gradient, rtol=1e-10, atol=1e-10 * np.abs(ref.gradient).max())
    np.testing.assert_allclose(got.potential, ref.potential, rtol=1e-12)
