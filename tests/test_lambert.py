"""Lambert solver and point-mass hop guess: independent reference (lamberthub), propagation round trips.

References and tolerances
-------------------------
* ``lamberthub.izzo2015`` (poliastro's Izzo 2015 port, test-only): velocities within 1e-9 relative.
  At transfer angles below ~1e-5 rad lamberthub's ``sigma = sqrt(1 - rho^2)`` loses digits to
  cancellation (relative error ~ eps / sigma^2 in the tangential speed, 2e-3 at 1e-7 rad); only that
  factor is corrected in the reference (the tangential speed is proportional to sigma), and the
  uncorrected reference is checked against that error model. Propagation shows which one is right.
* Round trips: SciPy DOP853 at rtol 1e-12 arrives within 1e-6 m of the target.
"""

from __future__ import annotations

import math
import subprocess
import sys

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st
from scipy.integrate import solve_ivp

from hopopt.lambert import COLLINEAR_SIN, LambertError, hop_guess, lambert

GM = 2.34  # m^3/s^2, Itokawa-like
W = 2.0 * math.pi / (12.132 * 3600.0)
OMEGA = np.array([0.0, 0.0, W])
EPS = np.finfo(float).eps


# ----------------------------------------------------------------------------------------------------------
# helpers


def propagate(r, v, tof, mu=GM, omega=0.0, center=(0.0, 0.0, 0.0)):
    """Point-mass two-body problem, optionally in a frame rotating at omega about z through center."""
    cx, cy, cz = center

    def rhs(t, y):
        x, yy, z, vx, vy, vz = y
        px, py, pz = x - cx, yy - cy, z - cz
        r3 = (px * px + py * py + pz * pz) ** 1.5
        ax = -mu * px / r3 + 2.0 * omega * vy + omega * omega * px
        ay = -mu * py / r3 - 2.0 * omega * vx + omega * omega * py
        az = -mu * pz / r3
        return [vx, vy, vz, ax, ay, az]

    sol = solve_ivp(rhs, (0.0, tof), np.r_[r, v], method="DOP853", rtol=1e-12, atol=1e-12)
    assert sol.success, sol.message
    return sol.y[:3, -1], sol.y[3:, -1]


def periapsis(r, v, mu=GM):
    h = np.linalg.norm(np.cross(r, v))
    energy = 0.5 * v @ v - mu / np.linalg.norm(r)
    e = math.sqrt(max(0.0, 1.0 + 2.0 * energy * h * h / mu**2))
    return h * h / mu / (1.0 + e)


def unit(a):
    a = np.asarray(a, dtype=float)
    return a / np.linalg.norm(a)


def rotated_towards(u, w, angle):
    """Unit vector at ``angle`` from unit ``u`` in the plane of u and w."""
    p = unit(w - (w @ u) * u)
    return math.cos(angle) * u + math.sin(angle) * p


def geometries(n, seed, angles=True):
    """n hop geometries: GM 2.34, radii 100-300 m, tof 0.3-2 h, both directions; a third at small angles."""
    rng = np.random.default_rng(seed)
    out = []
    for i in range(n):
        u = unit(rng.normal(size=3))
        w = unit(rng.normal(size=3))
        if angles and i % 6 == 0:
            w = rotated_towards(u, w, 10.0 ** rng.uniform(-7.0, -6.0))  # within 1e-6 rad of 0
        elif angles and i % 6 == 1:
            w = rotated_towards(u, w, 10.0 ** rng.uniform(-6.0, -1.0))  # small angles
        r1 = u * rng.uniform(100.0, 300.0)
        r2 = w * rng.uniform(100.0, 300.0)
        out.append((r1, r2, rng.uniform(0.3, 2.0) * 3600.0, bool(i % 2)))
    return out


def reference_error(v_ref, r, r1, r2):
    """Allowed |v - v_ref|: 1e-9 relative plus lamberthub's own sigma-cancellation error (~eps / sigma^2 of v_t)."""
    c = np.linalg.norm(r2 - r1)
    rho = (np.linalg.norm(r1) - np.linalg.norm(r2)) / c
    sigma2 = max(1.0 - rho * rho, EPS)
    ur = unit(r)
    vt = np.linalg.norm(v_ref - (v_ref @ ur) * ur)
    return 1e-9 * np.linalg.norm(v_ref) + 10.0 * EPS / sigma2 * vt


# ----------------------------------------------------------------------------------------------------------
# independent reference


def test_matches_lamberthub_540_geometries():
    izzo2015 = pytest.importorskip("lamberthub").izzo2015
    geo = geometries(540, seed=11)
    worst_plain = worst_radial = 0.0
    n_small = n_plain = 0
    for r1, r2, tof, pro in geo:
        v1, v2 = lambert(r1, r2, tof, GM, prograde=pro)
        b1, b2 = izzo2015(GM, r1, r2, tof, 0, pro, True, 35, 1e-13, 1e-13)
        for v, b, r in ((v1, b1, r1), (v2, b2, r2)):
            assert np.linalg.norm(v - b) <= reference_error(b, r, r1, r2)
            worst_radial = max(worst_radial, abs((v - b) @ unit(r)) / np.linalg.norm(b))
        angle = math.acos(np.clip(unit(r1) @ unit(r2), -1.0, 1.0))
        n_small += angle < 1e-6
        if angle > 1e-4:  # lamberthub's cancellation below 1e-16 relative here: plain comparison
            n_plain += 1
            worst_plain = max(worst_plain, np.linalg.norm(v1 - b1) / np.linalg.norm(b1),
                              np.linalg.norm(v2 - b2) / np.linalg.norm(b2))
    assert n_small >= 90 and n_plain >= 400
    assert worst_plain <= 1e-9, worst_plain
    assert worst_radial <= 1e-12, worst_radial


def test_small_angle_hopopt_beats_uncorrected_reference():
    """At 1e-7 rad the uncorrected lamberthub arc misses by more than ours: the correction is justified."""
    izzo2015 = pytest.importorskip("lamberthub").izzo2015
    rng = np.random.default_rng(3)
    u = unit(rng.normal(size=3))
    r1 = 150.0 * u
    r2 = 260.0 * rotated_towards(u, unit(rng.normal(size=3)), 1e-7)
    tof = 3000.0
    pro = bool(np.cross(r1, r2)[2] > 0)  # the short (radial) way
    v1, _ = lambert(r1, r2, tof, GM, prograde=pro)
    b1, _ = izzo2015(GM, r1, r2, tof, 0, pro, True, 35, 1e-13, 1e-13)
    miss_ours = np.linalg.norm(propagate(r1, v1, tof)[0] - r2)
    miss_ref = np.linalg.norm(propagate(r1, b1, tof)[0] - r2)
    assert miss_ours < 1e-8
    assert miss_ours < miss_ref


def test_multi_revolution_matches_lamberthub():
    izzo2015 = pytest.importorskip("lamberthub").izzo2015
    rng = np.random.default_rng(5)
    compared = infeasible = 0
    for i in range(240):
        r1 = unit(rng.normal(size=3)) * rng.uniform(100.0, 300.0)
        r2 = unit(rng.normal(size=3)) * rng.uniform(100.0, 300.0)
        tof = rng.uniform(2.0, 30.0) * 3600.0
        revs, pro, low = 1 + i % 3, bool(i % 2), bool((i // 2) % 2)
        try:
            ref = izzo2015(GM, r1, r2, tof, revs, pro, low, 35, 1e-13, 1e-13)
        except ValueError:
            with pytest.raises(LambertError, match="no solution with revs"):
                lambert(r1, r2, tof, GM, prograde=pro, revs=revs, low_path=low)
            infeasible += 1
            continue
        v1, v2 = lambert(r1, r2, tof, GM, prograde=pro, revs=revs, low_path=low)
        assert np.linalg.norm(v1 - ref[0]) <= 1e-9 * np.linalg.norm(ref[0])
        assert np.linalg.norm(v2 - ref[1]) <= 1e-9 * np.linalg.norm(ref[1])
        compared += 1
    assert compared > 100 and infeasible > 10


def test_multi_revolution_round_trip():
    r1, r2 = np.array([200.0, 0.0, 0.0]), np.array([-50.0, 150.0, 30.0])
    tof = 20.0 * 3600.0
    for low in (True, False):
        v1, v2 = lambert(r1, r2, tof, GM, revs=1, low_path=low)
        rf, vf = propagate(r1, v1, tof)
        assert np.linalg.norm(rf - r2) < 1e-6
        assert np.linalg.norm(vf - v2) < 1e-9
    a, _ = lambert(r1, r2, tof, GM, revs=1, low_path=True)
    b, _ = lambert(r1, r2, tof, GM, revs=1, low_path=False)
    assert np.linalg.norm(a - b) > 1e-3  # two distinct solutions


def test_multi_revolution_near_parabolic_x():
    """Very long tof with revs >= 1 drives x to within 0.01 of 1 (Battin branch with the revolution term)."""
    izzo2015 = pytest.importorskip("lamberthub").izzo2015
    r1, r2 = np.array([200.0, 0.0, 0.0]), np.array([-50.0, 150.0, 30.0])
    for revs, tof_days in ((1, 60.0), (1, 400.0), (2, 400.0)):
        tof = tof_days * 86400.0
        for low in (True, False):
            v1, v2 = lambert(r1, r2, tof, GM, revs=revs, low_path=low)
            b1, b2 = izzo2015(GM, r1, r2, tof, revs, True, low, 35, 1e-14, 1e-14)
            assert np.linalg.norm(v1 - b1) <= 1e-9 * np.linalg.norm(b1)
            assert np.linalg.norm(v2 - b2) <= 1e-9 * np.linalg.norm(b2)


@pytest.mark.parametrize("lam", [-0.9, -0.3, 0.0, 0.4, 0.95])
@pytest.mark.parametrize("revs", [0, 1])
def test_time_of_flight_branches_continuous(lam, revs):
    """T(x): Battin (|x-1| < 0.01), Lagrange (< 0.2) and Lancaster agree at the switch points."""
    from hopopt.lambert import _tof

    for x_switch in (0.8, 0.99, 1.01, 1.2):
        if revs and x_switch > 1.0:
            continue
        lo, hi = _tof(np.nextafter(x_switch, -np.inf), lam, revs), _tof(np.nextafter(x_switch, np.inf), lam, revs)
        assert abs(lo - hi) <= 1e-12 * abs(lo), (x_switch, lo, hi)
    # and T(x) against its integral definition at a few x (elliptic, M = 0): Lancaster's x=0 value
    if revs == 0:
        assert abs(_tof(0.0, lam, 0) - (math.acos(lam) + lam * math.sqrt(1.0 - lam * lam))) < 1e-14


# ----------------------------------------------------------------------------------------------------------
# round trips


def test_round_trip_random_geometries():
    worst = 0.0
    for r1, r2, tof, pro in geometries(48, seed=7):
        v1, v2 = lambert(r1, r2, tof, GM, prograde=pro)
        if periapsis(r1, v1) < 5.0:  # long way at ~0 deg: near-radial fall through the centre
            continue
        rf, vf = propagate(r1, v1, tof)
        worst = max(worst, np.linalg.norm(rf - r2))
        assert np.linalg.norm(vf - v2) < 1e-9
    assert worst < 1e-6, worst


@pytest.mark.parametrize("angle", [0.0, 1e-14, 1e-11, 1e-9, 1e-7, 1e-4])
@pytest.mark.parametrize("radii", [(150.0, 260.0), (260.0, 150.0)])
def test_round_trip_near_zero_angle(angle, radii):
    u = unit([0.3, -0.5, 0.8])
    r1 = radii[0] * u
    r2 = radii[1] * rotated_towards(u, np.array([1.0, 0.2, 0.1]), angle) if angle else radii[1] * u
    tof = 2400.0
    v1, v2 = lambert(r1, r2, tof, GM)
    rf, vf = propagate(r1, v1, tof)
    assert np.linalg.norm(rf - r2) < 1e-6
    assert np.linalg.norm(vf - v2) < 1e-9


def test_prograde_means_angular_momentum_along_reference():
    r1, r2 = np.array([200.0, 30.0, 10.0]), np.array([-20.0, 180.0, -40.0])
    v1, _ = lambert(r1, r2, 3600.0, GM, prograde=True)
    assert np.cross(r1, v1)[2] > 0
    v1, _ = lambert(r1, r2, 3600.0, GM, prograde=False)
    assert np.cross(r1, v1)[2] < 0
    n = np.array([0.0, -1.0, 0.2])
    for pro in (True, False):
        v1, _ = lambert(r1, r2, 3600.0, GM, prograde=pro, normal=n)
        assert (np.cross(r1, v1) @ n > 0) == pro


# ----------------------------------------------------------------------------------------------------------
# near 180 deg


@pytest.mark.parametrize("offset", [0.0, 1e-13, 1e-9, 1e-5])
@pytest.mark.parametrize("normal", [(0.0, 0.0, 1.0), (0.0, 1.0, 0.0), (0.0, 0.6, -0.8)])
def test_near_180_with_normal_round_trip(offset, normal):
    r1 = np.array([200.0, 0.0, 0.0])
    r2 = np.array([-150.0, 0.0, 0.0]) + 150.0 * offset * unit([0.0, 1.0, 1.0])
    tof = 3600.0
    v1, v2 = lambert(r1, r2, tof, GM, normal=normal)
    rf, vf = propagate(r1, v1, tof)
    assert np.linalg.norm(rf - r2) < 1e-6
    h = unit(np.cross(r1, v1))
    if np.linalg.norm(np.cross(r1, r2)) < COLLINEAR_SIN * 200.0 * 150.0:
        assert h @ unit(normal) > 1.0 - 1e-9  # plane normal to the hint, prograde about it
    else:
        assert abs(h @ unit(np.cross(r1, r2))) > 1.0 - 1e-9  # the geometric plane wins once it is defined


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_near_180_generic_direction_accuracy(seed):
    """Generic (non axis-aligned) near-antipodal geometries: exact arrival and the 180 deg speeds.

    Catches lambda = sqrt(1 - c/s) (error ~sqrt(eps) near 180 deg); the rounding of r1 x r2 tilts the
    plane about r1 only, so the arrival stays exact.
    """
    rng = np.random.default_rng(seed)
    u = unit(rng.normal(size=3))
    w = unit(rng.normal(size=3))
    tof = 3600.0
    # reference: exactly antipodal along x, where lambda = 0 exactly
    e1, _ = lambert([200.0, 0.0, 0.0], [-150.0, 0.0, 0.0], tof, GM, normal=[0.0, 0.0, 1.0])
    vr_ref, vt_ref = e1[0], e1[1]
    for delta in (0.0, 1e-14, 1e-12, 1e-10, 1e-9, 1e-8, 1e-7, 1e-6):
        r1 = 200.0 * u
        r2 = -150.0 * rotated_towards(u, w, delta)
        v1, v2 = lambert(r1, r2, tof, GM, normal=np.cross(u, w))
        vr = v1 @ u
        vt = np.linalg.norm(v1 - vr * u)
        assert abs(vr - vr_ref) <= 2.0 * delta * abs(vt_ref) + 1e-13 * np.linalg.norm(e1), delta
        assert abs(vt - vt_ref) <= 2.0 * delta * abs(vt_ref) + 1e-13 * np.linalg.norm(e1), delta
        if delta >= 1e-10:
            assert np.linalg.norm(propagate(r1, v1, tof)[0] - r2) < 1e-6, delta


def test_near_180_without_hint_default_plane():
    """Documented default: plane through r1 whose normal is closest to +z, counter-clockwise about +z."""
    r1 = np.array([120.0, 160.0, 50.0])
    r2 = -0.75 * r1
    v1, v2 = lambert(r1, r2, 3600.0, GM)
    h = unit(np.cross(r1, v1))
    zp = unit(np.array([0.0, 0.0, 1.0]) - unit(r1)[2] * unit(r1))
    assert h @ zp > 1.0 - 1e-12
    assert np.linalg.norm(propagate(r1, v1, 3600.0)[0] - r2) < 1e-6
    v1r, _ = lambert(r1, r2, 3600.0, GM, prograde=False)
    assert unit(np.cross(r1, v1r)) @ zp < -1.0 + 1e-12


def test_near_180_along_z_without_hint_raises():
    with pytest.raises(LambertError, match="pass normal="):
        lambert([0.0, 0.0, 200.0], [0.0, 0.0, -100.0], 3600.0, GM)
    v1, _ = lambert([0.0, 0.0, 200.0], [0.0, 0.0, -100.0], 3600.0, GM, normal=[1.0, 0.0, 0.0])
    assert np.linalg.norm(propagate(np.array([0.0, 0.0, 200.0]), v1, 3600.0)[0] - [0.0, 0.0, -100.0]) < 1e-6


def test_zero_angle_along_z_is_radial():
    r1, r2 = np.array([0.0, 0.0, 200.0]), np.array([0.0, 0.0, 120.0])
    v1, v2 = lambert(r1, r2, 1800.0, GM)
    assert abs(v1[0]) + abs(v1[1]) < 1e-15
    assert np.linalg.norm(propagate(r1, v1, 1800.0)[0] - r2) < 1e-6


# ----------------------------------------------------------------------------------------------------------
# hops on the spinning body


def hops(n, seed):
    rng = np.random.default_rng(seed)
    for _ in range(n):
        u = unit(rng.normal(size=3))
        r0 = u * rng.uniform(100.0, 300.0)
        d = rng.normal(size=3)
        d = unit(d - (d @ u) * u)
        rf = r0 + rng.uniform(10.0, 300.0) * d
        yield r0, rf, rng.uniform(0.5, 1.5) * 3600.0


def test_hop_guess_is_exact_point_mass_hop():
    worst_r = worst_v = 0.0
    for r0, rf, tof in hops(64, seed=1):
        v0, vf = hop_guess(GM, OMEGA, r0, rf, tof)
        r_end, v_end = propagate(r0, v0, tof, omega=W)
        worst_r = max(worst_r, np.linalg.norm(r_end - rf))
        worst_v = max(worst_v, np.linalg.norm(v_end - vf))
    assert worst_r < 1e-6, worst_r
    assert worst_v < 1e-9, worst_v


def test_hop_guess_long_way_and_center():
    center = np.array([3.0, -2.0, 1.5])
    n = 0
    for r0, rf, tof in hops(12, seed=2):
        for way in ("short", "long"):
            v0, vf = hop_guess(GM, OMEGA, r0 + center, rf + center, tof, center=center, way=way)
            if periapsis(r0, v0 + np.cross(OMEGA, r0)) < 5.0:
                continue
            r_end, v_end = propagate(r0 + center, v0, tof, omega=W, center=center)
            assert np.linalg.norm(r_end - rf - center) < 1e-6
            assert np.linalg.norm(v_end - vf) < 1e-9
            n += 1
    assert n >= 15
    # short and long are the two senses of the inertial transfer
    r0, rf, tof = next(hops(1, seed=3))
    th = W * tof
    rf_in = np.array([[math.cos(th), -math.sin(th), 0], [math.sin(th), math.cos(th), 0], [0, 0, 1]]) @ rf
    h_short = np.cross(r0, hop_guess(GM, OMEGA, r0, rf, tof, way="short")[0] + np.cross(OMEGA, r0))
    h_long = np.cross(r0, hop_guess(GM, OMEGA, r0, rf, tof, way="long")[0] + np.cross(OMEGA, r0))
    assert h_short @ np.cross(r0, rf_in) > 0 > h_long @ np.cross(r0, rf_in)


def test_hop_guess_zero_spin_equals_lambert():
    r0, rf = np.array([150.0, 20.0, 30.0]), np.array([60.0, 140.0, -10.0])
    v0, vf = hop_guess(GM, [0.0, 0.0, 0.0], r0, rf, 3000.0)
    a, b = lambert(r0, rf, 3000.0, GM)
    np.testing.assert_array_equal(v0, a)
    np.testing.assert_array_equal(vf, b)


def test_hop_guess_antipodal_uses_normal():
    """Target rotated to the inertial antipode: the plane follows the hint; the hop still lands."""
    tof = 3600.0
    th = W * tof
    r0 = np.array([180.0, 40.0, 0.0])
    rf_in = -0.8 * r0
    rf = np.array([[math.cos(th), math.sin(th), 0], [-math.sin(th), math.cos(th), 0], [0, 0, 1]]) @ rf_in
    for normal in ([0.0, 0.0, 1.0], [0.0, 0.0, -1.0], unit([-40.0, 180.0, 100.0])):
        v0, vf = hop_guess(GM, OMEGA, r0, rf, tof, normal=normal)
        r_end, v_end = propagate(r0, v0, tof, omega=W)
        assert np.linalg.norm(r_end - rf) < 1e-6
        h = unit(np.cross(r0, v0 + np.cross(OMEGA, r0)))
        nperp = unit(np.asarray(normal) - (np.asarray(normal) @ unit(r0)) * unit(r0))
        assert h @ nperp > 1.0 - 1e-9


# ----------------------------------------------------------------------------------------------------------
# property test


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    d1=st.tuples(*[st.floats(-1.0, 1.0)] * 3),
    d2=st.tuples(*[st.floats(-1.0, 1.0)] * 3),
    n1=st.floats(100.0, 300.0),
    n2=st.floats(100.0, 300.0),
    tof_h=st.floats(0.3, 2.0),
    prograde=st.booleans(),
)
def test_property_round_trip(d1, d2, n1, n2, tof_h, prograde):
    assume(np.linalg.norm(d1) > 0.1 and np.linalg.norm(d2) > 0.1)
    r1, r2 = n1 * unit(d1), n2 * unit(d2)
    assume(np.linalg.norm(r2 - r1) > 1e-3)
    tof = tof_h * 3600.0
    try:
        v1, v2 = lambert(r1, r2, tof, GM, prograde=prograde)
    except LambertError as exc:  # documented: antipodal along z needs a plane hint
        assert "pass normal=" in str(exc)
        assert np.linalg.norm(np.cross(unit(r1), [0.0, 0.0, 1.0])) < 1e-8 and unit(r1) @ unit(r2) < 0
        v1, v2 = lambert(r1, r2, tof, GM, prograde=prograde, normal=[1.0, 0.0, 0.0])
    assume(periapsis(r1, v1) > 5.0)
    rf, vf = propagate(r1, v1, tof)
    assert np.linalg.norm(rf - r2) < 1e-6
    assert np.linalg.norm(vf - v2) < 1e-9


# ----------------------------------------------------------------------------------------------------------
# bad inputs

R1, R2 = [200.0, 0.0, 0.0], [0.0, 150.0, 10.0]


def test_lambert_error_is_value_error():
    assert issubclass(LambertError, ValueError)


@pytest.mark.parametrize("tof", [0.0, -10.0, float("nan"), float("inf")])
def test_bad_tof(tof):
    with pytest.raises(LambertError, match="tof"):
        lambert(R1, R2, tof, GM)


@pytest.mark.parametrize("mu", [0.0, -2.34, float("nan")])
def test_bad_mu(mu):
    with pytest.raises(LambertError, match="mu"):
        lambert(R1, R2, 3600.0, mu)


@pytest.mark.parametrize("bad", [[float("nan"), 0.0, 0.0], [float("inf"), 1.0, 1.0], [1.0, 2.0], "abc", [1, 2, 3j]])
def test_bad_position(bad):
    with pytest.raises(LambertError, match="r2"):
        lambert(R1, bad, 3600.0, GM)


def test_zero_r1():
    with pytest.raises(LambertError, match="r1 must not be the zero vector"):
        lambert([0.0, 0.0, 0.0], R2, 3600.0, GM)


def test_zero_r2():
    with pytest.raises(LambertError, match="r2 must not be the zero vector"):
        lambert(R1, np.zeros(3), 3600.0, GM)


def test_coincident_positions():
    with pytest.raises(LambertError, match="coincide"):
        lambert(R1, R1, 3600.0, GM)


def test_no_solution_for_revs():
    with pytest.raises(LambertError, match="no solution with revs=1"):
        lambert(R1, R2, 3600.0, GM, revs=1)  # 1 h is far below one revolution (~3 h) here


@pytest.mark.parametrize("revs", [-1, 1.5, True])
def test_bad_revs(revs):
    with pytest.raises(LambertError, match="revs"):
        lambert(R1, R2, 3600.0, GM, revs=revs)


def test_zero_normal():
    with pytest.raises(LambertError, match="normal"):
        lambert(R1, R2, 3600.0, GM, normal=[0.0, 0.0, 0.0])


def test_no_convergence_reported():
    with pytest.raises(LambertError, match="did not converge"):
        lambert(R1, R2, 3600.0, GM, maxiter=1)


def test_hop_guess_bad_omega():
    with pytest.raises(LambertError, match="omega must be along z"):
        hop_guess(GM, [1e-4, 0.0, 1e-4], R1, R2, 3600.0)


def test_hop_guess_bad_way():
    with pytest.raises(LambertError, match="way"):
        hop_guess(GM, OMEGA, R1, R2, 3600.0, way="shortest")


def test_hop_guess_point_at_center():
    with pytest.raises(LambertError, match="r0 must differ from center"):
        hop_guess(GM, OMEGA, [1.0, 2.0, 3.0], R2, 3600.0, center=[1.0, 2.0, 3.0])


def test_hop_guess_bad_gm():
    with pytest.raises(LambertError, match="gm"):
        hop_guess(-1.0, OMEGA, R1, R2, 3600.0)


def test_library_does_not_import_reference_packages():
    code = ("import sys, hopopt.lambert as m; m.lambert([200.,0,0],[0,150.,0],3600.,2.34); "
            "bad=[k for k in ('lamberthub','numba','pykep') if k in sys.modules]; assert not bad, bad")
    subprocess.run([sys.executable, "-c", code], check=True)


# ----------------------------------------------------------------------------------------------------------
# extreme but legal flight times (issue 15 class 9: "math domain error" for tof <= 1e-6 s or >= 3e7 s)

MU_SMALL = 0.5  # m^3/s^2, a 100 m body
EXTREME_GEOMETRIES = [(0.0, 100.0, 0.0), (-80.0, 5.0, 0.0), (99.0, 1.0, 0.0)]  # 90 deg, ~176 deg, ~0.6 deg


def kepler_time(r1, v1, r2, v2, mu):
    """Flight time r1 -> r2 on the ellipse of (r1, v1), from Kepler's equation (zero revolutions)."""
    n1, n2 = np.linalg.norm(r1), np.linalg.norm(r2)
    a = 1.0 / (2.0 / n1 - v1 @ v1 / mu)
    assert a > 0
    n = math.sqrt(mu / a**3)

    def mean_anomaly(r, v, rn):
        ecos, esin = 1.0 - rn / a, (r @ v) / math.sqrt(mu * a)
        big_e = math.atan2(esin, ecos)
        return big_e - esin

    dm = (mean_anomaly(r2, v2, n2) - mean_anomaly(r1, v1, n1)) % (2.0 * math.pi)
    return dm / n


@pytest.mark.parametrize("r2", EXTREME_GEOMETRIES)
@pytest.mark.parametrize("tof", [1e-9, 1e-6, 1e-3, 1e5])
def test_extreme_flight_times_arrive(r2, tof):
    r1, r2 = np.array([100.0, 0.0, 0.0]), np.array(r2)
    v1, v2 = lambert(r1, r2, tof, MU_SMALL)
    rf, vf = propagate(r1, v1, tof, mu=MU_SMALL)
    assert np.linalg.norm(rf - r2) < 1e-6  # m
    assert np.allclose(vf, v2, rtol=1e-6, atol=1e-9 * np.linalg.norm(v2))
    if tof <= 1e-3:  # a straight line at speed chord / tof
        assert np.linalg.norm(v1) == pytest.approx(np.linalg.norm(r2 - r1) / tof, rel=1e-6)


@pytest.mark.parametrize("r2", EXTREME_GEOMETRIES)
@pytest.mark.parametrize("tof", [3e7, 1e8, 1e10, 1e12])
def test_very_long_flight_times_satisfy_keplers_equation(r2, tof):
    r1, r2 = np.array([100.0, 0.0, 0.0]), np.array(r2)
    v1, v2 = lambert(r1, r2, tof, MU_SMALL)
    assert kepler_time(r1, v1, r2, v2, MU_SMALL) == pytest.approx(tof, rel=1e-8)
    # same orbit at both ends: energy and angular momentum agree
    e1, e2 = (0.5 * v @ v - MU_SMALL / np.linalg.norm(r) for r, v in ((r1, v1), (r2, v2)))
    assert e2 == pytest.approx(e1, rel=1e-8, abs=1e-14)
    assert np.allclose(np.cross(r1, v1), np.cross(r2, v2), rtol=1e-8, atol=1e-12)


@pytest.mark.parametrize("tof", [1e-300, 1e18, 1e30, 1e300])
@pytest.mark.parametrize("revs", [0, 1])
def test_flight_times_beyond_double_precision_give_a_clear_error(tof, revs):
    with pytest.raises(LambertError, match=r"tof|no solution with revs") as info:
        lambert([100.0, 0.0, 0.0], [0.0, 100.0, 0.0], tof, MU_SMALL, revs=revs)
    assert f"tof={tof!r} s" in str(info.value) and "math domain" not in str(info.value)


@pytest.mark.parametrize("tof", [1e-6, 3e7])
def test_hop_guess_extreme_flight_times(tof):
    r0, rf = np.array([200.0, 0.0, 0.0]), np.array([0.0, 150.0, 10.0])
    v0, vf = hop_guess(GM, OMEGA, r0, rf, tof)
    th = W * tof  # target where the body has carried rf by launch + tof, in the inertial frame of launch
    rf_in = np.array([math.cos(th) * rf[0] - math.sin(th) * rf[1], math.sin(th) * rf[0] + math.cos(th) * rf[1], rf[2]])
    v0_in = v0 + np.cross(OMEGA, r0)  # launch velocity in the inertial frame of launch
    if tof < 1.0:
        r_end, _ = propagate(r0, v0_in, tof)
        assert np.linalg.norm(r_end - rf_in) < 1e-6
    else:  # 3e7 s: an ellipse out to ~38 km; Kepler's equation is the sharper check
        v1, v2 = lambert(r0, rf_in, tof, GM)
        assert np.allclose(v1, v0_in, rtol=1e-9)
        assert kepler_time(r0, v1, rf_in, v2, GM) == pytest.approx(tof, rel=1e-8)
    assert np.all(np.isfinite(vf))


def test_position_of_wrong_shape_is_named():
    with pytest.raises(LambertError, match=r"r0 must have shape \(3,\) \[m\], got shape \(2, 3\).*once per row"):
        hop_guess(GM, OMEGA, np.ones((2, 3)), R2, 3600.0)
    with pytest.raises(LambertError, match=r"r1 must have shape \(3,\) \[m\], got shape \(2, 3\)"):
        lambert(np.ones((2, 3)), R2, 3600.0, GM)
