"""The Ipopt refinement (``refine_ipopt``, transcription "stm") on real bodies and its building blocks.

* the shooting callback's Jacobian is the derivative of its arcs (finite differences);
* the surface chart is exact inside the node's facet;
* a failed refinement returns its seed;
* Figure 6 (seeds 1, 2, 3) and Figure 7 (right, two waypoints) on the full Gaskell Itokawa model:
  ``ea+refine`` returns the refined path, at most the EA's best and SCP's (0.5 %), and every
  constraint holds on the exact field at the returned nodes;
* a few seeded random start/goal pairs on itokawa_like, Gaskell Itokawa and Ryugu (the 60-pair
  campaign is ``benchmarks/refine_campaign.py``).
"""

from __future__ import annotations

import math
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest

import hopopt
from hopopt import bodies
from hopopt.planning.refine import refine_ipopt
from hopopt.planning.shooting import HopArcs, chart, chart_point

FIG6_START = [-144.0, 53.21, 84.67]
FIG6_GOAL = [222.5, -49.89, 49.26]
FIG7_START = [-239.4, 88.88, 17.58]
FIG7_GOAL = [281.4, -10.15, 15.31]
FIG7_WAYPOINTS = [[-64.27, -122.3, 40.22], [135.9, -40.59, 107.9]]
BENCH = Path(__file__).resolve().parents[1] / "benchmarks"


@pytest.fixture(scope="module")
def bilobe():
    return bodies.itokawa_like(subdivisions=3)


def test_arcs_jacobian_matches_finite_differences(bilobe):
    """d(interval end states)/d(r0, v0, tau) of the STM callback equals central differences."""
    b = bilobe  # exact field: smooth, so central differences are accurate
    r0 = b.closest_point([-150.0, 20.0, 60.0])[0]
    r1 = b.closest_point([-120.0, 25.0, 70.0])[0]
    h = hopopt.solve_hop(b, r0, r1, 1500.0)
    arcs = HopArcs(b, [3], rtol=1e-11, stm_rtol=1e-9)
    x = np.concatenate([r0, h.v0, [1500.0]])
    Y, J = arcs.evaluate(x[:, None])
    assert np.linalg.norm(Y[:3, 0] - r1) < 1e-2  # final position = the hop's target
    steps = np.r_[np.full(3, 1e-2), np.full(3, 1e-5), [1e-1]]
    fd = np.empty((Y.shape[0], 7))
    for k in range(7):
        e = np.zeros(7)
        e[k] = steps[k]
        arcs.clear()
        yp, _ = arcs.evaluate((x + e)[:, None])
        arcs.clear()
        ym, _ = arcs.evaluate((x - e)[:, None])
        fd[:, k] = (yp[:, 0] - ym[:, 0]) / (2 * steps[k])
    scale = np.abs(J[0]).max(axis=0)
    err = np.abs(J[0] - fd).max(axis=0) / scale
    # columns d/dr0: the launch point is on the surface, where the field's gradient jumps (density), so the
    # differences straddle two sides; d/dv0 and d/dtau are clean
    assert err[:3].max() < 2e-4 and err[3:].max() < 1e-5, err
    # the NLP's STM tolerance (1e-4, the state's step control) keeps 1e-4 of the Jacobian
    loose = HopArcs(b, [3], rtol=1e-8)
    _, J2 = loose.evaluate(x[:, None])
    assert np.abs(J2[0] - J[0]).max(axis=0) / scale == pytest.approx(np.zeros(7), abs=1e-4)


def test_chart_exact_inside_facet_and_smooth(bilobe):
    """The node chart is the facet's plane near its point (on the mesh), a fitted quadratic farther out."""
    p, _, f = bilobe.surface.closest(np.array([[30.0, 140.0, 20.0]]))
    p, f = p[0], int(f[0])
    n = bilobe.surface_normal(p)
    ch = chart(bilobe, p, f, n, 20.0)
    for a, b in ((1e-3, 0.0), (0.0, -1e-3), (5e-4, 5e-4)):
        q = chart_point(ch, a, b)
        assert abs(float(bilobe.signed_height(q))) < 1e-9
    # farther out the chart follows the terrain (residual well below the move)
    q = chart_point(ch, 6.0, 3.0)
    assert abs(float(bilobe.signed_height(q))) < 0.05 * np.hypot(6.0, 3.0)


def test_failed_refinement_returns_the_seed():
    """An infeasible chord bound: success False, the reason named, the seed path returned unchanged."""
    sphere = bodies.sphere(100.0, 4).with_gravity("point_mass")
    V = sphere.mesh.vertices
    u = V / np.linalg.norm(V, axis=1)[:, None]
    j = int(np.argmin(abs(np.degrees(np.arccos(np.clip(u @ u[0], -1, 1))) - 40.0)))
    mid = sphere.closest_point(0.5 * (V[0] + V[j]))[0]
    nodes = np.stack([V[0], mid, V[j]])
    res = refine_ipopt(sphere, nodes, [1500.0, 1500.0], max_hop=12.0, polish=False, verify=None, max_outer=1)
    assert not res.success
    assert res.stats["returned"] == "seed" and "seed returned" in res.message
    assert np.array_equal(res.nodes, nodes)
    assert res.total_dv == pytest.approx(res.stats["seed_dv"], rel=0, abs=0)
    assert {v.hop for v in res.violations if v.name == "max_hop"} == {0, 1}


def test_stats_and_hessian_options():
    """Both Hessians reach the sphere's closed-form single-hop optimum; Ipopt statistics are reported per pass."""
    sphere = bodies.sphere(100.0, 5).with_gravity("point_mass")
    V = sphere.mesh.vertices
    u = V / np.linalg.norm(V, axis=1)[:, None]
    ang = np.arccos(np.clip(u @ u[0], -1, 1))
    j = int(np.argmin(abs(np.degrees(ang) - 40.0)))
    t = np.tan(ang[j] / 2)
    ref = math.sqrt(sphere.gm / 100.0 * 2 * t / (1 + t))
    for hess, final in (("gauss-newton", "limited-memory"), ("limited-memory", "limited-memory"),
                        ("gauss-newton", "gauss-newton"), ("limited-memory", "gauss-newton")):
        res = refine_ipopt(sphere, V[[0, j]], [3000.0], normals=u[[0, j]], polish=False, verify=sphere, hessian=hess,
                           final_hessian=final)
        assert res.success, res.message
        assert res.total_dv == pytest.approx(ref, rel=1e-6)
        st = res.stats
        assert (st["hessian"], st["final_hessian"], st["returned"]) == (hess, final, "refined")
        assert f"Ipopt ({hess}, final {final})" in res.message
        assert st["propagations"] > 0 and st["gravity_evaluations"] > 0 and st["arc_time"] > 0
        for p in st["passes"]:
            assert {"status", "iterations", "wall_time", "n_jac_g", "gravity_evaluations"} <= set(p)
            # exact (Gauss-Newton) Hessian evaluations only where that pass uses it
            assert (p["n_hess"] > 0) == ((final if p["final"] else hess) == "gauss-newton"), (hess, final, p)
        assert any(not p["final"] for p in st["passes"]) and st["passes"][-1]["final"]
    for bad in ({"hessian": "bfgs"}, {"final_hessian": "bfgs"}):
        with pytest.raises(ValueError, match=next(iter(bad))):
            refine_ipopt(sphere, V[[0, j]], [3000.0], **bad)


# ---------------------------------------------------------------------------------------- real bodies
def _check_refined_plan(plan, body, max_hop):
    """ea+refine returned its refined path, and every constraint holds on the exact field at its nodes."""
    assert plan.success, plan.message
    rr = plan.stage_results["refine"]
    assert rr.success and rr.stats["returned"] == "refined", rr.message
    assert not plan.stage_results.get("refine_rejected"), plan.message
    assert plan.refined_dv is not None and plan.refined_dv <= plan.search_dv
    assert plan.total_dv <= plan.search_dv, (plan.total_dv, plan.search_dv)
    assert "repaired" not in plan.message, plan.message  # the refined hops hold as they are
    assert np.all(plan.chords <= max_hop * (1 + 1e-9))
    for h in plan.hops:
        assert h.fidelity.endswith("exact") and h.success
        assert math.degrees(max(h.launch_angle, h.landing_angle)) <= 45.0
        assert h.delta_v < h.escape_speed
        assert h.clearance > 0
    assert np.abs(body.signed_height(plan.nodes)).max() < 1e-3  # every node on the mesh
    assert plan.margins["verify_miss"].max() <= 0.5  # independent re-propagation on the exact field
    return rr


@pytest.mark.slow
def test_figure6_ea_refine_on_gaskell_itokawa_ci(itokawa_full):
    """CI's ea+refine run on the real model (Figure 6, seed 1, the benchmark's small EA budget): the refined path
    is returned, not the EA fallback, and every constraint holds on the exact field at its nodes."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        plan = hopopt.plan_path(itokawa_full, FIG6_START, FIG6_GOAL, max_hop=50.0, method="ea+refine", seed=1,
                                population=3, generations=2, inject=1)
    rr = _check_refined_plan(plan, itokawa_full, 50.0)
    assert rr.total_dv < plan.search_dv  # it refined something (the EA's best is not optimal)
    assert plan.refined_dv <= plan.stage_results["ea"][0].best.total_delta_v + 1e-9  # <= the EA's best
    # the final passes (L-BFGS) do not cycle: 279 + 74 iterations for facet + fixed with the Gauss-Newton
    # Hessian (session 7), 30 + 12 with L-BFGS (session 8)
    final_it = sum(p["iterations"] for p in rr.stats["passes"] if p["final"])
    assert final_it <= 120, [(p["stage"], p["iterations"]) for p in rr.stats["passes"]]


@pytest.mark.slow
@pytest.mark.long
@pytest.mark.parametrize("seed", [1, 2, 3])
def test_figure6_ea_refine_on_gaskell_itokawa(itokawa_full, seed):
    """Figure 6 (Delta = 50 m): the refined path is returned, no worse than the EA's best or SCP's (0.5 %)."""
    from hopopt.planning.scp import refine_scp

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        plan = hopopt.plan_path(itokawa_full, FIG6_START, FIG6_GOAL, max_hop=50.0, method="ea+refine", seed=seed,
                                population=3, generations=2, inject=1)
    _check_refined_plan(plan, itokawa_full, 50.0)
    # SCP from the same EA seed with the options plan_path gives it (ea+scp)
    best = plan.stage_results["ea"][0].best
    mask = np.zeros(len(best.nodes), bool)
    mask[[0, -1]] = True
    scp = refine_scp(itokawa_full.fast, best.nodes, best.tofs, v0=np.array([e.v0 for e in best.edges]),
                     waypoint_mask=mask, max_hop=50.0 * (1 - 1e-5), max_cone_deg=44.75, polish=False)
    assert plan.refined_dv <= scp.total_dv * 1.005, (plan.refined_dv, scp.total_dv)
    assert plan.total_dv <= scp.total_dv * 1.005, (plan.total_dv, scp.total_dv)


#: benchmarks/refine_campaign.py, itokawa_like pair 14: the EA seed (N=2, G=0) of its start/goal pair
LIKE14_NODES = [[-120.11920290934471, 77.3483552268058, 90.99195837361285],
                [-83.33296362513939, 75.42439442911348, 94.71498136737455],
                [-40.795702010017905, 73.49142945840988, 95.43698682859672],
                [-31.454325395911646, 30.707167182168586, 102.8497797555054],
                [-0.40224694654521986, 0.8006881993082173, 101.29896511895168],
                [29.12881208268733, 38.60419408121494, 94.17244222576642],
                [39.943391037218774, 53.03294589587608, 88.78219456534885]]
LIKE14_TOFS = [1220.5590108054698, 1300.7116252036385, 1404.9663979082459, 1228.2981888010404, 1265.876687118583,
               825.6664681466519]
LIKE14_V0 = [[0.018116189156027727, 0.024020870111882794, 0.042020083786443924],
             [0.02645629294355061, 0.026452655652388128, 0.0437823561903983],
             [0.012064095147934032, -0.009828173583338618, 0.05476481991131984],
             [0.03180088727761915, -0.013415928145920157, 0.04630090382800085],
             [0.02446921480301202, 0.03846860580223312, 0.04267503234636216],
             [0.018061286449362904, 0.02822017247381767, 0.02409456852733106]]


def test_chart_pass_failing_with_the_normals_slopes_is_solved_again_without():
    """itokawa_like campaign pair 14: the first chart pass with the normals' slopes ends Infeasible_Problem_Detected
    (the linear model, extrapolated over the 10 m trust boxes, tilts a cone out of reach). It is solved again with
    constant normals and the refinement reaches what it reaches without slopes (0.22169 m/s); without that retry
    the chart passes stopped there and the path refined only to 0.30968 m/s (seed 0.32767)."""
    body = bodies.itokawa_like().fast
    nodes = np.array(LIKE14_NODES)
    mask = np.zeros(len(nodes), bool)
    mask[[0, -1]] = True
    rr = refine_ipopt(body, nodes, LIKE14_TOFS, v0=np.array(LIKE14_V0), waypoint_mask=mask, max_hop=50.0,
                      polish=False, verify="exact")
    assert rr.success, rr.message
    retried = [p for p in rr.stats["passes"] if p.get("retry") == "constant normals"]
    if not retried:  # CI's lowest-versions job (older NumPy/SciPy/CasADi round differently): that pass succeeds
        pytest.skip("the first chart pass with the slopes converged with these library versions: no retry to check "
                    "(the retry itself: tests/test_refine.py::test_failed_chart_pass_with_slopes_is_retried)")
    assert retried[0]["stage"] == "chart" and retried[0]["status"] != "Solve_Succeeded"
    assert rr.total_dv <= 0.2217


#: Figure 6, EA run converge_inject seed 0 (30 generations, docs/ea_convergence.md): its best, as refine_starts'
#: "search" start hands it to the refinement (launches of the search's hop solves, 0.54068 m/s)
FIG6_EA0_NODES = [
    [-144.00138078283217, 53.20975258843883, 84.67447600259247],
    [-135.15609259074859, 54.93210145957253, 88.15090034766331],
    [-90.46119542673556, 40.91696933897093, 105.6289735079789],
    [-42.76058308029255, 29.879910568781437, 115.62309601115149],
    [5.966248597665356, 19.733944345041113, 119.77002125421426],
    [55.23041700330496, 13.276590604469723, 114.41387073134105],
    [100.10399785827845, -8.612854449505061, 114.4905505815536],
    [144.86861463638667, -29.695156709510005, 108.26138613265046],
    [182.98467834122187, -36.39619304629868, 76.67310960609467],
    [222.49484907628116, -49.88479426123147, 49.25041828703914]]
FIG6_EA0_TOFS = [617.6049426315484, 1412.5818310795835, 1494.6609949382944, 1458.2275603588541, 1400.1810571757915,
                 1188.3459346184857, 2264.5392902354465, 1776.4722898491825, 1398.6032399496025]
FIG6_EA0_V0 = [
    [0.0035158877363679667, 0.010272125393027567, 0.026461106762254324],
    [0.014186479999574187, 0.009785195330610397, 0.05758060212789723],
    [0.020887858333478688, 0.011398060817870521, 0.058158931279058954],
    [0.030587804380432446, 0.010642791794339725, 0.05535127560670473],
    [0.04002972550687824, 0.011064104050218598, 0.046838378133608013],
    [0.04921714680715012, -0.007038736950683756, 0.04279807784617104],
    [0.04445831218211076, -0.0020974262685165886, 0.06213053455721809],
    [0.05041355134397819, -0.00633596899577011, 0.029412274099643795],
    [0.057614897108684435, -0.017727180995654127, 0.013017754192827406]]


@pytest.mark.slow
def test_on_mesh_passes_keep_what_the_chart_passes_found(itokawa_full):
    """The final (on-mesh) passes end within 1 % of the chart passes' best on a Figure 6 EA path, and within 1 % of
    the cheapest refined Figure 6 path measured (0.5201 m/s, docs/ea_convergence.md); measured 0.5228 against the
    chart passes' 0.5193. With the cone normals constant within a pass (before normal_slope_step) this path
    refined to 0.5289 m/s, 1.3 % above its chart passes' 0.5221: the passes optimised against the normals of the
    previous nodes."""
    nodes = np.array(FIG6_EA0_NODES)
    mask = np.zeros(len(nodes), bool)
    mask[[0, -1]] = True
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        rr = refine_ipopt(itokawa_full.fast, nodes, FIG6_EA0_TOFS, v0=np.array(FIG6_EA0_V0), waypoint_mask=mask,
                          max_hop=50.0 * (1 - 1e-5), polish=False, verify="exact")
    assert rr.success, rr.message
    chart_best = min(p["dv"] for p in rr.stats["passes"] if p["stage"] == "chart" and "dv" in p)
    assert rr.total_dv <= 1.01 * chart_best, (rr.total_dv, chart_best)
    assert rr.total_dv <= 1.01 * 0.5201
    assert rr.violations == []


@pytest.mark.slow
@pytest.mark.long
def test_figure7_right_waypoints_refined(itokawa_full):
    """Figure 7 (right): three legs through the two waypoints, refined (waypoints fixed), every check as above."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        plan = hopopt.plan_path(itokawa_full, FIG7_START, FIG7_GOAL, waypoints=FIG7_WAYPOINTS, max_hop=50.0,
                                method="ea+refine", seed=0, population=3, generations=1, inject=1)
    _check_refined_plan(plan, itokawa_full, 50.0)
    assert len(plan.legs) == 3
    for (_, k), w in zip(plan.legs[:2], FIG7_WAYPOINTS, strict=True):
        assert np.array_equal(plan.nodes[k], itokawa_full.closest_point(w)[0])


def _campaign():
    sys.path.insert(0, str(BENCH))
    try:
        import refine_campaign
    finally:
        sys.path.remove(str(BENCH))
    return refine_campaign


@pytest.mark.slow
@pytest.mark.long
@pytest.mark.parametrize("name, k", [("itokawa_like", 0), ("itokawa", 0), ("ryugu", 7),
                                     # failed before the stalled-facet-pass rescue (seed returned)
                                     ("itokawa_like", 3), ("itokawa_like", 11), ("itokawa", 1),
                                     # 30-32 hops: failed in one NLP (seed returned) until the windows
                                     ("ryugu", 0), ("ryugu", 2)])
def test_campaign_pairs_refined(name, k):
    """Seeded random pairs >= 150 m apart (the campaign's first draws): refinement succeeds on the fast field,
    holds on the exact one and is cheaper than its EA seed."""
    rc = _campaign()
    body = rc.load_body(name)
    if body is None:
        pytest.skip(f"{name} shape model absent (set HOPOPT_DATA)")
    rng = np.random.default_rng([0, rc.BODIES.index(name)])
    a, b = rc.pairs(body, 2 * 20, 150.0, rng)[k]
    plan, rr, _, _ = rc.run_case(body, a, b, seed=k, max_hop=50.0, population=2, generations=0)
    assert rr is not None, plan.message
    assert rr.success, rr.message
    assert rr.total_dv <= rr.stats["seed_dv"]
    assert max(rr.stats["verify_miss"]) <= 0.5
    assert rr.stats["surface_residual"] < 1e-3


@pytest.mark.slow
@pytest.mark.long
def test_fig6_example_ea_refine_finishes(tmp_path, itokawa_4k):
    """``examples/fig6_ea_optimised.py --method ea+refine`` (4k model, one seed) finishes with a refined plan."""
    import subprocess

    script = Path(__file__).resolve().parents[1] / "examples" / "fig6_ea_optimised.py"
    res = subprocess.run([sys.executable, str(script), "--quick", "--method", "ea+refine", "--seeds", "1",
                          "--generations", "1", "--population", "3", "--out", str(tmp_path)],
                         capture_output=True, text=True, timeout=1200, env={**__import__("os").environ,
                                                                             "MPLBACKEND": "Agg"})
    assert res.returncode == 0, f"{res.stdout[-3000:]}\n{res.stderr[-3000:]}"
    assert list(tmp_path.rglob("*.png"))
    assert "EA path" not in res.stdout, res.stdout  # not the fallback to the EA's path


def test_shorten_chords_keeps_nodes_in_their_facets(bilobe):
    """A chord 1 mm over max_hop is brought under the bound by an in-facet move of a free end; fixed ends stay."""
    from hopopt.planning.shooting import _shorten_chords

    b = bilobe
    f0 = 10
    tri = np.asarray(b.mesh.triangles[f0])
    p0 = tri.mean(axis=0)
    far = p0 + 30.0 * (tri[0] - p0) / np.linalg.norm(tri[0] - p0) + np.array([0.0, 0.0, 5.0])
    P = np.array([far, p0])
    c = float(np.linalg.norm(P[1] - P[0]))
    max_hop = c - 1e-3
    facet = np.array([0, f0])
    fixed = np.array([True, False])
    n = _shorten_chords(b, P, facet, fixed, max_hop)
    assert n == 1
    assert np.array_equal(P[0], far)
    assert np.linalg.norm(P[1] - P[0]) <= max_hop * (1 - 4e-6)
    q, d, f = b.surface.closest(P[1:])
    assert d[0] < 1e-9 and int(f[0]) == f0
    # nothing to do when every chord meets the bound; a fixed-only hop is left alone
    assert _shorten_chords(b, P, facet, fixed, 2 * c) == 0
    assert _shorten_chords(b, P.copy(), facet, np.array([True, True]), max_hop) == 0


def test_pass_options_take_the_old_keywords():
    """solve_passes / ShootingNLP accept an options object or the old keywords (one field each); a wrong name
    is an error that names it."""
    from hopopt.planning.shooting import NLPOptions, PassOptions, _options

    o = _options(PassOptions, None, {"max_hop": 50.0, "backtrack": True, "max_iter": 7}, "solve_passes")
    assert (o.max_hop, o.backtrack, o.max_iter, o.rescue) == (50.0, True, 7, True)
    assert o.nlp() == NLPOptions(max_hop=50.0, max_iter=7)
    base = PassOptions(max_outer=5)
    assert _options(PassOptions, base, {}, "solve_passes") is base
    assert _options(PassOptions, base, {"move_tol": 1.0}, "solve_passes") == PassOptions(max_outer=5, move_tol=1.0)
    with pytest.raises(TypeError, match="max_hopp"):
        _options(PassOptions, None, {"max_hopp": 1.0}, "solve_passes")
    with pytest.raises(TypeError, match="PassOptions"):
        _options(PassOptions, NLPOptions(), {}, "solve_passes")
