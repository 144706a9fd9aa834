"""Multi-hop refinement (multiple-shooting Ipopt and SCP) against closed-form optima.

Known optimum: on a non-rotating sphere with point-mass gravity GM, a hop from
radius R to radius R across a central angle phi has (Lambert minimum-energy
ellipse, a_min = s/2 with s = R (1 + sin(phi/2))) the smallest launch speed

    v^2 = (GM/R) 2 sin(phi/2) / (1 + sin(phi/2)),

launched at 45 deg + phi/4 from the vertical (the velocity is the external
bisector of the directions to the two foci, the empty one on the chord). So on a
sphere the 45 deg cone is always active; with the cone active at theta = 45 deg
the conic through both points gives tan(phi/2) = nu s c / (1 - nu c^2), nu = v^2 R/GM,
s, c = sin, cos of the 45 deg elevation:

    v^2 = (GM/R) 2 tan(phi/2) / (1 + tan(phi/2)).

The minimum speed is concave in phi (~sqrt(phi)), so two hops from rest cost
more than one and the symmetric split of a 2-hop path is a saddle, not the
optimum: with a chord limit max_hop = 2 R sin(theta_D/2) < full chord the
optimum puts the free node at the lens tip, hops theta_D and phi - theta_D.
"""

from __future__ import annotations

import numpy as np
import pytest

from hopopt import bodies
from hopopt.planning.refine import IpoptOptions, RefineOptions, RefineResult, Violation, refine_ipopt
from hopopt.planning.scp import refine_scp

R = 100.0


@pytest.fixture(scope="module")
def sphere():
    return bodies.sphere(R, 5).with_gravity("point_mass")


def v_min(gm, phi):
    s = np.sin(phi / 2)
    return np.sqrt(gm / R * 2 * s / (1 + s))


def v_cone45(gm, phi):
    t = np.tan(phi / 2)
    return np.sqrt(gm / R * 2 * t / (1 + t))


def vertex_pair(body, angle_deg):
    """Two mesh vertices (on the sphere) about ``angle_deg`` apart, their unit radials and exact angle."""
    V = body.mesh.vertices
    u = V / np.linalg.norm(V, axis=1)[:, None]
    ang = np.degrees(np.arccos(np.clip(u @ u[0], -1, 1)))
    j = int(np.argmin(abs(ang - angle_deg)))
    return V[[0, j]], u[[0, j]], np.radians(ang[j])


def test_closed_forms_consistent():
    """The two closed forms agree with a brute-force minimum over the elevation (nu(beta))."""
    gm, phi = 1.0, np.radians(40.0)
    t = np.tan(phi / 2)
    beta = np.linspace(0.01, np.pi / 2 - 0.01, 200001)  # elevation above the horizon
    nu = t / (np.cos(beta) * (np.sin(beta) + t * np.cos(beta)))
    k = np.argmin(nu)
    assert np.sqrt(nu[k] * gm / R) == pytest.approx(v_min(gm, phi), rel=1e-8)
    assert np.degrees(np.pi / 2 - beta[k]) == pytest.approx(45 + np.degrees(phi) / 4, abs=1e-3)
    nu45 = t / (np.cos(np.pi / 4) * (np.sin(np.pi / 4) + t * np.cos(np.pi / 4)))
    assert np.sqrt(nu45 * gm / R) == pytest.approx(v_cone45(gm, phi), rel=1e-12)


@pytest.mark.parametrize("cone, which", [(60.0, "free"), (45.0, "cone")])
def test_ipopt_single_hop_closed_form(sphere, cone, which):
    nodes, radial, phi = vertex_pair(sphere, 40.0)
    ref = v_min(sphere.gm, phi) if which == "free" else v_cone45(sphere.gm, phi)
    if which == "free":  # the optimal launch angle 45 + phi/4 lies inside the cone
        assert 45 + np.degrees(phi) / 4 < cone - 2
    res = refine_ipopt(sphere, nodes, [3000.0], normals=radial, options=RefineOptions(max_cone_deg=cone, polish=sphere))
    assert isinstance(res, RefineResult)
    assert res.success, res.message
    assert res.total_dv == pytest.approx(ref, rel=1e-6)
    assert res.total_dv < res.stats["seed_dv"]
    h = res.hops[0]
    assert h.success and h.miss < 1e-3
    theta = np.degrees(np.arccos(h.v0 @ radial[0] / np.linalg.norm(h.v0)))
    expect = 45 + np.degrees(phi) / 4 if which == "free" else 45.0
    assert theta == pytest.approx(expect, abs=0.02)
    # Ipopt statistics are reported
    # (the "stm" transcription stops on Ipopt's acceptable test once the objective is flat to 1e-6 over 3
    # iterations: the integrator's error floor; the optimum itself is checked to 1e-6 above)
    assert res.iterations > 0 and res.stats["status"] in ("Solve_Succeeded", "Solved_To_Acceptable_Level")
    assert res.stats["solver_time"] > 0 and res.wall_time >= res.stats["solver_time"]
    assert res.violations == []


def test_ipopt_two_hop_free_node_lens_tip(sphere):
    nodes, radial, phi = vertex_pair(sphere, 60.0)
    theta_d = 0.6 * phi
    delta = 2 * R * np.sin(theta_d / 2)
    ref = v_min(sphere.gm, theta_d) + v_min(sphere.gm, phi - theta_d)
    sym = 2 * v_min(sphere.gm, phi / 2)
    assert sym > ref  # the symmetric split is not the optimum
    u0, u1 = radial
    ax = np.cross(u0, u1)
    ax /= np.linalg.norm(ax)
    mid = (u0 * np.cos(phi / 2) + np.cross(ax, u0) * np.sin(phi / 2)) * R + 5 * ax  # symmetric, off the arc
    mid = sphere.closest_point(mid)[0]
    res = refine_ipopt(sphere, np.stack([nodes[0], mid, nodes[1]]), [2000.0, 2500.0], max_hop=delta,
                       options=RefineOptions(max_cone_deg=60.0, polish=sphere))
    assert res.success, res.message
    # facets sag ~1e-4 R below the sphere: the mesh optimum is within 1e-4 of the sphere's
    assert res.total_dv == pytest.approx(ref, rel=1e-4)
    m = res.nodes[1]
    a0 = np.degrees(np.arccos(u0 @ m / np.linalg.norm(m)))
    a1 = np.degrees(np.arccos(u1 @ m / np.linalg.norm(m)))
    assert sorted([a0, a1]) == pytest.approx(sorted([np.degrees(theta_d), np.degrees(phi - theta_d)]), abs=0.05)
    assert abs(m @ ax) < 0.2  # back on the great circle
    assert all(h.success and h.clearance > 0 and np.degrees(h.launch_angle) < 60.1 for h in res.hops)
    assert sphere.signed_height(m) == pytest.approx(0.0, abs=1e-6)


def test_scp_single_hop_cone_active(sphere):
    nodes, radial, phi = vertex_pair(sphere, 40.0)
    res = refine_scp(sphere, nodes, [3000.0], normals=radial, options=RefineOptions(polish=sphere))
    assert res.success, res.message
    assert res.total_dv == pytest.approx(v_cone45(sphere.gm, phi), rel=1e-6)
    assert res.stats["status"] == "converged" and res.stats["accepted"] > 0
    assert res.stats["max_miss"] < 1e-4


def test_scp_single_hop_free_cone(sphere):
    nodes, radial, phi = vertex_pair(sphere, 40.0)
    res = refine_scp(sphere, nodes, [3000.0], normals=radial, options=RefineOptions(max_cone_deg=60.0, polish=sphere))
    assert res.success, res.message
    assert res.total_dv == pytest.approx(v_min(sphere.gm, phi), rel=1e-6)


def test_scp_two_hop_free_node_lens_tip(sphere):
    nodes, radial, phi = vertex_pair(sphere, 60.0)
    theta_d = 0.6 * phi
    ref = v_min(sphere.gm, theta_d) + v_min(sphere.gm, phi - theta_d)
    u0, u1 = radial
    ax = np.cross(u0, u1)
    ax /= np.linalg.norm(ax)
    mid = sphere.closest_point((u0 * np.cos(phi / 2) + np.cross(ax, u0) * np.sin(phi / 2)) * R + 5 * ax)[0]
    res = refine_scp(sphere, np.stack([nodes[0], mid, nodes[1]]), [2000.0, 2500.0], max_hop=2 * R * np.sin(theta_d / 2),
                     options=RefineOptions(max_cone_deg=60.0, polish=sphere))
    assert res.success, res.message
    assert res.total_dv == pytest.approx(ref, rel=1e-4)
    assert abs(res.nodes[1] @ ax) < 0.2


def _perturbed_path(body, n_hops, seed):
    rng = np.random.default_rng(seed)
    V = body.mesh.vertices
    a, c = V[0], body.closest_point(np.array([R * 0.2, R * 0.9, R * 0.3]))[0]
    pts = [a]
    for k in range(1, n_hops):
        p = a + (c - a) * k / n_hops
        p = p / np.linalg.norm(p) * R + rng.normal(0, 4.0, 3)
        pts.append(body.closest_point(p)[0])
    pts.append(c)
    tofs = rng.uniform(900.0, 1600.0, n_hops)
    return np.stack(pts), tofs


@pytest.mark.parametrize("method", ["ipopt", "scp"])
def test_refinement_beats_perturbed_seed(sphere, method):
    nodes, tofs = _perturbed_path(sphere, 3, seed=7)
    chords = np.linalg.norm(np.diff(nodes, axis=0), axis=1)
    max_hop = 1.15 * chords.max()
    f = refine_ipopt if method == "ipopt" else refine_scp
    res = f(sphere, nodes, tofs, max_hop=max_hop, options=RefineOptions(polish=sphere))
    assert res.success, res.message
    assert res.total_dv < 0.97 * res.stats["seed_dv"]
    assert len(res.hops) == 3
    for h in res.hops:  # cones within the reporting tolerance (0.1 deg) of 45 deg
        assert h.success and h.clearance > 0 and not h.escapes
        assert max(np.degrees(h.launch_angle), np.degrees(h.landing_angle)) < 45.1
    assert np.allclose(res.nodes[[0, -1]], nodes[[0, -1]])
    assert np.linalg.norm(np.diff(res.nodes, axis=0), axis=1).max() <= max_hop * (1 + 1e-6)
    assert res.total_dv == pytest.approx(sum(h.delta_v for h in res.hops), rel=1e-12)


def test_waypoint_stays_fixed(sphere):
    nodes, tofs = _perturbed_path(sphere, 3, seed=11)
    mask = np.array([True, True, False, True])
    res = refine_scp(sphere, nodes, tofs, waypoint_mask=mask, max_hop=80.0,
                     options=RefineOptions(polish=False, max_iter=8))
    assert res.hops == []
    assert np.array_equal(res.nodes[1], nodes[1])
    assert not np.array_equal(res.nodes[2], nodes[2])


@pytest.mark.parametrize("method", ["ipopt", "scp"])
def test_squared_objective_same_single_hop_optimum(sphere, method):
    nodes, radial, phi = vertex_pair(sphere, 40.0)
    f = refine_ipopt if method == "ipopt" else refine_scp
    res = f(sphere, nodes, [3000.0], normals=radial,
            options=RefineOptions(polish=sphere, objective="sum_speed_squared"))
    assert res.success, res.message
    assert res.total_dv == pytest.approx(v_cone45(sphere.gm, phi), rel=1e-6)


def test_fixed_tof(sphere):
    """Fixed nodes and tof leave no freedom: the result is the seed's Lambert hop (steeper than 45 deg)."""
    nodes, radial, phi = vertex_pair(sphere, 40.0)
    free = v_cone45(sphere.gm, phi)
    for f in (refine_ipopt, refine_scp):
        res = f(sphere, nodes, [3000.0], normals=radial, options=RefineOptions(free_tof=False, polish=sphere))
        assert res.success, res.message
        assert res.tofs[0] == 3000.0 and res.hops[0].tof == 3000.0
        assert res.total_dv > free * (1 + 1e-3)
        assert res.total_dv == pytest.approx(res.stats["seed_dv"], rel=1e-6)


def test_infeasible_fixed_nodes_named(sphere):
    nodes, radial, phi = vertex_pair(sphere, 40.0)
    res = refine_ipopt(sphere, nodes, [2000.0], max_hop=30.0, normals=radial, options=RefineOptions(polish=sphere))
    assert not res.success
    names = {(v.name, v.hop, v.stage) for v in res.violations}
    assert ("max_hop", 0, "input") in names
    v = next(v for v in res.violations if v.stage == "input")
    assert isinstance(v, Violation) and v.amount == pytest.approx(np.linalg.norm(nodes[1] - nodes[0]) - 30.0)
    assert "max_hop" in res.message


def test_infeasible_free_node_ipopt_reports(sphere):
    nodes, radial, phi = vertex_pair(sphere, 40.0)
    mid = sphere.closest_point(0.5 * (nodes[0] + nodes[1]))[0]
    res = refine_ipopt(sphere, np.stack([nodes[0], mid, nodes[1]]), [1500.0, 1500.0], max_hop=12.0,
                       options=RefineOptions(polish=sphere), ipopt=IpoptOptions(max_outer=1))
    assert not res.success
    assert "Infeasible" in res.stats["status"]
    hit = {v.hop for v in res.violations if v.name == "max_hop" and v.stage == "nlp"}
    assert hit == {0, 1}


def test_bad_input(sphere):
    nodes, radial, _ = vertex_pair(sphere, 40.0)
    with pytest.raises(ValueError, match="tofs"):
        refine_ipopt(sphere, nodes, [1.0, 2.0])
    with pytest.raises(ValueError, match="nodes"):
        refine_ipopt(sphere, nodes[:1], [])
    with pytest.raises(ValueError, match="off the surface"):
        refine_scp(sphere, np.stack([nodes[0], nodes[1] * 1.5]), [1000.0])
    with pytest.raises(ValueError, match="max_cone_deg"):
        refine_ipopt(sphere, nodes, [1000.0], options=RefineOptions(max_cone_deg=95))
    with pytest.raises(ValueError, match="objective"):
        refine_scp(sphere, nodes, [1000.0], options=RefineOptions(objective="time"))
    with pytest.raises(ValueError, match="integrator"):
        refine_ipopt(sphere, nodes, [1000.0], ipopt=IpoptOptions(integrator="euler"))


@pytest.mark.slow
def test_itokawa_scp_beats_seed(itokawa_1k):
    from hopopt.hop import solve_hop

    b = itokawa_1k
    rng = np.random.default_rng(3)
    a = b.closest_point(np.array([-150.0, 20, 60]))[0]
    c = b.closest_point(np.array([30.0, -60, 60]))[0]
    pts = [a] + [b.closest_point(a + (c - a) * k / 3 + rng.normal(0, 6, 3))[0] for k in (1, 2)] + [c]
    nodes, tofs = np.stack(pts), np.array([900.0, 1400.0, 1100.0])
    seed = [solve_hop(b, nodes[i], nodes[i + 1], tofs[i]) for i in range(3)]
    res = refine_scp(b, nodes, tofs, v0=np.stack([h.v0 for h in seed]), max_hop=80.0)
    assert res.success, res.message
    assert res.total_dv < 0.95 * sum(h.delta_v for h in seed)
    assert all(h.admissible and h.fidelity == "exact" for h in res.hops)


def test_batch_gravity_callback_values_and_block_jacobian():
    """The rk4_graph integrator's batched gravity callback: g of every point, and its Jacobian the
    block-diagonal of the analytic tensors."""
    import casadi as ca

    from hopopt.planning.refine import _BatchGravity

    b = bodies.sphere(100.0, 3).with_gravity("exact")
    R = np.array([[150.0, 10, 5], [0, 160, 20], [-170, 5, 0], [30, 40, 180]]).T
    bg = _BatchGravity(b.gravity, R.shape[1])
    np.testing.assert_allclose(np.asarray(bg.fn(R)), b.gravity.evaluate(R.T).acceleration.T, rtol=1e-14)
    x = ca.MX.sym("x", 3, R.shape[1])
    J = np.asarray(ca.Function("J", [x], [ca.jacobian(bg.fn(x), x)])(R))
    T = b.gravity.evaluate(R.T, True).gradient
    for i in range(R.shape[1]):
        np.testing.assert_allclose(J[3 * i:3 * i + 3, 3 * i:3 * i + 3], T[i], rtol=1e-14, atol=1e-20)
        J[3 * i:3 * i + 3, 3 * i:3 * i + 3] = 0.0
    assert np.abs(J).max() == 0.0
    with pytest.raises(RuntimeError, match="non-finite"):
        bg.fn(np.full((3, R.shape[1]), np.nan))


# ---------------------------------------------------------------------------------------- options objects
def test_options_objects_and_their_deprecated_keywords(sphere):
    """The old flat keywords still work for one release: each warns (at the caller) with its new spelling and
    gives the same result bit for bit; unknown keywords and bad fields are named."""
    from hopopt.planning.scp import SCPOptions

    nodes, radial, _ = vertex_pair(sphere, 40.0)
    new = refine_scp(sphere, nodes, [3000.0], normals=radial, options=RefineOptions(polish=False, max_iter=3),
                     scp=SCPOptions(trust0=0.2))
    with pytest.warns(DeprecationWarning, match="is deprecated") as rec:
        old = refine_scp(sphere, nodes, [3000.0], normals=radial, polish=False, max_iter=3, trust0=0.2)
    assert {r.filename for r in rec} == {__file__}
    assert sorted(str(r.message) for r in rec) == [
        f"refine_scp({k}=...) is deprecated, use refine_scp(..., {g}({k}=...))"
        for k, g in (("max_iter", "options=RefineOptions"), ("polish", "options=RefineOptions"),
                     ("trust0", "scp=SCPOptions"))]
    assert np.array_equal(old.v0s, new.v0s) and np.array_equal(old.tofs, new.tofs)
    assert old.stats["history"] == new.stats["history"]
    a = refine_ipopt(sphere, nodes, [3000.0], normals=radial, options=RefineOptions(polish=False),
                     ipopt=IpoptOptions(verify=None, max_outer=1))
    with pytest.warns(DeprecationWarning, match="is deprecated"):
        b = refine_ipopt(sphere, nodes, [3000.0], normals=radial, polish=False, verify=None, max_outer=1)
    assert a.success and np.array_equal(a.v0s, b.v0s) and np.array_equal(a.tofs, b.tofs)
    # dicts work as options, flat keywords override an object's field
    same = refine_scp(sphere, nodes, [3000.0], normals=radial, options={"polish": False, "max_iter": 3},
                      scp={"trust0": 0.2})
    assert np.array_equal(same.v0s, new.v0s)
    with pytest.raises(TypeError, match="refine_ipopt.*'integrater'"):
        refine_ipopt(sphere, nodes, [3000.0], integrater="rk4")
    with pytest.raises(ValueError, match="options has unknown keys.*'polsh'"):
        refine_ipopt(sphere, nodes, [3000.0], options={"polsh": False})
    with pytest.raises(ValueError, match="integrator='euler'"):
        IpoptOptions(integrator="euler")
    with pytest.raises(ValueError, match="max_cone_deg"):
        RefineOptions(max_cone_deg=90.0)


def test_refine_keywords_sorts_a_flat_dict():
    """plan_path's refine={...} in the current spelling: fields into their objects, path keywords kept, defaults
    yielding to a flat key and to an options object (the caller's whole choice for its fields)."""
    from hopopt.planning.refine import refine_keywords
    from hopopt.planning.scp import SCPOptions

    kw = refine_keywords({"max_iter": 50, "n_intervals": 2, "verify": None, "v0": "V", "progress": True})
    assert kw == {"v0": "V", "progress": True, "options": RefineOptions(max_iter=50),
                  "ipopt": IpoptOptions(n_intervals=2, verify=None)}
    kw = refine_keywords({"max_cone_deg": 40.0}, "scp", defaults={"max_cone_deg": 43.0, "polish": False,
                                                                  "max_hop": 9.0})
    assert kw == {"max_hop": 9.0, "options": RefineOptions(max_cone_deg=40.0, polish=False), "scp": SCPOptions()}
    mine = RefineOptions(max_iter=7)
    kw = refine_keywords({"options": mine}, defaults={"max_cone_deg": 43.0, "verify": None})
    assert kw["options"] is mine and kw["ipopt"] == IpoptOptions(verify=None)
    kw = refine_keywords({"options": mine, "polish": False})
    assert kw["options"] == RefineOptions(max_iter=7, polish=False)
    with pytest.raises(TypeError, match="miss_tol"):
        refine_keywords({"miss_tol": 1e-3}, "ipopt")


def test_polished_hops_are_judged_by_hop_limits():
    """The refiners' check of their polished hops is HopLimits (one rule): names, tolerance bands, hop index;
    an arc below the surface is flagged, a positive clearance_min is the NLP's and not re-imposed."""
    from types import SimpleNamespace

    from hopopt.planning._paths import _hop_violations

    def hop(**kw):
        base = dict(r0=np.zeros(3), rf=np.array([10.0, 0, 0]), v0=np.array([0.03, 0, 0.04]), success=True,
                    message="ok", launch_angle=np.radians(30.0), landing_angle=np.radians(40.0), escape_speed=0.1,
                    clearance=2.0)
        return SimpleNamespace(**{**base, **kw})

    ok = [hop(), hop(launch_angle=np.radians(45.05), clearance=-5e-4)]   # inside the 0.1 deg / 1 mm bands
    assert _hop_violations(ok, 45.0, 10.0, 0.5, 0.1, True) == []
    bad = [hop(), hop(landing_angle=np.radians(45.2), v0=np.array([0.2, 0, 0]), rf=np.array([10.1, 0, 0]),
                      clearance=-0.01)]
    got = {(v.name, v.hop) for v in _hop_violations(bad, 45.0, 10.0, 0.0, 0.1, True)}
    assert got == {("landing_cone", 1), ("escape", 1), ("max_hop", 1), ("clearance", 1)}
    assert {v.name for v in _hop_violations(bad, 45.0, None, 0.0, 0.1, False)} == {"landing_cone", "clearance"}


@pytest.mark.parametrize("cls, field, value", [
    ("RefineOptions", "polish_tol", 0.0), ("RefineOptions", "max_iter", -1), ("RefineOptions", "rtol", 0.5),
    ("RefineOptions", "escape", "yes"), ("IpoptOptions", "n_intervals", 0), ("IpoptOptions", "hessian", "bfgs"),
    ("IpoptOptions", "method", "RK4"), ("IpoptOptions", "ipopt_options", "tol=1e-9"),
    ("IpoptOptions", "normal_slope_step", -0.5),
    ("SCPOptions", "miss_tol", -1.0), ("SCPOptions", "restore_steps", 1.5), ("SCPOptions", "solver", 3)])
def test_bad_option_fields_are_named(cls, field, value):
    from hopopt.planning.scp import SCPOptions

    c = {"RefineOptions": RefineOptions, "IpoptOptions": IpoptOptions, "SCPOptions": SCPOptions}[cls]
    with pytest.raises(ValueError, match=f"{cls}.{field}"):
        c(**{field: value})


def test_refiners_dynamics_are_the_rotating_frame_eom():
    """On a spinning body every integrator of the refiners follows hopopt.dynamics.eom, checked against the
    compiled integrator (propagate, rtol 1e-12): the RK4 callback with its discrete sensitivities (against the
    STM), the RK4 CasADi graph (same numbers), CVODES, and SCP's arrival acceleration (against a central
    difference of propagated velocities). Without the Coriolis and centrifugal terms the arc ends 4 m away."""
    from hopopt.dynamics import propagate
    from hopopt.planning.intervals import _cvodes_function, _rk4_function, _rk4_numeric
    from hopopt.planning.scp import _linearise

    b = bodies.sphere(R, 3).with_rotation_period(2 * 3600.0).with_gravity("point_mass")
    r0 = b.closest_point([R, 0.0, 0.0])[0]
    v0 = np.array([0.05, 0.01, 0.01])
    x0, dt = np.r_[r0, v0], 300.0
    tr = propagate(b, r0, v0, dt, rtol=1e-12, stm=True)
    assert tr.success
    Y, S = _rk4_numeric(b.gravity, float(b.spin_rate), 400, x0[None], np.array([dt]), True)
    assert np.abs(Y[0] - tr.final_state).max() < 1e-9
    assert np.abs(S[0, :, :6] - tr.stm).max() < 1e-8 * np.abs(tr.stm).max()
    still, _ = _rk4_numeric(b.gravity, 0.0, 400, x0[None], np.array([dt]), False)
    assert np.abs(still[0, :3] - tr.final_state[:3]).max() > 1.0   # the spin terms matter here
    fn, _keep = _rk4_function(b, 1, 400)
    assert np.allclose(np.asarray(fn(x0[:, None], np.array([[dt]]))).ravel(), Y[0], rtol=1e-13, atol=0)
    cv, _ = _cvodes_function(b, 1)
    assert np.abs(np.asarray(cv(x0[:, None], np.array([[dt]]))).ravel() - tr.final_state).max() < 1e-6
    af = _linearise(b, np.stack([r0, tr.final_state[:3]]), v0[None], np.array([dt]), 1e-12)[0][2]
    h = 1e-2
    fd = (propagate(b, r0, v0, dt + h, rtol=1e-12).final_state[3:]
          - propagate(b, r0, v0, dt - h, rtol=1e-12).final_state[3:]) / (2 * h)
    assert np.abs(af - fd).max() < 1e-6 * np.abs(af).max()


def test_windows_refine_a_long_path_piece_by_piece(sphere):
    """windows="first": 12 hops as two overlapping 10-hop windows with fixed ends; each window is checked, the
    result is feasible, no worse than its seed and close to the whole-path refinement."""
    from hopopt.planning import refine as rf

    nodes, tofs = _perturbed_path(sphere, 12, seed=3)
    max_hop = 1.15 * np.linalg.norm(np.diff(nodes, axis=0), axis=1).max()
    whole = refine_ipopt(sphere, nodes, tofs, max_hop=max_hop, options=RefineOptions(polish=False),
                         ipopt=IpoptOptions(verify=None, windows="off"))
    res = refine_ipopt(sphere, nodes, tofs, max_hop=max_hop, options=RefineOptions(polish=False),
                       ipopt=IpoptOptions(verify=None, windows="first"))
    assert whole.success and res.success, (whole.message, res.message)
    assert "windows" not in whole.stats
    w = res.stats["windows"]
    assert [x["hops"] for x in w] == [[0, rf.WINDOW_HOPS], [12 - rf.WINDOW_HOPS, 12]]
    assert all(x["success"] and x["dv"] <= x["seed_dv"] for x in w)
    assert res.total_dv < 0.97 * res.stats["seed_dv"]
    assert res.total_dv <= 1.02 * whole.total_dv
    assert np.array_equal(res.nodes[[0, -1]], nodes[[0, -1]])
    assert np.linalg.norm(np.diff(res.nodes, axis=0), axis=1).max() <= max_hop


def test_windows_auto_for_long_paths_then_the_whole_path(sphere, monkeypatch):
    """windows="auto": a path of WINDOW_MIN_HOPS hops is refined in windows; when a window's hops stay unrefined
    (forced here) the whole path is refined in one NLP; "off": the whole path, then the backtracking attempt."""
    from hopopt.planning import refine as rf
    from hopopt.planning import shooting

    real = shooting.solve_passes
    calls, fail = [], {"first_window": True, "every_window": False}

    def failing_window(body, path, options=None, **kw):
        out = real(body, path, options, **kw)
        calls.append((len(path.tofs), kw.get("backtrack")))
        window = len(path.tofs) < rf.WINDOW_MIN_HOPS
        if window and (fail["every_window"] or (fail["first_window"] and len(calls) <= 2)):
            out["final_ok"], out["status"] = False, "forced failure (test)"
        return out

    monkeypatch.setattr(shooting, "solve_passes", failing_window)
    H = rf.WINDOW_MIN_HOPS
    nodes, tofs = _perturbed_path(sphere, H, seed=5)
    max_hop = 1.15 * np.linalg.norm(np.diff(nodes, axis=0), axis=1).max()
    res = refine_ipopt(sphere, nodes, tofs, max_hop=max_hop, options=RefineOptions(polish=False),
                       ipopt=IpoptOptions(verify=None))
    assert res.success, res.message
    # window 1 failed (both its attempts), its halves and window 2 succeeded: every hop covered, no whole path
    assert calls[:2] == [(rf.WINDOW_HOPS, False), (rf.WINDOW_HOPS, True)]
    assert max(n for n, _ in calls) == rf.WINDOW_HOPS
    w = res.stats["windows"]
    assert [x["success"] for x in w] == [False, True, True, True]
    assert w[1]["hops"][1] - w[1]["hops"][0] == rf.WINDOW_HOPS // 2
    assert res.total_dv < res.stats["seed_dv"] and "16 of 16 hops covered" in res.message
    calls.clear()
    fail["every_window"] = True
    whole = refine_ipopt(sphere, nodes, tofs, max_hop=max_hop, options=RefineOptions(polish=False),
                         ipopt=IpoptOptions(verify=None))
    assert whole.success, whole.message
    assert calls[-1] == (H, False) and max(n for n, _ in calls[:-1]) < H
    assert not any(x["success"] for x in whole.stats["windows"])
    assert whole.stats["first_attempt"]["status"].startswith("windows: 0 of")
    calls.clear()
    off = refine_ipopt(sphere, nodes, tofs, max_hop=max_hop, options=RefineOptions(polish=False),
                       ipopt=IpoptOptions(verify=None, windows="off"))
    assert calls[0] == (H, False) and "windows" not in off.stats


def test_windows_option_named_in_errors():
    with pytest.raises(ValueError, match="windows"):
        IpoptOptions(windows="always")


def test_normal_slopes_on_a_sphere():
    """On a sphere the outward normal is r / R, so d n / d t = t / R along any tangent t. The local normal is an
    area-weighted mean over a ball of facets (piecewise constant at the facet scale): the central differences
    match to 30 % at the refiner's step (0.5 normal radii), 20 % at one normal radius."""
    from hopopt.planning.shooting import normal_slopes

    body = bodies.sphere(R, 5)
    rng = np.random.default_rng(0)
    u = rng.normal(size=(12, 3))
    u /= np.linalg.norm(u, axis=1)[:, None]
    P = body.closest_point(u * R)[0]
    n = P / np.linalg.norm(P, axis=1)[:, None]
    t1 = np.cross(n, [0.3, 0.4, 0.866])
    t1 /= np.linalg.norm(t1, axis=1)[:, None]
    t2 = np.cross(n, t1)
    for factor, tol in ((0.5, 0.3), (1.0, 0.2)):
        dn = normal_slopes(body, P, t1, t2, factor * body.normal_radius)
        assert dn.shape == (12, 6)
        assert np.linalg.norm(dn[:, :3] * R - t1, axis=1).max() < tol
        assert np.linalg.norm(dn[:, 3:] * R - t2, axis=1).max() < tol
    with pytest.raises(ValueError, match="step must be > 0"):
        normal_slopes(body, P, t1, t2, 0.0)


@pytest.mark.parametrize("step", [0.0, 0.5])
def test_normal_slopes_option_reaches_the_lens_tip(sphere, step):
    """The two-hop lens tip (45 deg cones, the middle node seeded a fifth of the way along and 8 m off the great
    circle) is reached with the cone normals constant within a pass (0) and following the nodes (0.5); with them
    following, the first chart pass is already within 0.1 % of the optimum (constant: 1.8 % above it)."""
    nodes, radial, phi = vertex_pair(sphere, 80.0)
    u0, u1 = radial
    ax = np.cross(u0, u1)
    ax /= np.linalg.norm(ax)
    mid = sphere.closest_point((u0 * np.cos(0.2 * phi) + np.cross(ax, u0) * np.sin(0.2 * phi)) * R + 8 * ax)[0]
    res = refine_ipopt(sphere, np.stack([nodes[0], mid, nodes[1]]), [2000.0, 2500.0],
                       max_hop=2 * R * np.sin(0.375 * phi), options=RefineOptions(polish=False),
                       ipopt=IpoptOptions(normal_slope_step=step))
    assert res.success, res.message
    charts = [p["dv"] for p in res.stats["passes"] if p["stage"] == "chart" and "dv" in p]
    first = charts[0] / res.total_dv - 1
    assert abs(first) < 1e-3 if step else first > 1e-2
    # both end at the closed-form optimum (one hop at the chord bound, 45 deg cones active; the mesh nodes sit up
    # to 1e-4 R below the sphere): the normals only steer the passes
    ref = v_cone45(sphere.gm, 0.75 * phi) + v_cone45(sphere.gm, 0.25 * phi)
    assert res.total_dv == pytest.approx(ref, rel=5e-4)


def test_third_attempt_with_constant_normals(sphere, monkeypatch):
    """Two failed attempts with the normals' slopes (plain, then backtracking; forced here) are followed by a
    third with the cone normals constant within each pass, whose result is returned; with normal_slope_step=0
    there is no third attempt (it would repeat the first)."""
    from hopopt.planning import shooting

    real = shooting.solve_passes
    calls = []

    def failing_with_slopes(body, path, options=None, **kw):
        out = real(body, path, options, **kw)
        calls.append((kw.get("backtrack"), kw.get("normal_slope_step")))
        if kw.get("normal_slope_step"):
            out["final_ok"], out["status"] = False, "forced failure (test)"
        return out

    monkeypatch.setattr(shooting, "solve_passes", failing_with_slopes)
    nodes, tofs = _perturbed_path(sphere, 3, seed=2)
    max_hop = 1.15 * np.linalg.norm(np.diff(nodes, axis=0), axis=1).max()
    res = refine_ipopt(sphere, nodes, tofs, max_hop=max_hop, options=RefineOptions(polish=False),
                       ipopt=IpoptOptions(verify=None))
    assert calls == [(False, 0.5), (True, 0.5), (False, 0.0)]
    assert res.success, res.message
    assert res.stats["attempts"] == 3 and [a["status"] for a in res.stats["earlier_attempts"]] == [
        "forced failure (test)"] * 2
    calls.clear()
    res0 = refine_ipopt(sphere, nodes, tofs, max_hop=max_hop, options=RefineOptions(polish=False),
                        ipopt=IpoptOptions(verify=None, normal_slope_step=0.0))
    assert calls == [(False, 0.0)] and res0.stats["attempts"] == 1
    assert res0.total_dv == res.total_dv  # the third attempt is the refinement without slopes


def test_failed_chart_pass_with_slopes_is_retried(sphere, monkeypatch):
    """A chart pass that fails while it models the normals' slopes (forced here) is solved again with constant
    normals, and the next chart pass models them again; the refinement then ends as usual."""
    from hopopt.planning import shooting

    real = shooting._Passes._solve
    seen = []

    def solve(self, final, pv, ab_b):
        sol, ok, rec = real(self, final, pv, ab_b)
        seen.append((final, self.slopes_used))
        if not final and self.slopes_used and len(seen) == 1:
            ok, rec["status"] = False, "forced failure (test)"
        return sol, ok, rec

    monkeypatch.setattr(shooting._Passes, "_solve", solve)
    nodes, tofs = _perturbed_path(sphere, 3, seed=2)
    max_hop = 1.15 * np.linalg.norm(np.diff(nodes, axis=0), axis=1).max()
    res = refine_ipopt(sphere, nodes, tofs, max_hop=max_hop, options=RefineOptions(polish=False),
                       ipopt=IpoptOptions(verify=None))
    assert res.success, res.message
    p = res.stats["passes"]
    assert p[0]["retry"] == "constant normals" and p[0]["status"] == "forced failure (test)"
    assert seen[:3] == [(False, True), (False, False), (False, True)]  # slopes, the retry without, slopes again
    assert p[1]["stage"] == "chart" and "retry" not in p[1]
