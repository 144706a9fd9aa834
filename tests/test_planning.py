"""Multi-hop planning: surface RRT, evolutionary optimiser, plan_path (paper Figures 4, 6, 7).

Logic tests run on a 100 m sphere with point-mass gravity (hops cost ~50 ms);
the paper's scenarios run on the Gaskell Itokawa model (search on the 4k
decimation, final hops solved and verified on the full 49k-facet model).
"""

from __future__ import annotations

import math
import warnings
from concurrent.futures import ProcessPoolExecutor

import numpy as np
import pytest

import hopopt
from hopopt.planning.evolution import FAIL_COST, hop_cost
from hopopt.planning.rrt import Edge, HopOracle, steer, surface_rrt

FIG6_START = [-144.0, 53.21, 84.67]
FIG6_GOAL = [222.5, -49.89, 49.26]
FIG7_START = [-239.4, 88.88, 17.58]
FIG7_GOAL = [281.4, -10.15, 15.31]          # 0.805 m inside the Gaskell mesh
FIG7_WAYPOINTS = [[-64.27, -122.3, 40.22], [135.9, -40.59, 107.9]]
CONE = math.radians(45.0)


def _check_plan(plan, max_hop, verify_tol=0.5):
    """Every hop: chord <= max_hop, below escape, cones <= 45 deg, clear, lands on its next node."""
    assert plan.success, plan.message
    assert len(plan.hops) == plan.n_hops == len(plan.nodes) - 1 >= 1
    for i, h in enumerate(plan.hops):
        assert np.linalg.norm(plan.nodes[i + 1] - plan.nodes[i]) <= max_hop + 1e-9
        assert np.array_equal(h.r0, plan.nodes[i]) and np.array_equal(h.rf, plan.nodes[i + 1])
        assert h.delta_v < h.escape_speed
        assert h.launch_angle <= CONE + 1e-12 and h.landing_angle <= CONE + 1e-12
        assert h.clearance > 0
        assert plan.margins["verify_miss"][i] <= verify_tol
    assert plan.total_dv == pytest.approx(sum(h.delta_v for h in plan.hops), rel=1e-12)
    for k in ("escape", "launch_cone_deg", "landing_cone_deg", "clearance", "range"):
        assert (plan.margins[k] >= 0).all(), k


# ---------------------------------------------------------------------- building blocks
def test_steer_respects_range_and_surface(ball):
    a = ball.closest_point([100.0, 0, 0])[0]
    n_near, far_steps = 0, []
    for p in ball.sample_surface(200, seed=1)[0]:
        q = steer(ball, a, p, 30.0)
        assert q is not None  # no min_step: every distinct target gives a step
        assert np.linalg.norm(q - a) <= 30.0 + 1e-9
        assert abs(ball.signed_height(q)) < 1e-6
        if np.linalg.norm(p - a) <= 30.0:  # a surface target within range is reached exactly
            np.testing.assert_allclose(q, p, atol=1e-6)
            n_near += 1
        else:  # a far one: a step toward it, about Delta long unless the target is nearly antipodal
            assert np.linalg.norm(q - p) < np.linalg.norm(a - p)
            far_steps.append(np.linalg.norm(q - a))
    assert n_near >= 1 and len(far_steps) >= 100
    assert np.median(far_steps) >= 0.8 * 30.0  # measured 0.85: the projection onto the ball shortens it
    assert steer(ball, a, a + 1e-12, 30.0) is None
    assert steer(ball, a, ball.closest_point([100.0, 5.0, 0])[0], 30.0, min_step=6.0) is None


def test_tof_default_scales_with_gravity_and_draws_positive(ball, ends):
    o = HopOracle(ball)
    a, _ = ends
    b = steer(ball, a, ends[1], 40.0)
    mu, sd = o.tof_params(a, b)
    assert sd == pytest.approx(0.15 * mu)
    # flat-ground scale sqrt(2 d / g) times tan(elevation) with elevation in [30, 75] deg
    g = ball.gm / 100.0**2
    base = math.sqrt(2 * np.linalg.norm(b - a) / g)
    assert base * math.sqrt(math.tan(math.radians(30))) <= mu <= base * math.sqrt(math.tan(math.radians(75)))
    rng = np.random.default_rng(3)
    draws = [o.sample_tof(rng, a, b) for _ in range(200)]
    assert min(draws) > 0
    assert np.mean(draws) == pytest.approx(mu, rel=0.05)
    o2 = HopOracle(ball, tof_mean=1000.0, tof_std=10.0)
    assert o2.tof_params(a, b) == (1000.0, 10.0)


def test_penalty_cost_eq10():
    """J per hop = |v0| + 100 * (speed excess^2 + cone excess [rad]^2); failures cost FAIL_COST."""
    e = Edge(np.zeros(3), np.array([10.0, 0, 0]), 100.0, np.array([0.03, 0.0, 0.04]), True, "ok",
             escape_speed=0.04, launch_angle=CONE + 0.1, landing_angle=0.2, clearance=1.0)
    c, adm = hop_cost(e, 10.0, 50.0, CONE)
    assert c == pytest.approx(0.05 + 100 * (0.01**2 + 0.1**2))
    assert not adm
    ok = Edge(np.zeros(3), np.array([10.0, 0, 0]), 100.0, np.array([0.03, 0.0, 0.0]), True, "ok",
              escape_speed=0.1, launch_angle=0.5, landing_angle=0.5, clearance=1.0)
    assert hop_cost(ok, 10.0, 50.0, CONE) == (pytest.approx(0.03), True)
    assert hop_cost(ok, 60.0, 50.0, CONE)[0] == pytest.approx(FAIL_COST * 1.2)
    buried = Edge(**{**ok.__dict__, "clearance": -2.0})
    assert hop_cost(buried, 10.0, 50.0, CONE)[0] == pytest.approx(0.03 + 1.0 + 100 * 4.0)
    assert hop_cost(None, 10.0, 50.0, CONE) == (FAIL_COST, False)


@pytest.mark.parametrize("lazy, star", [(True, False), (False, False), (False, True)])
def test_rrt_modes_find_admissible_paths(ball, ends, lazy, star):
    o = HopOracle(ball)
    r = surface_rrt(o, *ends, delta=40.0, rng=np.random.default_rng(5), iterations=60 if star else 300,
                    lazy=lazy, star=star, stop_at_goal=not star)
    assert r.success, r.message
    assert np.array_equal(r.path[0], ends[0]) and np.array_equal(r.path[-1], ends[1])
    assert len(r.edges) == len(r.path) - 1
    for e, a, b in zip(r.edges, r.path[:-1], r.path[1:], strict=True):
        assert e.admissible and np.array_equal(e.r0, a) and np.array_equal(e.rf, b)
        assert e.chord <= 40.0 + 1e-9
    assert r.cost == pytest.approx(r.total_delta_v)
    assert o.hops_solved >= len(r.edges)


def test_plan_rrt_on_sphere_is_verified(ball, ends):
    plan = hopopt.plan_path(ball, *ends, max_hop=40.0, method="rrt", seed=2)
    _check_plan(plan, 40.0, verify_tol=1e-3)
    assert plan.hops_solved > 0 and plan.gravity_evaluations > 0
    assert set(plan.timings) >= {"rrt", "ea", "refine", "verify", "total"}
    assert "total Delta-v" in plan.table()


def test_ea_improves_on_its_initial_population_and_records_history(ball, ends):
    plan = hopopt.plan_path(ball, *ends, max_hop=40.0, delta_range=(25.0, 40.0), method="ea", seed=4,
                            population=6, generations=6)
    _check_plan(plan, 40.0, verify_tol=1e-3)
    hb, hm = plan.history_best, plan.history_mean
    assert len(hb) == len(hm) == 7
    assert (np.diff(hb) <= 1e-15).all()           # elitist: the best never gets worse
    assert (hb <= hm + 1e-15).all()
    assert hb[-1] < hb[0]                          # and the EA actually improved it
    assert plan.search_dv == pytest.approx(hb[-1], rel=1e-9)


def test_same_seed_same_plan_bit_for_bit_and_worker_independent(ball, ends):
    kw = dict(max_hop=40.0, method="ea", population=3, generations=2)
    p1 = hopopt.plan_path(ball, *ends, seed=11, **kw)
    p2 = hopopt.plan_path(ball, *ends, seed=11, **kw)
    with ProcessPoolExecutor(2) as ex:
        p3 = hopopt.plan_path(ball, *ends, seed=11, executor=ex, **kw)
    p4 = hopopt.plan_path(ball, *ends, seed=12, **kw)
    for p in (p2, p3):
        assert np.array_equal(p.nodes, p1.nodes) and np.array_equal(p.tofs, p1.tofs)
        assert np.array_equal(np.array([h.v0 for h in p.hops]), np.array([h.v0 for h in p1.hops]))
        assert np.array_equal(p.history_best, p1.history_best)
        assert np.array_equal(p.history_mean, p1.history_mean)
    assert not (p4.nodes.shape == p1.nodes.shape and np.array_equal(p4.nodes, p1.nodes))


def test_waypoints_on_sphere_are_visited_in_order(ball):
    s = ball.closest_point([100.0, 0, 0])[0]
    w = ball.closest_point([0.0, 100.0, 0])[0]
    g = ball.closest_point([0.0, 0.0, 100.0])[0]
    plan = hopopt.plan_path(ball, s, g, waypoints=[w], max_hop=40.0, method="rrt", seed=1)
    _check_plan(plan, 40.0, verify_tol=1e-3)
    assert len(plan.legs) == 2
    (a0, a1), (b0, b1) = plan.legs
    assert a0 == 0 and a1 == b0 and b1 == plan.n_hops
    assert np.array_equal(plan.nodes[a1], w)


# ---------------------------------------------------------------------- bad inputs
def test_bad_inputs(ball, ends):
    s, g = ends
    with pytest.raises(ValueError, match="max_hop"):
        hopopt.plan_path(ball, s, g, max_hop=0.0)
    with pytest.raises(ValueError, match="max_hop"):
        hopopt.plan_path(ball, s, g, max_hop=-5.0)
    with pytest.raises(ValueError, match="method"):
        hopopt.plan_path(ball, s, g, method="astar")
    with pytest.raises(ValueError, match=r"start=.*above the surface.*snap=True"):
        hopopt.plan_path(ball, s * 1.05, g)
    with pytest.raises(ValueError, match=r"goal=.*inside"):
        hopopt.plan_path(ball, s, g * 0.9)
    with pytest.raises(ValueError, match=r"waypoints\[0\]=.*inside"):
        hopopt.plan_path(ball, s, g, waypoints=[[0.0, 0.0, 0.0]])
    with pytest.raises(ValueError, match=r"waypoints\[0\]=.*inside"):
        hopopt.plan_path(ball, s, g, waypoints=[[0.0, 50.0, 0.0]], snap=True)
    with pytest.raises(ValueError, match="delta_range"):
        hopopt.plan_path(ball, s, g, max_hop=40.0, delta_range=(20.0, 60.0), method="ea")


def test_snap_moves_an_off_surface_start_with_a_warning(ball, ends):
    s, g = ends
    with pytest.warns(UserWarning, match="start=.*snapped"):
        plan = hopopt.plan_path(ball, s * 1.05, g, max_hop=40.0, snap=True, seed=1)
    assert plan.success, plan.message
    assert np.allclose(plan.nodes[0], s, atol=1e-6)


def test_no_path_within_budget_reports_why(ball, ends):
    plan = hopopt.plan_path(ball, *ends, max_hop=40.0, rrt_iterations=3, seed=1)
    assert not plan.success
    assert "RRT iterations" in plan.message and plan.hops == []
    ea = hopopt.plan_path(ball, *ends, max_hop=40.0, rrt_iterations=3, method="ea", population=2, generations=1,
                          seed=1)
    assert not ea.success and "attempts" in ea.message


# ---------------------------------------------------------------------- the paper's scenarios (real model)
@pytest.mark.slow
def test_figure6_delta50_on_gaskell_itokawa(itokawa_full, itokawa_4k):
    """Figure 6 scenario, Delta = 50 m: searched on the 4k model, every hop verified on the full model."""
    plan = hopopt.plan_path(itokawa_full, FIG6_START, FIG6_GOAL, max_hop=50.0, method="ea", seed=0,
                            search_body=itokawa_4k, population=2, generations=1, inject=1)
    _check_plan(plan, 50.0, verify_tol=0.5)       # verify_miss: LSODA re-propagation on the exact full field
    assert all(h.fidelity.endswith("exact") for h in plan.hops)
    assert all(h._body is not None and len(h._body.mesh.faces) == len(itokawa_full.mesh.faces) for h in plan.hops)
    assert np.linalg.norm(plan.nodes[0] - FIG6_START) < 0.02
    assert np.linalg.norm(plan.nodes[-1] - FIG6_GOAL) < 0.02
    assert plan.search_dv == pytest.approx(plan.history_best[-1], rel=1e-9)


@pytest.mark.slow
def test_figure6_refined_beats_ea_on_gaskell_itokawa(itokawa_full, itokawa_4k):
    """Figure 6 with refinement (EA seed, SCP refinement on the 4k search model, final hops on the full model):
    every constraint holds on the full model and the refined total Delta-v is at most the EA's best."""
    plan = hopopt.plan_path(itokawa_full, FIG6_START, FIG6_GOAL, max_hop=50.0, method="ea+scp", seed=0,
                            search_body=itokawa_4k, population=2, generations=1, inject=1)
    _check_plan(plan, 50.0, verify_tol=0.5)
    assert plan.refined_dv is not None and plan.refined_dv <= plan.search_dv, (plan.refined_dv, plan.search_dv)
    # the returned (full-model) plan is the refined path, not the EA's fallback, and is cheaper than the EA's best
    assert "refined path failed" not in plan.message, plan.message
    assert plan.total_dv <= plan.search_dv, (plan.total_dv, plan.search_dv)


@pytest.mark.slow
def test_figure7_waypoints_in_order_goal_snapped(itokawa_4k):
    """Figure 7 (right): two waypoints visited in order; the goal (0.8 m inside the full mesh, 0.66 m inside
    the 4k one used here to keep the test short; search on its fast field) is snapped with a warning."""
    with warnings.catch_warnings(record=True) as rec:
        warnings.simplefilter("always")
        plan = hopopt.plan_path(itokawa_4k, FIG7_START, FIG7_GOAL, waypoints=FIG7_WAYPOINTS, max_hop=50.0,
                                method="rrt", seed=0, goal_bias=0.5)
    msgs = [str(w.message) for w in rec if issubclass(w.category, UserWarning)]
    assert any(m.startswith("goal=") and "inside" in m and "snapped" in m for m in msgs), msgs
    _check_plan(plan, 50.0, verify_tol=0.5)
    assert len(plan.legs) == 3
    idx = [lg[1] for lg in plan.legs[:2]]
    for k, w in zip(idx, FIG7_WAYPOINTS, strict=True):
        assert np.linalg.norm(plan.nodes[k] - w) < 0.5
        assert np.array_equal(plan.nodes[k], itokawa_4k.closest_point(w)[0])
    assert idx[0] < idx[1] < plan.n_hops
    assert np.array_equal(plan.nodes[-1], itokawa_4k.closest_point(FIG7_GOAL)[0])
    assert abs(itokawa_4k.signed_height(plan.nodes[-1])) < 1e-6


def test_refinement_methods_do_not_increase_delta_v(ball, ends):
    """ea+scp / ea+refine: the refined path (on the search field) is no worse than the EA's best, and verified."""
    pytest.importorskip("cvxpy")
    plan = hopopt.plan_path(ball, *ends, max_hop=40.0, method="ea+scp", seed=4, population=3, generations=1,
                            refine_options={"max_iter": 6})
    assert plan.success, plan.message
    assert "refine" in plan.stage_results
    assert plan.refined_dv is not None, plan.stage_results["refine"].message
    assert plan.refined_dv <= plan.search_dv + 1e-9
    assert plan.total_dv <= plan.search_dv * (1 + 1e-3)
    assert plan.timings["refine"] > 0


@pytest.mark.slow
def test_fig4_example_runs(tmp_path, itokawa_4k):
    """The Figure 4 example (--quick) writes its PNG and table."""
    import importlib.util
    import sys
    from pathlib import Path

    folder = Path(__file__).resolve().parents[1] / "examples"
    sys.path.insert(0, str(folder))
    try:
        spec = importlib.util.spec_from_file_location("fig4_rrt_sample", folder / "fig4_rrt_sample.py")
        mod = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(mod)
        rc = mod.main(["--quick", "--out", str(tmp_path)])
    finally:
        sys.path.remove(str(folder))
    assert rc == 0
    for name in ("fig4_rrt_sample.png", "fig4_rrt_sample.csv", "fig4_rrt_sample.md"):
        assert (tmp_path / name).stat().st_size > 0, name
    assert len((tmp_path / "fig4_rrt_sample.csv").read_text().strip().splitlines()) >= 2


def test_deprecated_cone_spellings_still_work(ball, ends):
    """Issue 16: one spelling (max_cone_deg / HopLimits); the old ones warn, naming the new one, for a release."""
    from hopopt.constraints import HopLimits
    from hopopt.planning import rrt

    with pytest.warns(DeprecationWarning, match=r"HopOracle\(max_cone_deg=\.\.\.\)"):
        o = HopOracle(ball, cone_max_deg=40.0)
    with pytest.warns(DeprecationWarning, match=r"HopOracle\(min_clearance=\.\.\.\)"):
        o2 = HopOracle(ball, clearance_min=0.5)
    assert o.limits == HopLimits(max_cone_deg=40.0) and o2.limits == HopLimits(min_clearance=0.5)
    assert HopOracle(ball, max_cone_deg=40.0).limits == o.limits
    with pytest.raises(TypeError, match="cone_deg"):
        HopOracle(ball, cone_deg=40.0)
    e = Edge(np.zeros(3), np.array([10.0, 0, 0]), 100.0, np.array([0.03, 0.0, 0.04]), True, "ok", limits=o.limits)
    with pytest.warns(DeprecationWarning, match=r"Edge.limits.max_cone"):
        assert e.cone_max == math.radians(40.0)
    with pytest.warns(DeprecationWarning, match=r"Edge.limits.min_clearance"):
        assert e.clearance_min == 0.0
    with pytest.warns(DeprecationWarning, match="PAPER_LIMITS.max_cone"):
        assert rrt.MAX_CONE == CONE
    a, b = ends
    with pytest.warns(DeprecationWarning, match=r"limits=HopLimits\(max_cone_deg=\.\.\.\)"):
        e = rrt.solve_edge(ball, a, b, 1500.0, cone_max=math.radians(30.0))
    assert e.limits.max_cone_deg == pytest.approx(30.0)


def test_options_objects_are_the_new_spelling_of_plan_path_keywords(ball, ends):
    """Issue 16: plan_path(search=SearchOptions, ea=EAOptions, verify=VerifyOptions, refine=dict); the 29 old
    keywords still work, each with a DeprecationWarning naming its new place, and give the same plan."""
    from hopopt.planning import EAOptions, SearchOptions, VerifyOptions

    new = hopopt.plan_path(ball, *ends, max_hop=40.0, method="ea", seed=4,
                           search=SearchOptions(iterations=120, goal_bias=0.2), ea=EAOptions(population=3,
                                                                                           generations=1),
                           verify=VerifyOptions(tol=0.05))
    as_dicts = hopopt.plan_path(ball, *ends, max_hop=40.0, method="ea", seed=4,
                                search={"iterations": 120, "goal_bias": 0.2}, ea={"population": 3, "generations": 1},
                                verify={"tol": 0.05})
    with pytest.warns(DeprecationWarning) as rec:
        old = hopopt.plan_path(ball, *ends, max_hop=40.0, method="ea", seed=4, rrt_iterations=120, goal_bias=0.2,
                               population=3, generations=1, verify_tol=0.05)
    msgs = {str(w.message) for w in rec if issubclass(w.category, DeprecationWarning)}
    assert ("plan_path(rrt_iterations=...) is deprecated, use plan_path(..., search=SearchOptions(iterations=...))"
            in msgs)
    assert "plan_path(verify_tol=...) is deprecated, use plan_path(..., verify=VerifyOptions(tol=...))" in msgs
    assert new.success
    for p in (as_dicts, old):
        assert np.array_equal(p.nodes, new.nodes) and np.array_equal(p.tofs, new.tofs)
        assert p.total_dv == new.total_dv and np.array_equal(p.history_best, new.history_best)
    with pytest.raises(ValueError, match="SearchOptions.iterations"):
        SearchOptions(iterations=0)
    with pytest.raises(ValueError, match=r"search has unknown keys \['rrt_iterations'\]"):
        hopopt.plan_path(ball, *ends, search={"rrt_iterations": 3})
    with pytest.raises(TypeError, match="max_hops"):
        hopopt.plan_path(ball, *ends, max_hops=3)


def test_surface_rrt_budget_and_total_dv_spellings(ball, ends):
    """max_edge_checks is now lazy=LazyChecks(max_edge_checks=...); total_delta_v is total_dv (old ones warn)."""
    from hopopt.planning.rrt import LazyChecks

    kw = dict(delta=40.0, iterations=300)
    new = surface_rrt(HopOracle(ball), *ends, rng=np.random.default_rng(5), lazy=LazyChecks(max_edge_checks=1), **kw)
    with pytest.warns(DeprecationWarning, match=r"lazy=LazyChecks\(max_edge_checks=\.\.\.\)"):
        old = surface_rrt(HopOracle(ball), *ends, rng=np.random.default_rng(5), max_edge_checks=1, **kw)
    assert not new.success and "edge-check budget of 1 exhausted" in new.message and new.message == old.message
    r = surface_rrt(HopOracle(ball), *ends, rng=np.random.default_rng(5), **kw)
    assert r.success and r.total_dv == pytest.approx(r.cost)
    with pytest.warns(DeprecationWarning, match=r"RRTResult.total_dv"):
        assert r.total_delta_v == r.total_dv
    with pytest.raises(ValueError, match="max_edge_checks"):
        LazyChecks(max_edge_checks=0)
