"""Touchdown (issue 17): contact law, settling, landing uncertainty; each must-show item as a test that can fail."""

from __future__ import annotations

from concurrent.futures import ProcessPoolExecutor, ThreadPoolExecutor

import numpy as np
import pytest

from hopopt import EAOptions, SearchOptions, bodies, plan_path, solve_hop
from hopopt.touchdown import (
    ContactModel,
    LandingPenalty,
    SlideOptions,
    first_contact_covariance,
    impulse,
    landing_travel,
    monte_carlo,
    plan_rest_points,
    settle,
)


@pytest.fixture(scope="module")
def big_cube():
    """A 2 km cube: near the centre of its top face gravity is normal and uniform to ~0.2 % over 1 m."""
    return bodies.cube(2000.0)


@pytest.fixture(scope="module")
def cube200():
    """A 200 m cube: on a face, the slope against local gravity grows from 0 (centre) to ~40 deg (x = 95 m)."""
    return bodies.cube(200.0)


@pytest.fixture(scope="module")
def sphere():
    return bodies.sphere(100.0, 3)


@pytest.fixture(scope="module")
def small_sphere():
    """320 facets: cheap surface queries for the Monte Carlo tests."""
    return bodies.sphere(100.0, 2)


def _slope(body, p):
    g = body.acceleration(p)
    n = body.surface_normal(p)
    return float(np.arccos(np.clip(-g @ n / np.linalg.norm(g), -1, 1)))


# ------------------------------------------------------------------ flat plane: the closed forms


def test_flat_plane_apex_geometric_series_time_to_rest_and_energy(big_cube):
    e, h0 = 0.7, 1.0
    top = np.array([0.0, 0.0, 1000.0])
    g = float(np.linalg.norm(big_cube.acceleration(top)))
    res = settle(big_cube, top + [0, 0, h0], np.zeros(3), contact=ContactModel(e_n=e, mu=0.5, rest_height=1e-3))
    assert res.success and res.status == "rest", res.message
    k = res.n_contacts
    assert k == int(np.ceil(np.log(1e-3 / h0) / np.log(e * e)))  # first predicted apex below 1 mm
    apex = np.array([c.apex_height for c in res.contacts])
    np.testing.assert_allclose(apex[1:] / apex[:-1], e * e, rtol=0.01)  # apex heights fall as e_n^2
    t = np.array([c.time for c in res.contacts])
    dt = np.diff(t)
    np.testing.assert_allclose(dt[1:] / dt[:-1], e, rtol=0.01)  # contact times: geometric series
    t1 = np.sqrt(2 * h0 / g)
    np.testing.assert_allclose(dt[0], 2 * e * t1, rtol=0.01)
    closed = t1 * (1 + 2 * e / (1 - e))
    assert abs(res.rest_time - closed) < 0.01 * closed  # total time to rest within 1 %
    assert np.linalg.norm(res.rest_point[:2]) < 1e-6
    # energy never increases: not at a contact, not along an arc
    jin = np.array([c.jacobi_in for c in res.contacts])
    jout = np.array([c.jacobi_out for c in res.contacts])
    assert (jout < jin).all()
    assert (jin[1:] <= jout[:-1] + 1e-9 * abs(jout[:-1])).all()


def test_energy_never_increases_random_impacts():
    rng = np.random.default_rng(3)
    for _ in range(2000):
        n = rng.standard_normal(3)
        n /= np.linalg.norm(n)
        v = rng.standard_normal(3)
        if v @ n > 0:
            v -= 2 * (v @ n) * n
        e_n, mu, e_t = rng.random(), 2 * rng.random(), rng.random()
        out, regime = impulse(v, n, e_n, mu, e_t)
        assert out @ out <= v @ v * (1 + 1e-12)
        np.testing.assert_allclose(out @ n, -e_n * (v @ n), atol=1e-12)
        vt, ot = v - (v @ n) * n, out - (out @ n) * n
        assert ot @ vt >= -1e-15  # friction never reverses the tangential velocity
        assert regime in ("stick", "slip")


# ------------------------------------------------------------------ slopes and friction


def test_frictionless_slope_conserves_tangential_velocity(cube200):
    p = np.array([80.0, 0.0, 100.0])
    assert np.degrees(_slope(cube200, p)) > 25  # a real slope against local gravity
    v_in = np.array([0.03, 0.02, 0.0]) + 0.08 * cube200.acceleration(p) / np.linalg.norm(cube200.acceleration(p))
    start = p - 0.5 * v_in * 20 + [0, 0, 1.0]  # arrive near p from above
    for mu, expect_same in ((0.0, True), (0.6, False)):
        res = settle(cube200, start, v_in, contact=ContactModel(e_n=0.5, mu=mu, rest_height=1e-4), max_contacts=1)
        c = res.first_contact
        n = c.normal
        vt_in, vt_out = c.v_in - (c.v_in @ n) * n, c.v_out - (c.v_out @ n) * n
        if expect_same:
            np.testing.assert_allclose(vt_out, vt_in, atol=1e-14)
            assert c.regime == "frictionless"
        else:
            assert np.linalg.norm(vt_out) < np.linalg.norm(vt_in) - 1e-4
        np.testing.assert_allclose(c.v_out @ n, -0.5 * (c.v_in @ n), rtol=1e-12)


def test_friction_slides_downhill_and_stops_where_tan_slope_below_mu(cube200):
    mu = 0.3
    start = np.array([85.0, 0.0, 100.0])
    assert np.tan(_slope(cube200, start)) > mu
    res = settle(cube200, start, np.zeros(3), contact=ContactModel(e_n=0.5, mu=mu), slide=SlideOptions(step=0.1))
    assert res.success, res.message
    assert res.slide_distance > 10
    assert np.tan(_slope(cube200, res.rest_point)) < mu
    assert cube200.potential(res.rest_point) > cube200.potential(start)  # went downhill
    # where tan(slope) < mu already, the rover stays
    flat = np.array([30.0, 0.0, 100.0])
    assert np.tan(_slope(cube200, flat)) < mu
    still = settle(cube200, flat, np.zeros(3), contact=ContactModel(mu=mu))
    assert still.success and still.slide_distance == 0
    np.testing.assert_allclose(still.rest_point, flat, atol=1e-9)


# ------------------------------------------------------------------ escape


def test_escape_detected_both_ways(sphere):
    p = sphere.closest_point([0.0, 0.0, 200.0])[0]
    n = sphere.surface_normal(p)
    ve = sphere.escape_speed(p)
    up = settle(sphere, p, 1.2 * ve * n)
    assert up.escaped and up.status == "escaped" and not up.success and up.n_contacts == 0, up.message
    back = settle(sphere, p, 0.8 * ve * n, contact=ContactModel(e_n=0.3))
    assert not back.escaped and back.n_contacts >= 1 and back.success, back.message
    assert back.first_contact.time > 1000
    # a rebound above the escape speed after a landing leaves too
    top = sphere.closest_point([0.0, 0.0, 200.0])[0] + 2 * n
    fast = settle(sphere, top, -1.3 * ve * n, contact=ContactModel(e_n=1.0, mu=0.0))
    assert fast.escaped and fast.n_contacts == 1


# ------------------------------------------------------------------ parameters and errors


def test_per_facet_regions_and_errors(cube200):
    top = cube200.mesh.face_normals[:, 2] > 0.9
    model = ContactModel.regions(cube200, top, inside={"e_n": 0.2}, outside={"e_n": 0.9}, mu=0.1)
    res = settle(cube200, [0.0, 0.0, 101.0], np.zeros(3), contact=model, max_contacts=1)
    assert res.first_contact.e_n == 0.2 and res.first_contact.mu == 0.1
    with pytest.raises(ValueError, match="e_n"):
        ContactModel(e_n=1.5)
    with pytest.raises(ValueError, match="per-facet"):
        settle(cube200, [0.0, 0.0, 101.0], np.zeros(3), contact=ContactModel(e_n=np.full(5, 0.5)))
    with pytest.raises(ValueError, match="inside the body"):
        settle(cube200, [0.0, 0.0, 50.0], np.zeros(3))
    with pytest.raises(ValueError, match="normals"):
        ContactModel(normals="vertex")


def test_smooth_normals_and_budget(sphere):
    p = sphere.closest_point([30.0, 20.0, 200.0])[0]
    n = sphere.surface_normal(p)
    res = settle(sphere, p + 1.0 * n, np.zeros(3), contact=ContactModel(e_n=0.6, normals="smooth"))
    assert res.success
    c = res.first_contact
    radial = c.point / np.linalg.norm(c.point)
    facet = sphere.mesh.face_normals[c.facet]
    assert np.linalg.norm(c.normal - radial) < np.linalg.norm(facet - radial) + 1e-12  # smoothed towards radial
    short = settle(sphere, p + 1.0 * n, np.zeros(3), contact=ContactModel(e_n=0.9), max_contacts=2)
    assert short.status == "budget" and "2 contacts" in short.message and not short.success


def test_hop_result_settle_lands_at_the_target(sphere):
    r0 = sphere.closest_point([0.0, 0.0, 200.0])[0]
    rf = sphere.closest_point([30.0, 0.0, 200.0])[0]
    hop = solve_hop(sphere, r0, rf, 2000.0)
    res = hop.settle(ContactModel(e_n=0.3, mu=0.8))
    assert res.success
    assert np.linalg.norm(res.first_contact.point - rf) < 1e-3
    np.testing.assert_allclose(res.first_contact.time, hop.tof, rtol=1e-6)
    est = landing_travel(res.first_contact.v_in, res.first_contact.normal,
                         float(np.linalg.norm(sphere.acceleration(rf))), res.contact, res.first_contact.facet)
    assert 0 < est < 50 * max(res.travel, 1e-3) + 1.0
    pred = plan_rest_points([hop], sphere, ContactModel(e_n=0.3, mu=0.8), n_samples=6, speed_sigma=0.02, seed=1)
    assert pred[0].success and np.isfinite(pred[0].spread).all()
    np.testing.assert_allclose(pred[0].rest_point, res.rest_point)


def test_plan_path_landing_penalty_prefers_a_slower_steeper_landing():
    """The EA's hop_penalty hook: weight 0 plans exactly as without it; a large weight buys less post-contact
    travel (closed-form estimate and settled) with more delta-v; PlanResult.rest_points reports each hop."""
    b = bodies.sphere(100.0, 3).with_gravity("point_mass")
    s, g = b.closest_point([0.0, 0.0, 200.0])[0], b.closest_point([80.0, 0.0, 200.0])[0]
    c = ContactModel(e_n=0.5, mu=0.5)

    def plan(evolve):
        return plan_path(b, s, g, max_hop=40.0, method="ea", seed=3, search=SearchOptions(body=b),
                         ea=EAOptions(population=6, generations=4, evolve=evolve))

    base = plan(None)
    zero = plan({"hop_penalty": LandingPenalty(b, c, 0.0)})
    pen = LandingPenalty(b, c, 3e-3)
    hook = plan({"hop_penalty": pen})
    assert base.success and hook.success and pen.calls > 0
    np.testing.assert_array_equal(zero.tofs, base.tofs)
    assert zero.total_dv == base.total_dv
    travel = LandingPenalty(b, c, 1.0)
    est_base, est_hook = (sum(travel(h) for h in p.hops) for p in (base, hook))
    assert est_hook < 0.5 * est_base
    assert hook.total_dv > base.total_dv  # the price of the softer landing
    rest_base, rest_hook = base.rest_points(b, c), hook.rest_points(b, c)
    assert all(p.success for p in rest_base + rest_hook) and len(rest_hook) == hook.n_hops
    assert sum(p.travel for p in rest_hook) < sum(p.travel for p in rest_base)
    with pytest.raises(ValueError, match="weight"):
        LandingPenalty(b, c, -1.0)


# ------------------------------------------------------------------ uncertainty


def test_linear_covariance_matches_monte_carlo_on_real_model(itokawa_1k):
    """At small sigma the STM ellipse and the Monte Carlo scatter of first contacts agree: axes within 10 %
    (n = 250: sampling error of an axis ~4.5 %), and within 2 % against the samples' own launch-error covariance
    (no sampling error: only nonlinearity)."""
    b = itokawa_1k
    r0 = b.closest_point([-183.3, 45.81, 70.15])[0]
    rf = b.closest_point(r0 + np.array([12.0, 5.0, 0.0]))[0]
    hop = solve_hop(b, r0, rf, 600.0)
    assert hop.success
    lin = first_contact_covariance(b, r0, hop.v0, speed_sigma=0.005, angle_sigma=0.005)
    assert lin.success and np.linalg.norm(lin.impact_point - rf) < 1e-3
    mc = monte_carlo(b, r0, hop.v0, speed_sigma=0.005, angle_sigma=0.005, n_samples=250, seed=7,
                     first_contact_only=True)
    assert mc.success and np.isfinite(mc.first_points).all()
    np.testing.assert_allclose(mc.first_basis, lin.tangent_basis, atol=1e-12)
    np.testing.assert_allclose(mc.first_semi_axes, lin.semi_axes_1sigma, rtol=0.10)
    d = mc.launch_velocities - hop.v0
    B, S = lin.tangent_basis, lin.sensitivity
    own = np.sqrt(np.linalg.eigvalsh(B @ S @ np.cov(d.T) @ S.T @ B.T))[::-1]
    np.testing.assert_allclose(mc.first_semi_axes, own, rtol=0.02)


def test_seeded_monte_carlo_identical_across_executors(small_sphere):
    p = small_sphere.closest_point([0.0, 0.0, 200.0])[0]
    n = small_sphere.surface_normal(p)
    v0 = 0.02 * n + np.array([0.015, 0.0, 0.0])
    kw = dict(contact=ContactModel(), speed_sigma=0.05, angle_sigma=0.05, e_n_range=(0.3, 0.6),
              mu_range=(0.2, 0.8), n_samples=8, seed=11)
    ref = monte_carlo(small_sphere, p, v0, **kw)
    assert ref.success and ref.rested.all() and len(set(ref.e_n)) == 8
    runs = []
    with ThreadPoolExecutor(2) as ex:
        runs.append(monte_carlo(small_sphere, p, v0, executor=ex, chunksize=3, **kw))
    with ProcessPoolExecutor(2) as ex:
        runs.append(monte_carlo(small_sphere, p, v0, executor=ex, **kw))
    with ThreadPoolExecutor(1) as ex:
        runs.append(monte_carlo(small_sphere, p, v0, executor=ex, chunksize=1, **kw))
    for r in runs:
        np.testing.assert_array_equal(r.rest_points, ref.rest_points)
        np.testing.assert_array_equal(r.first_points, ref.first_points)
        np.testing.assert_array_equal(r.n_contacts, ref.n_contacts)
        assert r.status == ref.status
    other = monte_carlo(small_sphere, p, v0, **{**kw, "seed": 12})
    assert not np.array_equal(other.rest_points, ref.rest_points)
    dens, xe, ye = ref.density_map(small_sphere, bins=(36, 18))
    area = np.diff(xe)[None, :] * np.diff(ye)[:, None]
    np.testing.assert_allclose((dens * area).sum(), ref.rested.mean())


def test_monte_carlo_on_dask(small_sphere):
    distributed = pytest.importorskip("distributed")
    p = small_sphere.closest_point([0.0, 0.0, 200.0])[0]
    v0 = 0.02 * small_sphere.surface_normal(p) + np.array([0.015, 0.0, 0.0])
    kw = dict(speed_sigma=0.05, angle_sigma=0.05, e_n_range=(0.3, 0.6), n_samples=4, seed=5)
    ref = monte_carlo(small_sphere, p, v0, **kw)
    with distributed.Client(processes=False, n_workers=1, threads_per_worker=2, dashboard_address=None) as client:
        got = monte_carlo(small_sphere, p, v0, executor=client, chunksize=1, **kw)
    np.testing.assert_array_equal(got.rest_points, ref.rest_points)


def test_plots(small_sphere, tmp_path):
    import matplotlib

    matplotlib.use("Agg")
    p = small_sphere.closest_point([0.0, 0.0, 200.0])[0]
    n = small_sphere.surface_normal(p)
    res = settle(small_sphere, p, 0.02 * n + [0.01, 0, 0], contact=ContactModel(e_n=0.6, mu=0.3))
    fig = res.plot(small_sphere, path=tmp_path / "b.png")
    assert (tmp_path / "b.png").stat().st_size > 1000 and len(fig.axes) == 2
    mc = monte_carlo(small_sphere, p, 0.02 * n + [0.01, 0, 0], speed_sigma=0.05, n_samples=4, seed=1)
    mc.plot_density(small_sphere, path=tmp_path / "d.png")
    assert (tmp_path / "d.png").stat().st_size > 1000


def test_uncertainty_failures_are_explicit(small_sphere):
    p = small_sphere.closest_point([0.0, 0.0, 200.0])[0]
    n = small_sphere.surface_normal(p)
    lin = first_contact_covariance(small_sphere, p, 1.2 * small_sphere.escape_speed(p) * n, speed_sigma=0.01,
                                   max_time=2e4)
    assert not lin.success and np.isnan(lin.semi_axes_1sigma).all() and "no first contact" in lin.message
    with pytest.raises(ValueError, match="max_contact"):
        monte_carlo(small_sphere, p, 0.02 * n, n_samples=2, seed=1, settle_options={"max_contact": 3})
    with pytest.raises(ValueError, match="e_n_range"):
        monte_carlo(small_sphere, p, 0.02 * n, n_samples=2, seed=1, e_n_range=(0.5, 1.5))
    with pytest.raises(ValueError, match="executor"):
        monte_carlo(small_sphere, p, 0.02 * n, n_samples=2, seed=1, executor=object())


@pytest.mark.slow
@pytest.mark.parametrize("name, figures", [
    ("touchdown_mascot_ryugu", ["touchdown_mascot_ryugu.png", "touchdown_mascot_ryugu_density.png"]),
    ("touchdown_philae_67p", ["touchdown_philae_67p_0deg.png", "touchdown_philae_67p_20deg.png"]),
    ("touchdown_planning_tradeoff", ["touchdown_planning_tradeoff.png"]),
    ("touchdown_planning", []),
])
def test_touchdown_example_quick_mode(name, figures, tmp_path):
    """Each touchdown example runs in --quick mode on the shared model and draws its figures (or skips, saying
    which file is missing); the planning example's landing penalty must cut the predicted and settled travel."""
    import os
    import re
    import subprocess
    import sys
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    cmd = [sys.executable, str(root / "examples" / f"{name}.py"), "--quick"]
    if figures:
        cmd += ["--out", str(tmp_path)]
    res = subprocess.run(cmd, capture_output=True, text=True, timeout=900, cwd=tmp_path,
                         env={**os.environ, "MPLBACKEND": "Agg", "PYTHONPATH": str(root)})
    assert res.returncode == 0, f"{name} failed:\n{res.stdout[-3000:]}\n{res.stderr[-3000:]}"
    if res.stdout.startswith("skipped:"):
        pytest.skip(res.stdout.strip().splitlines()[-1])
    for f in figures:
        assert (tmp_path / f).is_file(), f
    if name == "touchdown_planning":
        m = re.search(r"costs \+([0-9.]+) cm/s .* predicted travel by (-[0-9.]+) m, the settled travel by "
                      r"(-[0-9.]+) m", res.stdout)
        assert m, res.stdout[-2000:]
        assert float(m.group(1)) > 0 and float(m.group(2)) < 0 and float(m.group(3)) < 0
