"""Touchdown under disturbance forces (issue 18): settle / monte_carlo with ``disturbance=``.

* no forces is today's settle bit for bit (and the golden dispersion case stays as recorded: tests/test_golden.py);
* a Dimorphos settle with Didymos overhead differs measurably from the lone body, its first contact and rest
  point checked independently;
* a force that turns with time is read on settle's clock across flight chunks and bounces (a clock reset per
  chunk fails these tests).
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from hopopt import bodies
from hopopt._config import G
from hopopt.dynamics import ImpactSearch, propagate
from hopopt.dynamics.forces import CallableForce, InertialAcceleration, PointMass
from hopopt.touchdown import ContactModel, SlideOptions, first_contact_covariance, monte_carlo, settle

R, RHO = 100.0, 2000.0


def _same(a, b):
    """Two SettleResults with identical numbers (bit for bit)."""
    assert a.status == b.status and a.message == b.message and a.n_contacts == b.n_contacts
    np.testing.assert_array_equal(a.rest_point, b.rest_point)
    assert a.rest_time == b.rest_time and a.path_length == b.path_length
    for ca, cb in zip(a.contacts, b.contacts, strict=True):
        np.testing.assert_array_equal(ca.point, cb.point)
        np.testing.assert_array_equal(ca.v_out, cb.v_out)
        assert ca.time == cb.time and ca.jacobi_in == cb.jacobi_in
    np.testing.assert_array_equal(a.slide_path, b.slide_path)


@pytest.fixture(scope="module")
def spinning_sphere():
    """A 100 m sphere (point-mass field: fast) spinning at half its break-up rate."""
    gm = G * RHO * 4.0 / 3.0 * np.pi * R**3
    period = 2.0 * np.pi / (0.5 * np.sqrt(gm / R**3))
    return bodies.sphere(R, 3, density=RHO, rotation_period=period).with_gravity("point_mass")


def test_no_forces_is_todays_settle_bit_for_bit(spinning_sphere):
    b = spinning_sphere
    r0 = b.closest_point(np.array([80.0, 40.0, 50.0]))[0]
    v0 = 0.03 * r0 / np.linalg.norm(r0) + 0.01 * np.cross(b.omega, r0) / np.linalg.norm(np.cross(b.omega, r0))
    c = ContactModel(e_n=0.4, mu=0.5)
    ref = settle(b, r0, v0, contact=c)
    assert ref.success and ref.n_contacts >= 2
    for none in (None, [], ()):
        _same(ref, settle(b, r0, v0, contact=c, disturbance=none))
    mc = dict(contact=c, speed_sigma=0.05, angle_sigma=0.05, n_samples=4, seed=3)
    a, z = monte_carlo(b, r0, v0, **mc), monte_carlo(b, r0, v0, disturbance=[], **mc)
    np.testing.assert_array_equal(a.rest_points, z.rest_points)
    np.testing.assert_array_equal(a.first_points, z.first_points)


def test_slide_options_and_their_old_spelling(spinning_sphere):
    b = spinning_sphere
    r0 = b.closest_point(np.array([0.0, 0.0, 120.0]))[0]
    v0 = np.array([0.02, 0.0, -0.01])
    new = settle(b, r0, v0, slide=SlideOptions(step=0.2, max_steps=500))
    with pytest.warns(DeprecationWarning, match=r"slide=SlideOptions\(step=...\)"):
        old = settle(b, r0, v0, slide_step=0.2, max_slide_steps=500)
    _same(new, old)
    with pytest.raises(ValueError, match="SlideOptions.step"):
        SlideOptions(step=0.0)
    with pytest.raises(ValueError, match="slide must be"):
        settle(b, r0, v0, slide="yes")
    with pytest.raises(TypeError, match="slide_stp"):
        settle(b, r0, v0, slide_stp=0.1)
    with pytest.raises(ValueError, match="disturbance"):
        settle(b, r0, v0, disturbance="srp")
    with pytest.raises(ValueError, match=r"monte_carlo\(\.\.\., disturbance=\.\.\.\)"):
        monte_carlo(b, r0, v0, n_samples=2, seed=0, settle_options={"disturbance": []})
    with pytest.raises(ValueError, match="for_body"):  # the force is checked against the body
        settle(b, r0, v0, disturbance=InertialAcceleration([1e-6, 0, 0], spin_rate=0.0))


def _turning(body, a=3e-6):
    """A push fixed in inertial space (so turning at -w in the body frame), 5 % of surface gravity."""
    return InertialAcceleration.for_body(body, [a, 0.0, 0.0], t0=1234.5)


def _rhs(body, force):
    """Rotating-frame EOM with ``force`` read at the absolute time ``t`` (SciPy, written here)."""
    w = body.spin_rate

    def f(t, y):
        g = body.acceleration(y[:3]) + force.acceleration(t, y[:3], y[3:])
        return [y[3], y[4], y[5], g[0] + 2 * w * y[4] + w * w * y[0], g[1] - 2 * w * y[3] + w * w * y[1], g[2]]
    return f


def test_turning_force_is_continuous_across_flight_chunks(spinning_sphere):
    """A high launch whose flight outlasts settle's first chunk (two chunks before the first contact): the
    contact equals one continuous propagation's; with the clock reset per chunk it would be metres off."""
    b = spinning_sphere
    f = _turning(b)
    r0 = b.closest_point(np.array([100.0, 0.0, 0.0]))[0]
    v0 = 0.07 * r0 / np.linalg.norm(r0)  # 2/3 of sqrt(2U), straight up from the equator
    res = settle(b, r0, v0, disturbance=f, max_contacts=1)
    t_contact = res.first_contact.time
    chunks = [a for a in res.arcs if a[0] < t_contact]
    assert len(chunks) >= 2, "the flight must span several chunks for this test to mean anything"
    one = propagate(b, r0, v0, 2 * t_contact, disturbance=f, stop_at_impact=ImpactSearch(spacing=0.5))
    assert one.impact_time == pytest.approx(t_contact, rel=1e-7)
    np.testing.assert_allclose(res.first_contact.point, one.impact_point, atol=1e-4)
    # a clock reset per chunk (each chunk seeing f at its own t = 0) lands elsewhere: the test can fail
    s, r, v, t_off = None, r0, v0, 0.0
    for t_start, _ in chunks[1:]:
        dt = t_start - t_off
        s = propagate(b, r, v, dt, disturbance=f)
        r, v, t_off = s.final_state[:3], s.final_state[3:], t_start
    tail = propagate(b, r, v, 2 * (t_contact - t_off), disturbance=f, stop_at_impact=ImpactSearch(spacing=0.5))
    assert np.linalg.norm(tail.impact_point - one.impact_point) > 1.0


def test_turning_force_follows_the_clock_through_bounces(spinning_sphere):
    """Every arc of a bounce sequence under a turning force (and a later start time ``t``) ends where an
    independent SciPy propagation from its start, with the force at absolute time, puts it."""
    b = spinning_sphere
    f = _turning(b)
    r0 = b.closest_point(np.array([60.0, 60.0, 50.0]))[0]
    up = r0 / np.linalg.norm(r0)
    t_start = 5000.0
    res = settle(b, r0, 0.04 * up, t_start, contact=ContactModel(e_n=0.6, mu=0.3), disturbance=f, max_contacts=3)
    assert res.n_contacts == 3 and len(res.arcs) >= 3
    rhs = _rhs(b, f)
    for t0_arc, tr in res.arcs[1:]:
        assert t0_arc > t_start
        y0, t1 = tr.states[0], float(tr.t[-1])
        sol = solve_ivp(rhs, (t0_arc, t0_arc + t1), y0, method="DOP853", rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(tr.states[-1, :3], sol.y[:3, -1], atol=1e-5)
        wrong = solve_ivp(rhs, (0.0, t1), y0, method="DOP853", rtol=1e-12, atol=1e-12)  # clock at 0
        assert np.linalg.norm(wrong.y[:3, -1] - tr.states[-1, :3]) > 1e-2


def test_monte_carlo_flies_every_sample_under_the_forces(spinning_sphere):
    """The nominal and each sample of monte_carlo(disturbance=...) are settle(disturbance=...) of their launch, in
    this process and in a process pool alike."""
    from concurrent.futures import ProcessPoolExecutor

    b = spinning_sphere
    f = _turning(b)
    r0 = b.closest_point(np.array([60.0, 60.0, 50.0]))[0]
    v0 = 0.03 * r0 / np.linalg.norm(r0)
    c = ContactModel(e_n=0.5, mu=0.5)
    mc = dict(contact=c, speed_sigma=0.05, angle_sigma=0.05, n_samples=3, seed=5, disturbance=f)
    res = monte_carlo(b, r0, v0, **mc)
    _same(res.nominal, settle(b, r0, v0, contact=c, disturbance=f))
    one = settle(b, r0, res.launch_velocities[1], contact=c, disturbance=f)
    np.testing.assert_array_equal(res.rest_points[1], one.rest_point)
    without = monte_carlo(b, r0, v0, **{**mc, "disturbance": None})
    assert np.linalg.norm(without.rest_points - res.rest_points, axis=1).min() > 0.1
    with ProcessPoolExecutor(2) as ex:
        pooled = monte_carlo(b, r0, v0, executor=ex, **mc)
    np.testing.assert_array_equal(pooled.rest_points, res.rest_points)


def test_callable_force_is_shifted_too(spinning_sphere):
    """A force without a compiled kind (a callable, SciPy path) is read on the same clock."""
    b = spinning_sphere
    f = _turning(b)
    g = CallableForce(lambda t, r, v: f.acceleration(t, r, v))
    r0 = b.closest_point(np.array([60.0, 60.0, 50.0]))[0]
    kw = dict(contact=ContactModel(e_n=0.6, mu=0.3), max_contacts=2)
    a = settle(b, r0, 0.04 * r0 / np.linalg.norm(r0), 700.0, disturbance=f, **kw)
    c = settle(b, r0, 0.04 * r0 / np.linalg.norm(r0), 700.0, disturbance=g, **kw)
    for ca, cc in zip(a.contacts, c.contacts, strict=True):
        np.testing.assert_allclose(ca.point, cc.point, atol=1e-5)


@pytest.fixture(scope="module")
def didymos():
    try:
        return bodies.didymos_system(primary="point_mass", secondary_gravity="exact")
    except FileNotFoundError as exc:
        pytest.skip(f"Didymos/Dimorphos shape models absent (set HOPOPT_DATA): {exc}")


def test_dimorphos_settle_under_didymos(didymos):
    """A hop solved under Didymos, settled under Didymos: first contact at the hop's target (checked by an
    independent propagation), a rest point where static friction holds under gravity + centrifugal + Didymos's
    tidal pull; settled without Didymos it lands and rests measurably elsewhere."""
    from hopopt import solve_hop

    s = didymos
    b = s.secondary
    (pm,) = s.forces
    assert isinstance(pm, PointMass)
    r0 = b.closest_point(np.array([0.0, 200.0, 0.0]))[0]
    rf = b.closest_point(np.array([-150.0, 150.0, 40.0]))[0]
    hop = solve_hop(b, r0, rf, 1800.0, disturbance=s.forces)
    assert hop.success
    c = ContactModel(e_n=0.3, mu=0.6)
    with_d = hop.settle(c, disturbance=s.forces)
    alone = hop.settle(c)
    assert with_d.success and alone.success, (with_d.message, alone.message)
    fc = with_d.first_contact
    assert np.linalg.norm(fc.point - hop.rf) < 0.01
    sol = solve_ivp(_rhs(b, pm), (0.0, fc.time), np.r_[r0, hop.v0], method="DOP853", rtol=1e-11, atol=1e-12)
    assert np.linalg.norm(sol.y[:3, -1] - fc.point) < 0.01
    # the rest point: on the surface, and static friction holds under the effective gravity with Didymos
    p = with_d.rest_point
    assert abs(float(b.signed_height(p))) < 1e-6
    n = c.normal(b, p, with_d.rest_facet)
    w2 = b.spin_rate**2
    g = b.acceleration(p) + w2 * np.array([p[0], p[1], 0.0]) + pm.acceleration(0.0, p, np.zeros(3))
    gn = -float(g @ n)
    assert gn > 0 and np.linalg.norm(g + gn * n) <= c.mu * gn
    # measurably different without Didymos: the first contact misses the target, the rover rests elsewhere
    assert np.linalg.norm(alone.first_contact.point - hop.rf) > 0.2
    assert np.linalg.norm(alone.rest_point - with_d.rest_point) > 1.0
    # plan_rest_points settles a plan's hops under the same forces
    from hopopt.touchdown import plan_rest_points

    (pred,) = plan_rest_points([hop], b, c, disturbance=s.forces)
    np.testing.assert_array_equal(pred.rest_point, with_d.rest_point)
    # the first-contact ellipse flies the nominal arc under the same forces
    lc = first_contact_covariance(b, r0, hop.v0, speed_sigma=0.01, disturbance=s.forces)
    assert lc.success and np.linalg.norm(lc.impact_point - fc.point) < 1e-6
