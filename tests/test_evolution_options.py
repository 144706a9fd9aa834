"""The evolutionary optimiser's options object (issue 16): EvolveOptions, its deprecated keywords, evolve_keywords."""

from __future__ import annotations

import numpy as np
import pytest

from hopopt import bodies
from hopopt.planning.evolution import EvolveOptions, Evolver, evolve, evolve_keywords
from hopopt.planning.rrt import HopOracle


@pytest.fixture(scope="module")
def leg():
    b = bodies.sphere(100.0, 3).with_gravity("point_mass")
    s, g = b.closest_point(np.array([[100.0, 0, 0], [60.0, 80.0, 0]]))[0]
    return b, s, g


def _run(b, s, g, **kw):
    return evolve(HopOracle(b), s, g, max_hop=60.0, rng=np.random.default_rng(3), **kw)


def test_old_keywords_warn_and_give_the_same_run(leg):
    b, s, g = leg
    new = _run(b, s, g, options=EvolveOptions(population=3, generations=2, sigma_gamma=0.2, variant="converge"))
    with pytest.warns(DeprecationWarning, match="is deprecated") as rec:
        old = _run(b, s, g, population=3, generations=2, sigma_gamma=0.2, variant="converge")
    assert {r.filename for r in rec} == {__file__}
    assert "evolve(population=...) is deprecated, use evolve(..., options=EvolveOptions(population=...))" in \
        {str(r.message) for r in rec} and len(rec) == 4
    assert new.success and old.success
    assert np.array_equal(old.history_best, new.history_best) and np.array_equal(old.best.nodes, new.best.nodes)
    assert np.array_equal(old.best.tofs, new.best.tofs)
    same = _run(b, s, g, options={"population": 3, "generations": 2, "sigma_gamma": 0.2, "variant": "converge"})
    assert np.array_equal(same.history_best, new.history_best)


def test_evolver_takes_the_options_and_resolves_the_variant(leg):
    b, s, g = leg
    o = HopOracle(b)
    ev = Evolver(o, s, g, max_hop=60.0, rng=np.random.default_rng(0), options=EvolveOptions(variant="converge"))
    assert ev.p_pack == 0.1 and ev.adapt_sigma and ev.delta_range == (60.0, 60.0) and ev.sigma_pi == 6.0
    ev = Evolver(o, s, g, max_hop=60.0, rng=np.random.default_rng(0),
                 options=EvolveOptions(variant="converge", p_pack=0.0, adapt_sigma=False, delta_range=(30.0, 60.0)))
    assert ev.p_pack == 0.0 and not ev.adapt_sigma and ev.delta_range == (30.0, 60.0)
    with pytest.raises(ValueError, match="variant='fast'"):
        EvolveOptions(variant="fast")
    with pytest.raises(TypeError, match="evolve.*'populaton'"):
        _run(b, s, g, populaton=3)


def test_evolve_keywords_sorts_plan_paths_dict():
    pen = object()
    kw = evolve_keywords({"variant": "converge", "hop_penalty": pen, "population": 4},
                         defaults={"population": 10, "generations": 5, "progress": True})
    assert kw == {"hop_penalty": pen, "progress": True,
                  "options": EvolveOptions(variant="converge", population=4, generations=5)}
    mine = EvolveOptions(generations=1)
    kw = evolve_keywords({"options": mine}, defaults={"population": 10, "progress": False})
    assert kw == {"progress": False, "options": mine}


@pytest.mark.parametrize("field, value", [("population", 0), ("generations", -1), ("goal_bias", 1.5),
                                          ("weight", "time"), ("p_pack", 2.0), ("adapt_sigma", "yes"),
                                          ("delta_range", (50.0, 20.0)), ("sigma_gamma", -0.1)])
def test_bad_fields_are_named(field, value):
    with pytest.raises(ValueError, match=f"EvolveOptions.{field}"):
        EvolveOptions(**{field: value})
