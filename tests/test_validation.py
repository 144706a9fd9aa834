"""Issue 15: one validation layer, trustworthy misses, bounded hop solves, a planner that takes the direct hop.

Each ``test_class*`` test is written from the issue's reproduction and failed on the code before the fix.
"""

from __future__ import annotations

import math
import time

import numpy as np
import pytest
from typer.testing import CliRunner

from hopopt import _validate as V
from hopopt import bodies
from hopopt.body import Body
from hopopt.cli import app
from hopopt.hop import MAX_SPIN_BREAKUP, MAX_TOF_PERIODS, HopError, solve_hop, trusted_rtol
from hopopt.planning.plan import plan_path


@pytest.fixture(scope="module")
def lumpy():
    """itokawa_like with 1280 facets (exact field, 12.1 h spin): a hop costs ~0.3 s."""
    return bodies.itokawa_like(3)


@pytest.fixture(scope="module")
def hop_ends(lumpy):
    return lumpy.closest_point([100.0, 0, 0])[0], lumpy.closest_point([60.0, 60.0, 20.0])[0]


@pytest.fixture(scope="module")
def ball():
    return bodies.sphere(100.0, 2).with_gravity("point_mass")


# ---------------------------------------------------------------------- the checkers
@pytest.mark.parametrize("fn, args, bad, needle", [
    (V.positive, ("tol", "m"), float("nan"), "finite"),
    (V.positive, ("tol", "m"), "0.001", "string"),
    (V.positive, ("tol", "m"), True, "number"),
    (V.positive, ("tol", "m"), 0.0, "> 0"),
    (V.positive, ("tol", "m"), np.ones(2), "single number"),
    (V.nonnegative, ("surface_tol", "m"), -1e-9, ">= 0"),
    (V.nonnegative, ("surface_tol", "m"), float("inf"), "finite"),
    (V.probability, ("goal_bias",), 1.5, "[0, 1]"),
    (V.probability, ("goal_bias",), float("nan"), "finite"),
    (V.rtol, ("rtol",), -1e-9, "(0, 0.1]"),
    (V.rtol, ("rtol",), 0.5, "(0, 0.1]"),
    (V.positive_int, ("max_iter",), 0, ">= 1"),
    (V.positive_int, ("max_iter",), 2.5, "integer"),
    (V.positive_int, ("max_iter",), "3", "integer"),
    (V.nonnegative_int, ("max_iter",), -1, ">= 0"),
    (V.seed, ("seed",), -1, "seed"),
    (V.seed, ("seed",), 1.5, "integer"),
    (V.seed, ("seed",), "abc", "integer"),
    (V.vector3, ("r0",), [1.0, 2.0], "shape (3,)"),
    (V.vector3, ("r0",), [1.0, np.nan, 2.0], "finite"),
    (V.vector3, ("r0",), "1,2,3", "3 numbers"),
    (V.vector3, ("r0",), {"x": 1}, "r0"),
    (V.boolean, ("snap",), "no", "True or False"),
    (V.boolean, ("snap",), 0, "True or False"),
    (V.choice, ("method", ("rrt", "ea")), "RRT", "'rrt'"),
    (V.choice, ("method", ("rrt", "ea")), None, "'rrt'"),
    (V.body, ("body",), "itokawa", "Body"),
])
def test_checkers_reject_with_the_argument_name(fn, args, bad, needle):
    with pytest.raises(ValueError) as ei:
        fn(bad, *args)
    msg = str(ei.value)
    assert args[0] in msg and needle in msg, msg


def test_checkers_accept_and_convert():
    assert V.positive(np.float32(2.5), "x") == 2.5 and isinstance(V.positive(3, "x"), float)
    assert V.positive(np.array(4.0), "x") == 4.0
    assert V.positive_int(1e3, "n") == 1000 and isinstance(V.positive_int(np.int64(3), "n"), int)
    assert V.probability(0, "p") == 0.0 and V.probability(1, "p") == 1.0
    assert V.real(math.inf, "x", allow_inf=True) == math.inf
    g = np.random.default_rng(1)
    assert V.seed(g) is g
    assert V.seed(7).random() == np.random.default_rng(7).random()
    np.testing.assert_array_equal(V.vector3((1, 2, 3), "r"), [1.0, 2.0, 3.0])
    assert V.optional(V.positive, None, "x") is None
    assert V.boolean(np.bool_(True), "b") is True


# ---------------------------------------------------------------------- class 3
def test_class3_loose_rtol_cannot_report_a_false_miss(lumpy, hop_ends):
    """Before: rtol=1e-2 gave success with miss 5e-5 m while verify() gave 43 mm (the miss was the loose arc's)."""
    h = solve_hop(lumpy, *hop_ends, 1800.0, rtol=1e-2, on_failure="return")
    assert h.success, h.message
    assert h.miss <= 1e-3
    true_miss = h.verify()  # LSODA at rtol 1e-11 on the exact field
    assert true_miss <= 1e-3, true_miss
    assert h.rtol <= trusted_rtol(1e-3)
    assert "rtol=0.01 capped" in h.message
    # a tolerance that is already trusted is used as given
    h2 = solve_hop(lumpy, *hop_ends, 1800.0, tol=0.02, rtol=1e-7, on_failure="return")
    assert h2.success and h2.rtol == 1e-7 and "capped" not in h2.message
    assert h2.verify() <= 0.02


# ---------------------------------------------------------------------- class 4
def test_class4_nan_surface_tol_rejected(lumpy, hop_ends):
    """Before: surface_tol=nan accepted r0 1 km above the surface and returned success."""
    r0, rf = hop_ends
    up = r0 + 1000.0 * r0 / np.linalg.norm(r0)
    with pytest.raises(ValueError, match="surface_tol"):
        solve_hop(lumpy, up, rf, 1800.0, surface_tol=float("nan"), on_failure="return")
    with pytest.raises(ValueError, match="r0=.* above the surface"):
        solve_hop(lumpy, up, rf, 1800.0, on_failure="return")


@pytest.mark.parametrize("kw, name", [
    ({"tol": "0.001"}, "tol"), ({"tol": float("nan")}, "tol"), ({"rtol": -1e-9}, "rtol"),
    ({"max_iter": -1}, "max_iter"), ({"max_iter": 2.5}, "max_iter"), ({"surface_tol": -1.0}, "surface_tol"),
    ({"polish_tol": 0.0}, "polish_tol"), ({"guess": [0.0, 0.1]}, "guess"), ({"method": "euler"}, "method"),
    ({"way": "sideways"}, "way"), ({"on_failure": "ignore"}, "on_failure"), ({"clearance": "yes"}, "clearance"),
    ({"max_evaluations": 0}, "max_evaluations"), ({"max_wall_time": -1.0}, "max_wall_time"),
])
def test_class4_solve_hop_rejects_bad_options(ball, kw, name):
    a, b = ball.mesh.vertices[0], ball.mesh.vertices[5]
    with pytest.raises(ValueError, match=name):
        solve_hop(ball, a, b, 900.0, **{"on_failure": "return", **kw})


@pytest.mark.parametrize("kw, name", [
    ({"goal_bias": float("nan")}, "goal_bias"), ({"goal_bias": 1.5}, "goal_bias"),
    ({"tof_std": float("nan")}, "tof_std"), ({"tof_mean": -100.0}, "tof_mean"), ({"seed": -1}, "seed"),
    ({"seed": 1.5}, "seed"), ({"surface_tol": float("nan")}, "surface_tol"), ({"verify_tol": 0.0}, "verify_tol"),
    ({"rrt_iterations": 0}, "rrt_iterations"), ({"search_rtol": -1e-7}, "search_rtol"),
    ({"cone_margin_deg": 50.0}, "cone_margin_deg"), ({"snap": "yes"}, "snap"), ({"max_hop": "50"}, "max_hop"),
    ({"delta_range": (10.0,)}, "delta_range"), ({"waypoints": 5}, "waypoints"),
    ({"search_body": "coarse"}, "search_body"), ({"executor": 4}, "executor"), ({"method": "astar"}, "method"),
])
def test_class4_plan_path_rejects_bad_options(ball, kw, name):
    a, b = ball.closest_point([100.0, 0, 0])[0], ball.closest_point([0, 100.0, 0])[0]
    with pytest.raises(ValueError, match=name):
        plan_path(ball, a, b, **kw)


@pytest.fixture(scope="module")
def runner():
    return CliRunner()


@pytest.mark.parametrize("args, name", [
    (["info", "sphere", "--period", "0"], "--period"),
    (["info", "sphere", "--density", "nan"], "--density"),
    (["info", "sphere", "--seed", "-1"], "--seed"),
    (["hop", "sphere", "--from", "100,0,0", "--to", "0,100,0", "--tof", "1h", "--surface-tol", "nan"],
     "--surface-tol"),
    (["hop", "sphere", "--from", "100,0,0", "--to", "0,100,0", "--tof", "1h", "--tol", "nan"], "--tol"),
    (["plan", "sphere", "--from", "100,0,0", "--to", "0,100,0", "--seed", "-1"], "--seed"),
    (["plan", "sphere", "--from", "100,0,0", "--to", "0,100,0", "--population", "-3"], "--population"),
    (["swarm", "sphere", "-n", "0"], "n_rovers"),
    (["swarm", "sphere", "--comm-range", "nan"], "comm_range"),
    (["swarm", "sphere", "--seed", "-2"], "--seed"),
])
def test_class4_cli_rejects_bad_options(runner, args, name):
    """Before: --period 0 meant no spin (the library rejects 0) and --surface-tol nan exited 0."""
    res = runner.invoke(app, args)
    assert res.exit_code == 1, res.output
    assert "hopopt: error:" in res.output and name in res.output, res.output
    assert "Traceback" not in res.output


def test_class4_cli_nan_surface_tol_does_not_accept_far_points(runner):
    res = runner.invoke(app, ["hop", "sphere", "--from", "1100,0,0", "--to", "0,100,0", "--tof", "1h",
                              "--surface-tol", "nan", "--gravity", "point_mass"])
    assert res.exit_code == 1 and "--surface-tol" in res.output


# ---------------------------------------------------------------------- class 5
def test_class5_orbit_length_tof_rejected_quickly(lumpy, hop_ends):
    """Before: tof = 1e6 s ran ~40 s here (and past 600 s on the full model) before failing."""
    t0 = time.perf_counter()
    with pytest.raises(ValueError, match=r"tof=1e\+06 s is .* orbital periods"):
        solve_hop(lumpy, *hop_ends, 1e6, on_failure="return")
    assert time.perf_counter() - t0 < 5.0  # a check, not a run (generous for a loaded machine)
    T = 2 * np.pi * np.sqrt(lumpy.radius**3 / lumpy.gm)
    h = solve_hop(lumpy, *hop_ends, 0.5 * MAX_TOF_PERIODS * T, on_failure="return", max_evaluations=20_000)
    assert h.gravity_evaluations > 0  # still attempted


def test_class5_spin_far_above_breakup_rejected(lumpy, hop_ends):
    """Before: a 1 s rotation period ran for more than 200 s."""
    fast = Body(lumpy.mesh, lumpy.density, 1.0, name="spinner")
    with pytest.raises(ValueError, match="rotation_period=1 s"):
        solve_hop(fast, *hop_ends, 1800.0, on_failure="return")
    wb = np.sqrt(lumpy.gm / lumpy.radius**3)
    ok = Body(lumpy.mesh, lumpy.density, 2 * np.pi / (0.5 * MAX_SPIN_BREAKUP * wb), name="quick")
    solve_hop(ok, *hop_ends, 600.0, on_failure="return", max_evaluations=20_000)  # no ValueError


def test_class5_evaluation_budget_stops_the_solve(lumpy, hop_ends):
    h = solve_hop(lumpy, *hop_ends, 1e5, on_failure="return", max_evaluations=3000)
    assert not h.success
    assert "evaluation budget exhausted" in h.message and "max_evaluations=3000" in h.message
    # the budget is checked between arcs: at most one arc's line search beyond it
    assert h.gravity_evaluations < 3000 + 20_000
    with pytest.raises(HopError, match="evaluation budget"):
        solve_hop(lumpy, *hop_ends, 1e5, max_evaluations=3000)


def test_class5_wall_budget_stops_the_solve(lumpy, hop_ends):
    h = solve_hop(lumpy, *hop_ends, 1e5, on_failure="return", max_wall_time=1e-6)
    assert not h.success and "wall-time budget exhausted" in h.message
    assert h.iterations == 0


# ---------------------------------------------------------------------- class 10
@pytest.fixture(scope="module")
def near_pair(lumpy):
    return lumpy.closest_point([-150.0, 0, 200])[0], lumpy.closest_point([-60.0, 20.0, 200])[0]


@pytest.mark.parametrize("max_hop", [1000.0, 5000.0])
def test_class10_long_range_takes_the_direct_hop(lumpy, near_pair, max_hop):
    """Before: max_hop=5000 for a goal 82 m away gave "the goal is not within Delta = 5000 m"."""
    s, g = near_pair
    p = plan_path(lumpy, s, g, max_hop=max_hop, seed=1)
    assert p.success, p.message
    assert p.n_hops == 1
    np.testing.assert_allclose(p.chords, [np.linalg.norm(g - s)], rtol=1e-12)
    assert p.hops[0].admissible and p.margins["verify_miss"][0] <= 0.1


def test_class10_goal_at_the_start_is_a_zero_hop_plan(lumpy, near_pair):
    """Before: a goal 1 mm away gave two 49 m hops."""
    s, _ = near_pair
    g = lumpy.closest_point(s + np.array([0.0, 1e-3, 0.0]))[0]
    p = plan_path(lumpy, s, g, max_hop=50.0, seed=1)
    assert p.success and p.n_hops == 0 and p.hops == [] and p.total_dv == 0.0
    assert "no hop needed" in p.message
    g2 = lumpy.closest_point(s + np.array([0.0, 0.2, 0.0]))[0]
    p2 = plan_path(lumpy, s, g2, max_hop=50.0, seed=1)
    assert p2.success and p2.n_hops == 1 and p2.chords[0] < 0.25, (p2.n_hops, p2.chords)


def test_class10_repeated_waypoint_is_a_clear_error(ball):
    a, b = ball.closest_point([100.0, 0, 0])[0], ball.closest_point([0, 100.0, 0])[0]
    with pytest.raises(ValueError, match="coincide"):
        plan_path(ball, a, b, waypoints=[a + [0, 0, 1e-3]], snap=True)
