"""Issue 18 through plan_path: a plan under a disturbance force (``SearchOptions.disturbance``) is searched,
re-solved and verified under that force; flown without it, its hops miss their landing points."""

from __future__ import annotations

import numpy as np
import pytest

import hopopt
from hopopt.dynamics import propagate
from hopopt.dynamics.forces import ConstantAcceleration
from hopopt.planning.plan import SearchOptions

#: ~18 % of the 100 m ball's surface gravity (5.6e-5 m/s^2), sideways: metres of drift over a hop
FORCE = ConstantAcceleration([0.0, 0.0, 1e-5])


def _lands(body, r0, v0, tof, rf, disturbance=None) -> float:
    return float(np.linalg.norm(propagate(body, r0, v0, tof, disturbance=disturbance).final_state[:3] - rf))


def _check_under_force(plan, ball):
    assert plan.success, plan.message
    assert plan.n_hops >= 2
    for i, h in enumerate(plan.hops):
        assert plan.margins["verify_miss"][i] <= 1e-3  # the final stage verified it under the force
        assert h.verify(ball, disturbance=FORCE) <= 1e-3
        assert h.verify(ball) > 0.1, f"hop {i} lands without the force too: the force was not used"


def test_rrt_plan_flies_under_the_force(ball, ends):
    plan = hopopt.plan_path(ball, *ends, max_hop=40.0, method="rrt", seed=2,
                            search=SearchOptions(disturbance=FORCE))
    _check_under_force(plan, ball)
    # the search itself solved its hops under the force (not only the final re-solve)
    for e in plan.stage_results["rrt"][0].edges:
        assert _lands(ball, e.r0, e.v0, e.tof, e.rf, FORCE) < 0.1
        assert _lands(ball, e.r0, e.v0, e.tof, e.rf) > 0.1


def test_ea_plan_flies_under_the_force(ball, ends):
    plan = hopopt.plan_path(ball, *ends, max_hop=40.0, method="ea", seed=4, ea={"population": 4, "generations": 1},
                            search={"disturbance": FORCE})
    _check_under_force(plan, ball)
    best = plan.stage_results["ea"][0].best
    for e in best.edges:
        assert _lands(ball, e.r0, e.v0, e.tof, e.rf, FORCE) < 0.1


def test_without_the_force_the_plan_is_the_gravity_only_one(ball, ends):
    plain = hopopt.plan_path(ball, *ends, max_hop=40.0, method="rrt", seed=2)
    forced = hopopt.plan_path(ball, *ends, max_hop=40.0, method="rrt", seed=2,
                              search=SearchOptions(disturbance=FORCE))
    assert plain.success and forced.success
    assert plain.hops[0].verify(ball) <= 1e-3
    assert not np.allclose(plain.hops[0].v0, forced.hops[0].v0, atol=1e-6)


@pytest.mark.parametrize("method", ["ea+refine", "ea+scp"])
def test_refiners_refuse_forces_by_name(ball, ends, method):
    with pytest.raises(ValueError, match=rf"method='{method.replace('+', '[+]')}'.*disturbance"):
        hopopt.plan_path(ball, *ends, method=method, search=SearchOptions(disturbance=FORCE))


def test_bad_disturbance_is_named(ball, ends):
    with pytest.raises(ValueError, match="SearchOptions.disturbance"):
        SearchOptions(disturbance="srp")
