"""The escape criterion through the planners (issue 18): ``SearchOptions(escape=...)``, ``HopOracle(escape=...)``,
``SwarmHops(escape=...)``; one criterion decides the search's edges, the EA's cost and the final checks.

On a 100 m sphere spinning at 85 % of break-up. What a sphere allows (measured while writing these tests, the
numbers in docs/bodies.md): a launch with non-negative inertial energy never comes back to a sphere (its conic
only recedes), so every hop that lands there is bound and the paper's criterion never admits an escaping hop; it
errs the other way, rejecting fast westward hops that are bound. Those are flat (75 deg from the normal for the
one below), so they matter with a cone limit above 45 deg (the oracle's and the swarm's ``max_cone_deg``). On
Didymos (2.26 h) they occur within the 45 deg cones: 6 of 1233 cone-admissible random search hops (chords
20-150 m) were rejected by the paper's criterion and are bound; one of them makes plan_path's result differ below.
"""

from __future__ import annotations

import numpy as np
import pytest

from hopopt import SearchOptions, bodies, plan_path, solve_hop
from hopopt._config import G
from hopopt.constraints import HopLimits
from hopopt.escape import escapes, inertial_energy, launch_speed_limit
from hopopt.planning.evolution import hop_cost
from hopopt.planning.rrt import HopOracle, solve_edge

R, RHO = 100.0, 2000.0


@pytest.fixture(scope="module")
def sphere():
    gm = G * RHO * 4.0 / 3.0 * np.pi * R**3
    period = 2.0 * np.pi / (0.85 * np.sqrt(gm / R**3))
    return bodies.sphere(R, 3, density=RHO, rotation_period=period)


@pytest.fixture(scope="module")
def westward(sphere):
    """A fast westward hop a quarter round the equator (1600 s): above sqrt(2U), well below the rotating limit."""
    b = sphere.with_gravity("point_mass")
    r0 = b.closest_point(np.array([R, 0.0, 0.0]))[0]
    rf = b.closest_point(np.array([0.0, -R, 0.0]))[0]
    return b, r0, rf, 1600.0


def test_oracle_edges_carry_the_criterions_limit(westward):
    b, r0, rf, tof = westward
    paper = HopOracle(b, max_cone_deg=80.0).solve(r0, rf, tof)
    rot = HopOracle(b, max_cone_deg=80.0, escape="rotating").solve(r0, rf, tof)
    np.testing.assert_array_equal(paper.v0, rot.v0)  # the same solve, judged two ways
    assert paper.escape_criterion == "paper" and rot.escape_criterion == "rotating"
    assert paper.escape_speed == pytest.approx(launch_speed_limit(b, r0, criterion="paper"), rel=1e-12)
    assert rot.escape_speed == pytest.approx(launch_speed_limit(b, r0, rot.v0, "rotating"), rel=1e-12)
    # the paper's criterion rejects this launch for its speed; the rotating one accepts it ...
    # (an edge that fails a cheaper check is not checked against the mesh: its clearance is "not computed")
    assert [v.name for v in paper.check()] == ["escape", "clearance"] and np.isnan(paper.clearance)
    assert rot.admissible and rot.clearance > 0, rot.violations
    # ... and it is bound: negative inertial energy, and by propagation it comes back (it lands)
    assert inertial_energy(b, r0, rot.v0) < 0
    assert not escapes(b, r0, rot.v0)
    # the EA's cost reads the same limit: a penalty under the paper's, none under the rotating criterion
    cone = np.radians(80.0)
    c_paper, ok_paper = hop_cost(paper, paper.chord, 200.0, cone)
    c_rot, ok_rot = hop_cost(rot, rot.chord, 200.0, cone)
    assert not ok_paper and c_paper > paper.delta_v
    assert ok_rot and c_rot == rot.delta_v
    # the default stays the paper's, bit for bit
    assert solve_edge(b, r0, rf, tof).escape_speed == paper.escape_speed
    with pytest.raises(ValueError, match="escape"):
        HopOracle(b, escape="jacobi")


def test_swarm_hops_take_the_criterion(westward):
    from hopopt import swarm

    b, r0, rf, tof = westward
    res = solve_hop(b, r0, rf, tof)
    assert res.success
    for esc, ok in (("paper", False), ("rotating", True)):
        limits = swarm.SwarmHops(max_cone_deg=80.0, escape=esc).limits()
        assert limits.escape == esc
        assert swarm._verdict(res, b, limits)[0] is ok
    with pytest.raises(ValueError, match="escape"):
        swarm.SwarmHops(escape="inertial")


def test_plan_path_applies_the_rotating_criterion_everywhere(sphere):
    """plan_path(search=SearchOptions(escape="rotating")): the search's edges, the final checks and the margins
    use the rotating limit; every hop is bound (negative inertial energy; by propagation it comes back)."""
    b = sphere
    start = b.closest_point(np.array([R, 0.0, 0.0]))[0]
    goal = b.closest_point(R * np.array([np.cos(-1.0), np.sin(-1.0), 0.2]))[0]
    plans = {esc: plan_path(b, start, goal, max_hop=30.0, seed=2, search=SearchOptions(escape=esc))
             for esc in ("paper", "rotating")}
    rot, paper = plans["rotating"], plans["paper"]
    assert rot.success, rot.message
    edges = rot.stage_results["rrt"][0].edges
    assert edges and all(e.escape_criterion == "rotating" for e in edges)
    search_body = b.with_gravity("fast")
    for e in edges:
        assert e.escape_speed == pytest.approx(launch_speed_limit(search_body, e.r0, e.v0, "rotating"), rel=1e-9)
    for i, h in enumerate(rot.hops):
        lim = launch_speed_limit(b.exact, h.r0, h.v0, "rotating")
        assert rot.margins["escape"][i] == pytest.approx(lim - h.delta_v, rel=1e-12)
        assert h.delta_v < lim and inertial_energy(b.exact, h.r0, h.v0) < 0
        assert not escapes(b.with_gravity("point_mass"), h.r0, h.v0)
    # the paper's plan reports the paper's margins (the westward launches' rotating limits are lower here)
    assert paper.success
    for i, h in enumerate(paper.hops):
        assert paper.margins["escape"][i] == pytest.approx(h.escape_speed - h.delta_v, rel=1e-12)
    assert not np.allclose(paper.margins["escape"], rot.margins["escape"][: len(paper.hops)])


def _westward_pair(b, middle):
    """Two westward hops over 160 deg of the equator through a free node near ``middle``, each tof <= 1500 s
    (short: the unconstrained optimum launches hop 0 above sqrt(2U), 0.1109 m/s against 0.1053 m/s)."""
    def at(deg, z=0.0):
        return b.closest_point(np.array([R * np.cos(np.radians(deg)), R * np.sin(np.radians(deg)), z]))[0]
    return np.stack([at(0.0), b.closest_point(np.asarray(middle, float))[0], at(-160.0)]), [1500.0, 1500.0]


def _options(b, escape):
    from hopopt import RefineOptions

    return RefineOptions(escape=escape, max_cone_deg=80.0, polish=b, tof_bounds=(375.0, 1500.0))


def _limits(b, res):
    """Per hop: |v0|, |v0 + w x r0|, sqrt(2U(r0)), |w x r0| [m/s]."""
    P, V = np.asarray(res.nodes[:-1], float), np.asarray(res.v0s, float)
    u = np.cross(b.omega, P)
    return (np.linalg.norm(V, axis=1), np.linalg.norm(V + u, axis=1), np.atleast_1d(b.escape_speed(P)),
            np.linalg.norm(u, axis=1))


@pytest.mark.parametrize("solver", ["ipopt", "scp"])
def test_refiners_enforce_the_criterion_they_are_given(sphere, solver):
    """refine_ipopt / refine_scp with RefineOptions.escape="rotating" on the sphere at 85 % of break-up: a westward
    launch above the paper's sqrt(2U) (and so far above the all-direction bound sqrt(2U) - |w x r0|), bound
    (|v0 + w x r0| <= sqrt(2U)); with "paper" the bound |v0| <= sqrt(2U) is active on the refined path and costs more.

    On a sphere (an axisymmetric field) a hop that lands is always inertially bound (see the module docstring), so
    the rotating bound itself cannot be the active one there; the paper's is, and the two optima differ.
    """
    from hopopt.planning.refine import refine_ipopt
    from hopopt.planning.scp import refine_scp

    b = sphere.with_gravity("point_mass")
    # refine_scp (convex subproblems, one local optimum each) starts at the off-equator middle node
    # refine_ipopt finds from the midpoint
    middle = [R * np.cos(np.radians(-80.0)), R * np.sin(np.radians(-80.0)), 10.0] if solver == "ipopt" \
        else [2.4, -89.4, -43.7]
    nodes, tofs = _westward_pair(b, middle)
    fn = refine_ipopt if solver == "ipopt" else refine_scp
    res = {esc: fn(b, nodes, tofs, options=_options(b, esc)) for esc in ("rotating", "paper", False)}
    rot, paper = res["rotating"], res["paper"]
    assert rot.success and paper.success, (rot.message, paper.message)
    speed, inertial, ve, u = _limits(b, rot)
    assert (inertial <= ve * (1 + 1e-6)).all()
    assert (inertial_energy(b, rot.nodes[:-1], rot.v0s) < 0).all()
    assert speed.max() > ve[speed.argmax()] * 1.04 > ve[speed.argmax()] - u[speed.argmax()]  # westward, > sqrt(2U)
    assert (rot.hops[int(speed.argmax())].v0 @ np.array([0.0, -1.0, 0.0])) > 0  # hop 0 flies west (-y at x = R)
    # the polished hops pass the one admissibility rule under the same criterion
    lim = HopLimits(max_cone_deg=80.0, escape="rotating", angle_tol_deg=0.1)  # the refiners' cone tolerance
    assert all(not lim.violations(h, b) for h in rot.hops)
    # the rotating bound is not binding on this path: the refined optimum is the unconstrained one
    np.testing.assert_allclose(rot.total_dv, res[False].total_dv, rtol=1e-5)
    # the paper's: |v0| <= sqrt(2U) on every hop, active on one, and a dearer optimum
    speed_p, _, ve_p, _ = _limits(b, paper)
    assert (speed_p <= ve_p * (1 + 1e-6)).all()
    assert np.max(speed_p / ve_p) == pytest.approx(1.0, abs=2e-4)
    assert paper.total_dv > rot.total_dv * (1 + 5e-4)


def test_refine_options_escape_takes_a_criterion():
    from hopopt import RefineOptions
    from hopopt.planning._paths import _escape_criterion

    assert [_escape_criterion(RefineOptions(escape=e).escape) for e in (True, False, None, "paper", "rotating")] \
        == ["paper", None, None, "paper", "rotating"]
    assert RefineOptions().escape is True  # the default as it was
    with pytest.raises(ValueError, match=r"RefineOptions.escape='jacobi'.*'paper', 'rotating'"):
        RefineOptions(escape="jacobi")
    with pytest.raises(ValueError, match="RefineOptions.escape"):
        RefineOptions(escape=1)
    with pytest.raises(ValueError, match="SearchOptions.escape"):
        SearchOptions(escape="jacobi")


def test_hop_limits_read_a_hops_own_criterion(westward):
    """HopLimits uses a hop's escape_speed only when the hop says it is under the same criterion."""
    b, r0, rf, tof = westward
    e = HopOracle(b, max_cone_deg=80.0, escape="rotating").solve(r0, rf, tof)
    paper = HopLimits(max_cone_deg=80.0)
    # judged by the paper's criterion, the edge's (rotating) escape_speed is not reused: sqrt(2U) is evaluated
    assert paper.speed_limit(e, b) == pytest.approx(launch_speed_limit(b, r0, criterion="paper"), rel=1e-12)
    with pytest.raises(ValueError, match="needs body="):
        paper.speed_limit(e)


@pytest.fixture(scope="module")
def didymos():
    try:
        return bodies.load("didymos", match_mass=True)
    except FileNotFoundError as exc:
        pytest.skip(f"Didymos shape model absent (set HOPOPT_DATA): {exc}")


@pytest.mark.slow
def test_plan_on_didymos_differs_the_paper_rejects_a_bound_hop(didymos):
    """A 133 m hop near Didymos's equator at a fixed 7535 s flight: the paper's criterion rejects its launch
    (0.463 m/s > sqrt(2U) = 0.432 m/s) and plan_path finds no path; under the rotating criterion the same plan is
    one hop, verified on the exact field, bound (negative inertial energy; by propagation it comes back)."""
    b = didymos
    centres = b.mesh.triangles_center
    start, goal = (centres[np.argmin(np.linalg.norm(centres - p, axis=1))]
                   for p in (np.array([119.0, -386.0, 30.0]), np.array([236.0, -343.0, -17.0])))
    plans = {esc: plan_path(b, start, goal, max_hop=140.0, seed=0,
                            search=SearchOptions(escape=esc, tof_mean=7535.0, tof_std=0.0, iterations=60))
             for esc in ("paper", "rotating")}
    paper, rot = plans["paper"], plans["rotating"]
    assert not paper.success and "inadmissible" in paper.message
    # the direct hop, as the paper's search judged it: rejected for its speed alone (cones within 45 deg)
    direct = HopOracle(b.with_gravity("fast")).solve(start, goal, 7535.0)
    assert direct.success and [v.name for v in direct.check() if v.name != "clearance"] == ["escape"]
    assert rot.success and rot.n_hops == 1, rot.message
    (h,) = rot.hops
    lim = launch_speed_limit(b.exact, h.r0, h.v0, "rotating")
    assert h.escape_speed < h.delta_v < lim  # above sqrt(2U), below the rotating limit
    assert inertial_energy(b.exact, h.r0, h.v0) < 0
    assert not escapes(b.with_gravity("fast"), h.r0, h.v0)


@pytest.mark.slow
def test_refiners_plan_on_didymos_under_the_rotating_criterion(didymos):
    """plan_path(method="ea+refine" / "ea+scp", search=SearchOptions(escape="rotating")) on the Didymos case above:
    the refined path is returned, every hop bound (negative inertial energy, below the rotating limit) and verified
    on the exact field, while the paper's criterion finds no path. And the refiners' NLPs on the direct hop at its
    fixed 7535 s flight (launch 0.463 m/s > sqrt(2U) = 0.432 m/s, nothing left to optimise): "rotating" returns it,
    "paper" rejects it for its speed.

    The plans' refiners keep the EA's flight times (``free_tof=False``): from this small EA's seed (9919 s) Ipopt
    with free flight times does not converge (2400 iterations, ~60 s) under the rotating bound, nor without one,
    while the paper's tighter bound keeps it near and it converges (0.0967 m/s at 14104 s); plan_path then keeps
    the EA's path."""
    from hopopt import RefineOptions
    from hopopt.planning.refine import refine_ipopt
    from hopopt.planning.scp import refine_scp

    b = didymos
    centres = b.mesh.triangles_center
    start, goal = (centres[np.argmin(np.linalg.norm(centres - p, axis=1))]
                   for p in (np.array([119.0, -386.0, 30.0]), np.array([236.0, -343.0, -17.0])))
    for method in ("ea+refine", "ea+scp"):
        # (the paper's criterion finds no path here: test_plan_on_didymos_differs_the_paper_rejects_a_bound_hop)
        rot = plan_path(b, start, goal, max_hop=140.0, seed=0, method=method, ea={"population": 4, "generations": 3},
                        refine={"free_tof": False},
                        search=SearchOptions(escape="rotating", tof_mean=7535.0, tof_std=0.0, iterations=60))
        assert rot.success and "verified" in rot.message, rot.message
        assert rot.stage_results["refine"].success, rot.stage_results["refine"].message
        for h in rot.hops:
            assert h.delta_v < launch_speed_limit(b.exact, h.r0, h.v0, "rotating")
            assert inertial_energy(b.exact, h.r0, h.v0) < 0
    fast = b.with_gravity("fast")
    direct = HopOracle(fast).solve(start, goal, 7535.0)
    nodes = np.stack([direct.r0, direct.rf])
    # cones of 60 deg: the escape criterion alone decides; checked on the refiners' (fast) field
    for fn, kw in ((refine_ipopt, {"ipopt": {"verify": None}}), (refine_scp, {})):
        res = {esc: fn(fast, nodes, [7535.0], v0=direct.v0[None], **kw,
                       options=RefineOptions(escape=esc, free_tof=False, polish=False, max_cone_deg=60.0))
               for esc in ("paper", "rotating")}
        rot, paper = res["rotating"], res["paper"]
        assert rot.success, rot.message
        (v0,) = rot.v0s
        u = np.cross(fast.omega, rot.nodes[0])
        ve = float(fast.escape_speed(rot.nodes[0]))
        assert np.linalg.norm(v0) > 1.05 * ve and np.linalg.norm(v0 + u) <= ve * (1 + 1e-6)
        # the paper's NLP has no feasible point (Ipopt: infeasible, the seed returned; SCP: escape excess left)
        assert not paper.success, paper.message
        assert ("Infeasible" in paper.message) if fn is refine_ipopt else \
            [v.name for v in paper.violations] == ["cone_or_escape"], paper.message


@pytest.mark.parametrize("solver", ["stm", "rk4", "scp"])  # "cvodes" shares rk4's NLP (35 s here)
def test_refiners_keep_a_bound_westward_launch_above_sqrt_2u(westward, solver):
    """The westward quarter-round hop at its fixed 1600 s (nothing to optimise, 80 deg cones): every refiner (the
    Ipopt integrators and SCP) returns its 10.72 cm/s launch under "rotating" (|v0 + w x r0| <= sqrt(2U)) and finds
    no feasible point under "paper" (sqrt(2U) = 10.53 cm/s)."""
    from hopopt import RefineOptions
    from hopopt.planning.refine import refine_ipopt
    from hopopt.planning.scp import refine_scp

    b, r0, rf, tof = westward
    seed = solve_hop(b, r0, rf, tof)

    def run(esc):
        o = RefineOptions(escape=esc, max_cone_deg=80.0, free_tof=False, polish=b)
        if solver == "scp":
            return refine_scp(b, np.stack([r0, rf]), [tof], v0=seed.v0[None], options=o)
        return refine_ipopt(b, np.stack([r0, rf]), [tof], v0=seed.v0[None], options=o,
                            ipopt={"integrator": solver})

    rot, paper = run("rotating"), run("paper")
    assert rot.success, rot.message
    speed, inertial, ve, u = _limits(b, rot)
    assert speed[0] > 1.01 * ve[0] and inertial[0] <= ve[0] * (1 + 1e-6)
    np.testing.assert_allclose(rot.v0s[0], seed.v0, atol=1e-6 * ve[0])
    assert not paper.success
    assert any(v.name in ("escape", "cone_or_escape") for v in paper.violations) or "Infeasible" in paper.message, \
        paper.message
