"""Force.at_time: a force on a clock started at t0 (what settle's later flight chunks fly under)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.interpolate import CubicSpline

from hopopt import bodies
from hopopt.dynamics import forces as F
from hopopt.dynamics import propagate


@pytest.fixture(scope="module")
def body():
    return bodies.sphere(100.0, 2, rotation_period=3 * 3600.0).with_gravity("point_mass")


class _Custom(F.Force):
    """A user subclass with a time-dependent acceleration and nothing else (wrapped by the default at_time)."""

    def acceleration(self, t, r, v):
        return np.array([1e-6 * np.sin(1e-3 * t), 0.0, 2e-7])


def _kinds(body):
    tt = np.linspace(-100.0, 5000.0, 12)
    return [
        F.ConstantAcceleration([1e-6, -2e-6, 3e-7]),
        F.InertialAcceleration.for_body(body, [2e-6, 1e-6, -1e-6], t0=50.0),
        F.SolarRadiationPressure.for_body(body, 0.01, 0.3, [0.2, 1.0, 0.1], shadow=False, t0=-20.0),
        F.PointMass(3.0, [900.0, 200.0, 0.0]),
        F.TabulatedAcceleration(CubicSpline(tt, 1e-6 * np.c_[np.sin(tt / 900), np.cos(tt / 700), tt / 5000])),
        F.CallableForce(lambda t, r, v: 1e-6 * np.array([np.cos(t / 500), r[0] / 100, 0.0])),
        _Custom(),
    ]


def test_at_time_reads_the_force_later(body):
    r, v = np.array([80.0, -30.0, 50.0]), np.array([0.01, 0.0, -0.02])
    for f in _kinds(body):
        g = f.at_time(1234.5)
        for t in (0.0, 17.0, 3000.0):
            np.testing.assert_allclose(g.acceleration(t, r, v), f.acceleration(1234.5 + t, r, v), rtol=1e-12,
                                       atol=1e-22, err_msg=repr(f))
        assert f.at_time(0.0) is f
        # the compiled kinds stay compiled; time-independent forces are themselves
        assert (g.native() is None) == (f.native() is None)
        if isinstance(f, (F.ConstantAcceleration, F.PointMass)):
            assert g is f
        # shifting twice adds up
        np.testing.assert_allclose(f.at_time(1000.0).at_time(234.5).acceleration(5.0, r, v),
                                   g.acceleration(5.0, r, v), rtol=1e-12, atol=1e-22)
    assert F.at_time((), 10.0) == ()
    with pytest.raises(ValueError, match="t0"):
        F.ConstantAcceleration([0, 0, 0]).at_time(float("nan"))


def test_shifted_arc_equals_the_later_part_of_one_arc(body):
    """Propagating from the state at t1 with the forces moved to t1 continues the arc from 0 (compiled and SciPy)."""
    f = F.InertialAcceleration.for_body(body, [5e-6, 0.0, 0.0])
    r0 = np.array([0.0, 0.0, 100.0])
    v0 = np.array([0.01, 0.0, 0.05])
    whole = propagate(body, r0, v0, 2000.0, disturbance=f, rtol=1e-12)
    t1 = 800.0
    y1 = whole.state_at(t1)
    for force in (f, F.CallableForce(f.acceleration)):
        later = propagate(body, y1[:3], y1[3:], 2000.0 - t1, disturbance=force.at_time(t1), rtol=1e-12)
        np.testing.assert_allclose(later.final_state[:3], whole.final_state[:3], atol=1e-6)
        reset = propagate(body, y1[:3], y1[3:], 2000.0 - t1, disturbance=force, rtol=1e-12)
        assert np.linalg.norm(reset.final_state[:3] - whole.final_state[:3]) > 1e-3  # the test can fail
