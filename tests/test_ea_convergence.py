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
