"""Convergence machinery of the evolutionary optimiser (docs/ea_convergence.md).

The pack mutation and the 1/5 success rule are checked on their own (no hop
solves), then a short EA on the Gaskell model's fast field checks elitism,
reproducibility and that the ``converge`` variant ends at the minimum hop count
with a spread of the best cost across seeds below the paper variant's.
"""

from __future__ import annotations

import numpy as np
import pytest

from hopopt.planning.evolution import (
    STEP_MAX,
    STEP_MIN,
    STEP_UP,
    VARIANTS,
    EvolveOptions,
    Evolver,
    Individual,
    evolve,
)
from hopopt.planning.rrt import HopOracle

FIG6_START = [-144.0, 53.21, 84.67]
FIG6_GOAL = [222.5, -49.89, 49.26]


def _evolver(body, start, goal, seed=0, **kw):
    o = HopOracle(body)
    opts = dict(delta_range=(25.0, 50.0), rrt_iterations=300, goal_bias=0.1, sigma_pi=None, sigma_gamma=0.1,
                crossover_rate=0.5, p_delete=0.2, weight="delta_v")
    opts.update(kw)
    return Evolver(o, start, goal, max_hop=50.0, rng=np.random.default_rng(seed), options=EvolveOptions(**opts))


@pytest.fixture(scope="module")
def fig6(itokawa_4k):
    s = itokawa_4k.closest_point(np.asarray(FIG6_START))[0]
    g = itokawa_4k.closest_point(np.asarray(FIG6_GOAL))[0]
    return itokawa_4k, s, g


def test_pack_recuts_a_corridor_into_full_range_hops(fig6):
    """RRT polylines (geometric, no hop solved) re-cut from either end: same end points, chords <= Delta,
    every hop but the remainder within 1 % of Delta, never more hops, nodes on the mesh."""
    body, s, g = fig6
    ev = _evolver(body, s, g, seed=3)
    fewer = 0
    for _ in range(4):
        ind = ev.rrt_sample(verify=False, origin="rrt")
        assert ind is not None
        assert ev.o.hops_solved == 0
        for forward in (True, False):
            p = ev.pack(ind.nodes, forward=forward)
            assert p is not None
            ch = np.linalg.norm(np.diff(p.nodes, axis=0), axis=1)
            assert np.array_equal(p.nodes[0], s) and np.array_equal(p.nodes[-1], g)
            assert (ch <= 50.0 * (1 + 1e-12)).all()
            full = ch[:-1] if forward else ch[1:]           # the remainder is the last hop of the walk
            assert (full >= 0.99 * 50.0).all(), ch
            assert p.n_hops <= ind.n_hops
            # lower bound on any path's hop count: the straight start-goal distance over Delta
            assert p.n_hops >= np.ceil(np.linalg.norm(g - s) / 50.0)
            assert np.abs(body.signed_height(p.nodes)).max() < 1e-6
            assert len(p.tofs) == p.n_hops and (p.tofs > 0).all()
            fewer += p.n_hops < ind.n_hops
    assert fewer >= 4          # the RRT's Delta ~ U(25, 50) paths are longer in hop count than needed


def test_one_fifth_rule_moves_the_step_and_respects_bounds(fig6):
    body, s, g = fig6

    def kids(n_better, n=10):
        out = []
        for i in range(n):
            c = Individual(np.zeros((2, 3)), np.ones(1), cost=1.0)
            c.parent_cost = 2.0 if i < n_better else 0.5
            out.append(c)
        return out

    ev = _evolver(body, s, g, adapt_sigma=True)
    ev.adapt(kids(5))
    assert ev.step == pytest.approx(STEP_UP)
    ev.adapt(kids(2))                       # exactly 1/5: unchanged
    assert ev.step == pytest.approx(STEP_UP)
    ev.adapt(kids(0))
    ev.adapt(kids(1))
    assert ev.step == pytest.approx(1 / STEP_UP)
    for _ in range(100):
        ev.adapt(kids(0))
    assert ev.step == pytest.approx(STEP_MIN)
    for _ in range(100):
        ev.adapt(kids(10))
    assert ev.step == pytest.approx(STEP_MAX)
    fixed = _evolver(body, s, g, adapt_sigma=False)
    fixed.adapt(kids(10))
    assert fixed.step == 1.0                # the paper's variant keeps sigma fixed


def test_unknown_variant_is_rejected(fig6):
    body, s, g = fig6
    with pytest.raises(ValueError, match="variant='fast'.*paper"):
        evolve(HopOracle(body), s, g, max_hop=50.0, rng=np.random.default_rng(0), options={"variant": "fast"})
    assert set(VARIANTS) == {"paper", "converge", "converge_inject"}
    assert VARIANTS["converge_inject"] == {**VARIANTS["converge"], "pack_inject": True}


def test_pack_inject_recuts_the_injected_samples(fig6):
    """pack_inject=True: every injected sample reaches the evaluation as a packed path (full-range hops,
    origin "inject"); the callback sees them and the run stays elitist."""
    body, s, g = fig6
    seen = []
    r = evolve(HopOracle(body), s, g, max_hop=50.0, rng=np.random.default_rng(5),
               options=EvolveOptions(population=2, generations=1, inject=2, delta_range=(25.0, 50.0),
                                     variant="paper", pack_inject=True),
               callback=lambda gen, pop, children, new: seen.extend(new))
    assert r.success and len(seen) == 2
    for ind in seen:
        ch = np.linalg.norm(np.diff(ind.nodes, axis=0), axis=1)
        assert ind.origin == "inject" and ind.born == 1 and ind.edges is not None
        assert (ch <= 50.0 * (1 + 1e-12)).all()
        assert (np.sort(ch)[1:] >= 0.99 * 50.0).all(), ch      # all but the remainder at the range
    assert r.history_best[1] <= r.history_best[0]


@pytest.fixture(scope="module")
def short_leg(itokawa_full):
    """A 138 m leg of the Figure 6 corridor on the full model's fast field (plan_path's search body):
    at least ceil(138 / 50) = 3 hops."""
    body = itokawa_full.fast
    s0, g0 = np.asarray(FIG6_START), np.asarray(FIG6_GOAL)
    s = body.closest_point(s0)[0]
    g = body.closest_point(s0 + 140.0 * (g0 - s0) / np.linalg.norm(g0 - s0))[0]
    assert np.ceil(np.linalg.norm(g - s) / 50.0) == 3
    return body, s, g


@pytest.mark.slow
@pytest.mark.long
def test_converge_variant_reaches_the_minimum_hop_count_on_every_seed(short_leg):
    """Same budget (N = 6, 8 generations): the paper's operators stay at 4 hops, the converge variant
    reaches 3 on both seeds, is cheaper, and its two seeds agree within 2 %; the best is monotone (elitism)."""
    body, s, g = short_leg
    kw = dict(population=6, generations=8, delta_range=(25.0, 50.0))
    paper = evolve(HopOracle(body), s, g, max_hop=50.0, rng=np.random.default_rng(0),
                   options=EvolveOptions(variant="paper", **kw))
    conv = [evolve(HopOracle(body), s, g, max_hop=50.0, rng=np.random.default_rng(sd),
                   options=EvolveOptions(variant="converge", **kw)) for sd in (0, 1)]
    assert paper.success and all(r.success for r in conv)
    for r in (paper, *conv):
        assert (np.diff(r.history_best) <= 0).all()             # elitist: never worse
        assert r.best.cost == pytest.approx(r.history_best[-1], rel=1e-12) and r.best.feasible
        assert np.linalg.norm(np.diff(r.best.nodes, axis=0), axis=1).max() <= 50.0 * (1 + 1e-9)
    assert paper.best.n_hops > 3 and (paper.history_step == 1).all()
    assert [r.best.n_hops for r in conv] == [3, 3]
    assert max(r.best.cost for r in conv) < paper.best.cost
    c = np.array([r.best.cost for r in conv])
    assert c.max() / c.min() - 1 < 0.02, c                 # measured 1.4 % (paper seeds: 1.5 %, one hop more)
    assert (conv[0].history_step != 1).any()                   # the 1/5 rule acted


# ------------------------------------------------------------------ multi-start refinement (EAOptions.refine_starts)
def _arc(ball, a, b, n=60):
    """A dense polyline on the great circle from a to b (on the mesh)."""
    t = np.linspace(0.0, 1.0, n)[:, None]
    return np.array([ball.closest_point(p)[0] for p in (1 - t) * a + t * b])


def _solved(ev, nodes, tofs=None):
    """An evaluated Individual on ``nodes`` (the oracle's mean transfer times unless given)."""
    if tofs is None:
        tofs = np.array([ev.o.tof_params(p, q)[0] for p, q in zip(nodes[:-1], nodes[1:], strict=True)])
    ind = Individual(np.asarray(nodes, float), np.asarray(tofs, float))
    ev.evaluate([ind])
    return ind


@pytest.fixture(scope="module")
def packed_on_ball(ball, ends):
    """A 40 m-range path on the 100 m ball packed with the short remainder hop first, its hops solved."""
    s, g = ends
    ev = Evolver(HopOracle(ball), s, g, max_hop=40.0, rng=np.random.default_rng(0))
    ind = _solved(ev, ev.pack(_arc(ball, s, g), forward=False).nodes)
    assert ind.feasible
    return ev, ind


def test_refine_starts_recut_the_remainder_to_the_other_end(packed_on_ball, ball):
    """The search path first and untouched; then its corridor re-cut with the remainder hop at the other end,
    solved, within the range, same end points, on the mesh; a re-cut that reproduces the path is dropped."""
    from hopopt.planning.evolution import refine_starts

    ev, ind = packed_on_ball
    v0 = np.array([e.v0 for e in ind.edges])
    ch0 = np.linalg.norm(np.diff(ind.nodes, axis=0), axis=1)
    assert int(np.argmin(ch0)) == 0 and ch0[0] < 0.9 * 40.0           # the remainder is the first hop
    one = refine_starts(ev.o, ind.nodes, ind.tofs, v0, max_hop=40.0, starts=1)
    assert [st.label for st in one] == ["search"]
    out = refine_starts(ev.o, ind.nodes, ind.tofs, v0, max_hop=40.0, starts=3)
    assert out[0].label == "search"
    assert np.array_equal(out[0].nodes, ind.nodes) and np.array_equal(out[0].v0, v0)
    assert out[0].search_dv == pytest.approx(ind.total_delta_v, rel=1e-12)
    # the same-end re-cut of a packed path is the path itself (within START_DUPLICATE): dropped
    assert [st.label for st in out] == ["search", "repack-opposite"]
    st = out[1]
    ch = np.linalg.norm(np.diff(st.nodes, axis=0), axis=1)
    assert int(np.argmin(ch)) == len(ch) - 1 and (ch[:-1] >= 0.99 * 40.0).all(), ch
    assert (ch <= 40.0 * (1 + 1e-12)).all() and len(ch) <= len(ch0)
    assert np.array_equal(st.nodes[0], ind.nodes[0]) and np.array_equal(st.nodes[-1], ind.nodes[-1])
    assert np.abs(ball.signed_height(st.nodes)).max() < 1e-6
    assert st.v0.shape == (len(ch), 3) and len(st.tofs) == len(ch)
    assert st.search_dv == pytest.approx(np.linalg.norm(st.v0, axis=1).sum(), rel=1e-12)


def test_refine_starts_keep_waypoints_and_take_distinct_population(packed_on_ball, ball):
    """Two legs (an interior fixed node): each leg re-cut on its own, the waypoint kept; a population adds its
    distinct feasible individuals only (an infeasible one and a copy of the path are skipped)."""
    from hopopt.planning.evolution import refine_starts

    ev, ind = packed_on_ball
    s, g = ind.nodes[0], ind.nodes[-1]
    w = ball.closest_point(0.5 * (s + g) + np.array([0.0, 0.0, 30.0]))[0]
    legs = [ev.pack(_arc(ball, s, w), forward=False).nodes, ev.pack(_arc(ball, w, g), forward=True).nodes]
    two = _solved(ev, np.vstack([legs[0], legs[1][1:]]))
    fixed = np.zeros(len(two.nodes), bool)
    k = len(legs[0]) - 1
    fixed[k] = True
    v0 = np.array([e.v0 for e in two.edges])
    out = refine_starts(ev.o, two.nodes, two.tofs, v0, max_hop=40.0, starts=2, fixed=fixed)
    assert [st.label for st in out] == ["search", "repack-opposite"]
    st = out[1]
    ch = np.linalg.norm(np.diff(st.nodes, axis=0), axis=1)
    kk = int(np.flatnonzero(np.all(st.nodes == w, axis=1))[0])       # the waypoint, exactly
    assert (ch[:kk - 1] >= 0.99 * 40.0).all() and (ch[kk + 1:] >= 0.99 * 40.0).all(), ch  # remainders at w
    assert (ch <= 40.0 * (1 + 1e-12)).all() and np.array_equal(st.nodes[[0, -1]], two.nodes[[0, -1]])
    # population: the path itself (dropped), an infeasible individual (skipped), a distinct feasible one
    other = _solved(ev, Evolver(ev.o, s, g, max_hop=30.0, rng=None).pack(_arc(ball, s, g)).nodes)  # 30 m hops
    bad = _solved(ev, Evolver(ev.o, s, g, max_hop=35.0, rng=None).pack(_arc(ball, s, g)).nodes)
    bad.feasible = False
    assert other.feasible
    out = refine_starts(ev.o, ind.nodes, ind.tofs, np.array([e.v0 for e in ind.edges]), max_hop=40.0, starts=4,
                        population=[bad, ind, other])
    assert [st.label for st in out][:2] == ["search", "repack-opposite"]
    assert [st.label.split("-")[0] for st in out[2:]] == ["population"]
    assert np.array_equal(out[2].nodes, other.nodes)
    with pytest.raises(ValueError, match="starts"):
        refine_starts(ev.o, ind.nodes, ind.tofs, np.array([e.v0 for e in ind.edges]), max_hop=40.0, starts=0)


def test_pick_refined_prefers_cheapest_success_and_never_exceeds_the_search_path():
    from hopopt.planning.plan import _pick_refined

    def rec(dv, ok, seed=1.0, worst=0.0):
        return dict(label="x", dv=dv, success=ok, seed_dv=seed, worst_violation=worst, chosen=False)

    r = [rec(0.95, False, worst=1e-4), rec(0.97, True), rec(0.90, False, worst=0.1), rec(0.96, True, seed=1.2)]
    assert _pick_refined(r, 1.0) == 3 and [x["chosen"] for x in r] == [False, False, False, True]
    # a re-cut whose refinement ends above the EA's path is never kept (its own seed was costlier still)
    r = [rec(0.99, False, worst=0.5), rec(1.05, True, seed=1.2)]
    assert _pick_refined(r, 1.0) is None and not any(x["chosen"] for x in r)
    # no success: the round-off acceptance of one start, as with refine_starts=1
    r = [rec(0.98, False, worst=1e-4), rec(np.inf, False)]
    assert _pick_refined(r, 1.0) == 0


def test_refine_starts_option_is_checked():
    from hopopt.planning import EAOptions

    assert EAOptions().refine_starts == 1
    with pytest.raises(ValueError, match="EAOptions.refine_starts"):
        EAOptions(refine_starts=0)


@pytest.mark.parametrize("delta_range", [None, (20.0, 25.0)])
def test_plan_path_refine_starts_is_no_worse_than_one_start(ball, ends, delta_range):
    """ea+refine with refine_starts=3 on the ball: the same EA, its first start is exactly the one-start
    refinement, each start's outcome is recorded, the kept one is the cheapest success, and the plan is no
    worse than the one-start plan nor than the EA's path; the final stage verifies it. With RRT steps of
    20-25 m the re-cuts have fewer hops than the EA's path (their own waypoint masks, legs rebuilt)."""
    from hopopt.planning import EAOptions, plan_path

    kw = dict(max_hop=40.0, method="ea+refine", seed=4)
    ea = dict(population=3, generations=1, delta_range=delta_range)
    one = plan_path(ball, *ends, ea=EAOptions(**ea), **kw)
    multi = plan_path(ball, *ends, ea=EAOptions(**ea, refine_starts=3), **kw)
    assert "refine_starts" not in one.stage_results
    assert np.array_equal(multi.history_best, one.history_best) and multi.search_dv == one.search_dv
    recs = multi.stage_results["refine_starts"]
    assert 2 <= len(recs) <= 3 and recs[0]["label"] == "search"
    assert {"label", "seed_dv", "dv", "success", "message", "wall", "chosen"} <= set(recs[0])
    assert recs[0]["dv"] == one.stage_results["refine"].total_dv
    assert recs[0]["success"] == one.stage_results["refine"].success
    assert sum(r["chosen"] for r in recs) == 1
    kept = next(r for r in recs if r["chosen"])
    assert kept["success"]
    assert kept["dv"] == min(r["dv"] for r in recs if r["success"] and r["dv"] <= multi.search_dv)
    assert multi.refined_dv == kept["dv"] and multi.stage_results["refine"].total_dv == kept["dv"]
    assert one.refined_dv is not None and multi.refined_dv <= one.refined_dv
    assert multi.refined_dv <= multi.search_dv
    assert multi.success, multi.message
    assert multi.total_dv <= multi.search_dv * (1 + 1e-3)
    assert multi.legs == [(0, multi.n_hops)] and multi.n_hops == kept["hops"]
    if delta_range is not None:
        assert recs[0]["hops"] > min(r["hops"] for r in recs[1:]), [r["hops"] for r in recs]
        assert multi.n_hops < one.n_hops


def test_recut_finds_the_waypoints_of_a_refined_path_with_other_hop_counts():
    """A kept start may have fewer hops per leg than the EA's path: the waypoint mask and legs are rebuilt from
    the fixed nodes' positions (in order), and a path that lost a fixed node is an error, not a wrong plan."""
    from hopopt.planning.plan import _Path, _recut

    x = np.arange(7, dtype=float)[:, None] * np.array([[10.0, 0.0, 0.0]])
    path = _Path(x, np.ones(6), np.zeros((6, 3)), [True, False, False, True, False, False, True], [(0, 3), (3, 6)])
    assert _recut(path, x) == (path.fixed, path.legs)
    fewer = x[[0, 1, 3, 5, 6]]                      # leg 1: 3 -> 2 hops, leg 2: 3 -> 2 hops
    fixed, legs = _recut(path, fewer)
    assert fixed == [True, False, True, False, True] and legs == [(0, 2), (2, 4)]
    with pytest.raises(RuntimeError, match="lost the fixed node"):
        _recut(path, np.vstack([x[:3], x[4:]]))


def test_refine_starts_on_itokawa_like_no_worse_than_one_start():
    """The generated bilobed body (no data file), a 142 m pair: three starts keep a refined path no costlier than
    the one start's (measured 0.20703 m/s from the re-cut with the remainder moved, against 0.20715), verified."""
    from hopopt import bodies
    from hopopt.planning import EAOptions, plan_path

    body = bodies.itokawa_like()
    v = np.asarray(body.mesh.vertices)
    s = body.closest_point(v[int(np.argmin(v[:, 0]))] * 0.4 + np.array([0.0, 0.0, 200.0]))[0]
    g = body.closest_point(v[int(np.argmax(v[:, 0]))] * 0.3 + np.array([0.0, 0.0, 200.0]))[0]
    kw = dict(max_hop=40.0, method="ea+refine", seed=1)
    one = plan_path(body, s, g, ea=EAOptions(population=4, generations=2), **kw)
    multi = plan_path(body, s, g, ea=EAOptions(population=4, generations=2, refine_starts=3), **kw)
    recs = multi.stage_results["refine_starts"]
    assert [r["label"] for r in recs][0] == "search" and len(recs) >= 2
    assert recs[0]["dv"] == one.refined_dv
    assert one.success and multi.success, multi.message
    assert multi.refined_dv <= one.refined_dv <= one.search_dv
    assert multi.refined_dv == min(r["dv"] for r in recs if r["success"])
    assert multi.total_dv <= multi.search_dv


def test_refine_starts_with_scp(ball, ends):
    """ea+scp takes the same option: from a 13-hop EA path (RRT steps of 20-25 m) the 7-hop re-cuts refine far
    below the one-start refinement (measured 0.298 against 0.429 m/s), and the plan keeps the cheapest success."""
    pytest.importorskip("cvxpy")
    from hopopt.planning import EAOptions, plan_path

    kw = dict(max_hop=40.0, method="ea+scp", seed=4, refine={"max_iter": 6})
    ea = dict(population=3, generations=1, delta_range=(20.0, 25.0))
    one = plan_path(ball, *ends, ea=EAOptions(**ea), **kw)
    multi = plan_path(ball, *ends, ea=EAOptions(**ea, refine_starts=3), **kw)
    recs = multi.stage_results["refine_starts"]
    assert recs[0]["dv"] == one.refined_dv and recs[0]["hops"] == one.n_hops
    kept = next(r for r in recs if r["chosen"])
    assert kept["success"] and kept["hops"] < one.n_hops
    assert multi.success and multi.refined_dv == kept["dv"] < 0.9 * one.refined_dv
    assert multi.total_dv <= multi.search_dv
