"""Disturbance forces: the ``d(t, r, v)`` of the equations of motion (:mod:`hopopt.dynamics.eom`).

A :class:`Force` is an acceleration [m/s^2] in the rotating body frame, added to gravity and the
frame terms. Each force gives

* :meth:`Force.acceleration` (NumPy, one point (3,) or a batch (n, 3)), used by the SciPy path
  of :func:`hopopt.dynamics.propagate`;
* :meth:`Force.casadi` (a CasADi expression, columns (3, 1) or (3, n)), for the transcriptions
  of :mod:`hopopt.planning`;
* optionally :meth:`Force.jacobian` (d d/dr, d d/dv) for the variational equations (STM);
* optionally :meth:`Force.potential` (conservative, time-independent forces: Jacobi integrals);
* optionally :meth:`Force.native`, a :class:`NativeForce` descriptor of one of the kinds the
  compiled DOP853 (``hopopt/_dop853.c``, ``force_eval``) evaluates in C, so an arc with only such
  forces runs without Python per step. A force without one runs on SciPy's ``solve_ivp``.

Built-in kinds (each has a C twin, checked against this module to round-off with and without the
STM in ``tests/test_eom.py``):

=========================== ================================================================
:class:`ConstantAcceleration` constant in the body frame (e.g. thrust held in body axes)
:class:`InertialAcceleration` constant in inertial space, so turning at -w in the body frame
                              (solar radiation pressure on a cannonball, without shadow)
:class:`PointMass`            a point mass at a fixed body-frame position with the indirect
                              term (a synchronous binary's primary seen from the secondary)
:class:`TabulatedAcceleration` a piecewise cubic in time (a ``scipy`` ``PPoly`` /
                              ``CubicSpline``: tabulated thrust, field corrections)
:class:`CallableForce`        any ``f(t, r, v) -> (3,)`` (SciPy path only)
=========================== ================================================================

Adding a force
--------------
Subclass :class:`Force` in **this module** (or in your own module: a subclass anywhere works)
and implement :meth:`~Force.acceleration` (and :meth:`~Force.casadi`, :meth:`~Force.jacobian`
where they apply). That is all the SciPy path and the CasADi users need. A force built from the
kinds above (e.g. SRP = :class:`InertialAcceleration` scaled by the area-to-mass ratio) returns
their :meth:`~Force.native` descriptor and runs compiled too; a new compiled kind needs its
formula in ``force_eval`` of ``_dop853.c`` and its number in :data:`NATIVE_KINDS`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["Force", "NativeForce", "ConstantAcceleration", "InertialAcceleration", "PointMass",
           "TabulatedAcceleration", "CallableForce", "NATIVE_KINDS", "as_forces", "at_time", "with_correction", "total",
           "total_jacobian", "total_potential", "native_descriptors"]

#: the kinds ``force_eval`` in ``_dop853.c`` evaluates: name -> number (keep both in step)
NATIVE_KINDS = {"constant": 1, "inertial": 2, "point_mass": 3, "table": 4}
#: parameters per native force (``hopopt_force_t.p`` in ``_dop853.c``)
NATIVE_PARAMS = 8


@dataclass(frozen=True)
class NativeForce:
    """What the compiled integrator needs to evaluate a force in C.

    Attributes
    ----------
    kind : int
        A value of :data:`NATIVE_KINDS`.
    params : (8,) float
        Kind-specific parameters (see ``force_eval`` in ``_dop853.c``).
    knots, coefficients : ndarray or None
        ``kind == "table"``: knots (nk,) [s] and C-ordered coefficients (4, nk - 1, 3).
    """

    kind: int
    params: tuple
    knots: np.ndarray | None = None
    coefficients: np.ndarray | None = None


def _vec3(x, name: str) -> np.ndarray:
    from .._validate import as_points

    (a,), _ = as_points(x, name)
    return a.copy()


def _finite(x, name: str, unit: str) -> float:
    try:
        f = float(x)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a finite number [{unit}], got {x!r}") from None
    if not np.isfinite(f):
        raise ValueError(f"{name} must be a finite number [{unit}], got {x!r}")
    return f


def _cas_rows(r):
    """(3, n) CasADi columns -> x, y, z rows."""
    return r[0, :], r[1, :], r[2, :]


class Force:
    """A disturbance acceleration d(t, r, v) [m/s^2] in the rotating body frame.

    Subclasses implement :meth:`acceleration`; the rest is optional. A force is also a callable
    ``force(t, r, v)`` (the form :func:`hopopt.dynamics.propagate` has always accepted).
    """

    #: short name for reports
    name = "force"

    def acceleration(self, t: float, r: np.ndarray, v: np.ndarray) -> np.ndarray:
        """d at time ``t`` [s], position ``r`` (3,) or (n, 3) [m], velocity ``v`` like ``r`` [m/s].

        Returns (3,) or (n, 3) float [m/s^2].
        """
        raise NotImplementedError

    def casadi(self, t, r, v):
        """The same acceleration as a CasADi expression: ``r``, ``v`` columns (3, 1) or (3, n), ``t`` scalar.

        Raises
        ------
        NotImplementedError
            When the force has no symbolic form (then CasADi users cannot include it).
        """
        raise NotImplementedError(f"{type(self).__name__} has no CasADi form")

    def jacobian(self, t: float, r: np.ndarray, v: np.ndarray):
        """(d d/dr (3, 3) [1/s^2], d d/dv (3, 3) [1/s] or None) at one point, or None when d is state-independent.

        The default (None) treats the force as independent of r and v in the STM.
        """
        return None

    def potential(self, t: float, r: np.ndarray):
        """A potential V with d = grad V [m^2/s^2] at ``r`` (3,) or (n, 3), or None (not conservative)."""
        return None

    def native(self) -> NativeForce | None:
        """The compiled integrator's descriptor, or None (the arc then runs on SciPy)."""
        return None

    def check(self, body) -> None:
        """Raise ``ValueError`` when this force cannot act on ``body`` (e.g. a frame rate that differs)."""

    def at_time(self, t0: float) -> Force:
        """The same force on a clock started at ``t0`` [s]: ``f.at_time(t0)(t, r, v) == f(t0 + t, r, v)``.

        For an arc that starts at ``t0`` on the force's clock (the second flight of a bounce sequence, a later
        hop): :func:`hopopt.dynamics.propagate` always starts its arcs at t = 0. Time-independent forces return
        themselves; the built-in time-dependent kinds return a shifted copy that keeps their compiled form; any
        other subclass is wrapped (its shifted ``acceleration``, ``casadi``, ``jacobian``, ``potential``; SciPy
        path). Override it in a subclass whose ``acceleration`` does not depend on ``t``.
        """
        t0 = _finite(t0, "t0", "s")
        return self if t0 == 0.0 else _Shifted(self, t0)

    def __call__(self, t, r, v):
        return self.acceleration(t, r, v)


class _Shifted(Force):
    """``force`` read on a clock started at ``dt`` (see :meth:`Force.at_time`)."""

    def __init__(self, force: Force, dt: float):
        self.force, self.dt = force, float(dt)
        self.name = force.name

    def acceleration(self, t, r, v):
        return self.force.acceleration(t + self.dt, r, v)

    def casadi(self, t, r, v):
        return self.force.casadi(t + self.dt, r, v)

    def jacobian(self, t, r, v):
        return self.force.jacobian(t + self.dt, r, v)

    def potential(self, t, r):
        return self.force.potential(t + self.dt, r)

    def check(self, body):
        self.force.check(body)

    def at_time(self, t0):
        t0 = _finite(t0, "t0", "s")
        return self if t0 == 0.0 else _Shifted(self.force, self.dt + t0)

    def __repr__(self):
        return f"{self.force!r}.at_time({self.dt!r})"


def _with(force: Force, **attrs) -> Force:
    """A shallow copy of ``force`` with ``attrs`` set."""
    import copy

    out = copy.copy(force)
    for k, v in attrs.items():
        setattr(out, k, v)
    return out


class ConstantAcceleration(Force):
    """d = a, constant in the body frame.

    Parameters
    ----------
    a : (3,) float [m/s^2]
    """

    name = "constant"

    def __init__(self, a):
        self.a = _vec3(a, "a")

    def acceleration(self, t, r, v):
        r = np.asarray(r)
        return self.a if r.ndim == 1 else np.broadcast_to(self.a, r.shape).copy()

    def casadi(self, t, r, v):
        import casadi as ca
        return ca.repmat(ca.DM(self.a), 1, r.shape[1])

    def potential(self, t, r):
        return np.asarray(r, float) @ self.a

    def native(self):
        return NativeForce(NATIVE_KINDS["constant"], (*self.a, 0.0, 0.0, 0.0, 0.0, 0.0))

    def at_time(self, t0):
        _finite(t0, "t0", "s")
        return self  # independent of t

    def __repr__(self):
        return f"ConstantAcceleration({self.a.tolist()})"


class InertialAcceleration(Force):
    """An acceleration fixed in inertial space: in the body frame it turns at -w about +z.

    d(t) = Rz(-w (t + t0)) a, i.e. ``d_x = c a_x + s a_y``, ``d_y = -s a_x + c a_y``, ``d_z = a_z``
    with ``c, s = cos, sin(w (t + t0))``. The solar radiation pressure on a cannonball (no shadow)
    is ``a = -(1 + reflectivity) P_sun (area / mass) s_hat`` with ``s_hat`` the Sun direction.

    Parameters
    ----------
    a : (3,) float [m/s^2]
        The acceleration in the inertial frame that coincides with the body frame at the epoch
        (``t = -t0``; hopopt's Lambert frame at ``t0 = 0``).
    spin_rate : float [rad/s]
        The frame's spin (``body.spin_rate``); :meth:`check` refuses a body spinning otherwise.
    t0 : float [s]
        Time of the arc's t = 0 after the epoch (a later hop sees ``a`` turned further).
    """

    name = "inertial"

    def __init__(self, a, spin_rate: float, t0: float = 0.0):
        self.a = _vec3(a, "a")
        self.spin_rate = _finite(spin_rate, "spin_rate", "rad/s")
        self.t0 = _finite(t0, "t0", "s")

    @classmethod
    def for_body(cls, body, a, t0: float = 0.0) -> InertialAcceleration:
        """The force for ``body``'s frame (its ``spin_rate``)."""
        return cls(a, body.spin_rate, t0)

    def _cs(self, t):
        ph = self.spin_rate * (np.asarray(t, float) + self.t0)
        return np.cos(ph), np.sin(ph)

    def acceleration(self, t, r, v):
        c, s = self._cs(t)
        ax, ay, az = self.a
        d = np.array([c * ax + s * ay, -s * ax + c * ay, az])
        r = np.asarray(r)
        return d if r.ndim == 1 else np.broadcast_to(d, r.shape).copy()

    def casadi(self, t, r, v):
        import casadi as ca
        ph = self.spin_rate * (t + self.t0)
        c, s = ca.cos(ph), ca.sin(ph)
        ax, ay, az = (float(x) for x in self.a)
        return ca.repmat(ca.vertcat(c * ax + s * ay, -s * ax + c * ay, az), 1, r.shape[1])

    def native(self):
        return NativeForce(NATIVE_KINDS["inertial"], (*self.a, self.spin_rate, self.t0, 0.0, 0.0, 0.0))

    def at_time(self, t0):
        """A copy turned further by ``t0`` [s] (``t0`` added to its own; compiled like this one)."""
        t0 = _finite(t0, "t0", "s")
        return self if t0 == 0.0 else _with(self, t0=self.t0 + t0)

    def check(self, body):
        w = float(body.spin_rate)
        if abs(self.spin_rate - w) > 1e-12 * max(abs(w), 1e-300):
            raise ValueError(f"InertialAcceleration was made for a frame spinning at {self.spin_rate!r} rad/s but "
                             f"the body {body.name!r} spins at {w!r} rad/s: build it with "
                             "InertialAcceleration.for_body(body, a)")

    def __repr__(self):
        return f"InertialAcceleration({self.a.tolist()}, spin_rate={self.spin_rate!r}, t0={self.t0!r})"


class PointMass(Force):
    """A point mass GM at a fixed body-frame position p, seen from a frame centred on the body.

    d(r) = -GM (r - p) / |r - p|^3 - GM p / |p|^3.

    The second (indirect) term is the point mass's pull on the body's centre of mass, which the
    frame's origin follows: d(0) = 0. For a synchronous binary (the secondary as the body, its
    rotation period = the mutual orbit's) this with the frame's spin gives the circular restricted
    three-body problem about the secondary. ``indirect=False`` drops it (a point mass fixed
    relative to an inertial-origin body frame).

    Parameters
    ----------
    gm : float [m^3/s^2]
    position : (3,) float [m]
        Body-frame position p, non-zero when ``indirect``.
    indirect : bool
    """

    name = "point_mass"

    def __init__(self, gm: float, position, indirect: bool = True):
        self.gm = _finite(gm, "gm", "m^3/s^2")
        self.position = _vec3(position, "position")
        self.indirect = bool(indirect)
        p2 = float(self.position @ self.position)
        if self.indirect and not p2 > 0:
            raise ValueError("position must be non-zero for the indirect term (the point mass cannot sit at the "
                             "body's centre); pass indirect=False for a fixed field source")
        #: the indirect term -GM p / |p|^3 (3,) [m/s^2], computed once (C and NumPy use the same value)
        self.offset = -self.gm * self.position / (p2 * np.sqrt(p2)) if self.indirect else np.zeros(3)

    def acceleration(self, t, r, v):
        rho = np.asarray(r, float) - self.position
        r2 = np.einsum("...i,...i->...", rho, rho)
        i3 = 1.0 / (r2 * np.sqrt(r2))
        return -self.gm * rho * i3[..., None] + self.offset

    def casadi(self, t, r, v):
        import casadi as ca
        rho = r - ca.repmat(ca.DM(self.position), 1, r.shape[1])
        r2 = ca.sum1(rho * rho)
        i3 = 1.0 / (r2 * ca.sqrt(r2))
        return -self.gm * rho * ca.repmat(i3, 3, 1) + ca.repmat(ca.DM(self.offset), 1, r.shape[1])

    def jacobian(self, t, r, v):
        rho = np.asarray(r, float) - self.position
        r2 = float(rho @ rho)
        i3 = 1.0 / (r2 * np.sqrt(r2))
        i5 = i3 / r2
        return self.gm * (3.0 * np.outer(rho, rho) * i5 - np.eye(3) * i3), None

    def potential(self, t, r):
        rho = np.asarray(r, float) - self.position
        return self.gm / np.sqrt(np.einsum("...i,...i->...", rho, rho)) + np.asarray(r, float) @ self.offset

    def native(self):
        return NativeForce(NATIVE_KINDS["point_mass"], (self.gm, *self.position, *self.offset, 0.0))

    def at_time(self, t0):
        _finite(t0, "t0", "s")
        return self  # independent of t

    def __repr__(self):
        return f"PointMass(gm={self.gm!r}, position={self.position.tolist()}, indirect={self.indirect})"


class TabulatedAcceleration(Force):
    """d(t), a piecewise cubic in time: a ``scipy.interpolate.PPoly`` (e.g. ``CubicSpline``) of (3,) values.

    Cubic or lower order; extrapolated with its end pieces like SciPy's.
    """

    name = "table"

    def __init__(self, pp):
        c = np.asarray(pp.c, dtype=float)
        x = np.asarray(pp.x, dtype=float)
        if c.ndim != 3 or c.shape[2] != 3 or c.shape[0] > 4 or c.shape[1] != len(x) - 1:
            raise ValueError(f"disturbance: a PPoly of (3,) values, order <= 3 is needed, got coefficients "
                             f"of shape {c.shape}")
        if c.shape[0] < 4:
            c = np.concatenate([np.zeros((4 - c.shape[0], *c.shape[1:])), c])
        if not (np.isfinite(c).all() and np.isfinite(x).all()):
            raise ValueError("disturbance: the PPoly holds non-finite knots or coefficients")
        self.x, self.c = np.ascontiguousarray(x), np.ascontiguousarray(c)

    def __call__(self, t, r=None, v=None):
        """d(t) (3,) [m/s^2] (also callable as d(t) alone, like the PPoly)."""
        i = int(np.clip(np.searchsorted(self.x, t, side="right") - 1, 0, len(self.x) - 2))
        s = t - self.x[i]
        return ((self.c[0, i] * s + self.c[1, i]) * s + self.c[2, i]) * s + self.c[3, i]

    def acceleration(self, t, r, v):
        d = self(t)
        r = np.asarray(r)
        return d if r.ndim == 1 else np.broadcast_to(d, r.shape).copy()

    def native(self):
        return NativeForce(NATIVE_KINDS["table"], (0.0,) * NATIVE_PARAMS, self.x, self.c)

    def at_time(self, t0):
        """A copy with its knots moved back by ``t0`` [s] (the pieces are local in ``t - x_i``: same values)."""
        t0 = _finite(t0, "t0", "s")
        return self if t0 == 0.0 else _with(self, x=np.ascontiguousarray(self.x - t0))


class CallableForce(Force):
    """Any ``fn(t, r, v) -> (3,)`` [m/s^2] at one point; runs on SciPy's ``solve_ivp`` only.

    Parameters
    ----------
    fn : callable
    jacobian : callable (t, r, v) -> (dr (3, 3), dv (3, 3) or None), optional
        Without it the STM treats the force as independent of the state (as hopopt always has).
    """

    name = "callable"

    def __init__(self, fn, jacobian=None):
        if not callable(fn):
            raise ValueError(f"fn must be callable (t, r, v) -> (3,) [m/s^2], got {fn!r}")
        self.fn, self._jac = fn, jacobian

    def acceleration(self, t, r, v):
        return self.fn(t, r, v)

    def jacobian(self, t, r, v):
        return None if self._jac is None else self._jac(t, r, v)

    def at_time(self, t0):
        t0 = _finite(t0, "t0", "s")
        return self if t0 == 0.0 else _Shifted(self, t0)


def is_piecewise_cubic(disturbance) -> bool:
    """Whether ``disturbance`` is a tabulated d(t) (``scipy.interpolate.PPoly`` or :class:`TabulatedAcceleration`)."""
    return disturbance is not None and hasattr(disturbance, "c") and hasattr(disturbance, "x")


def _one(d) -> Force:
    if isinstance(d, Force):
        return d
    if is_piecewise_cubic(d):
        return TabulatedAcceleration(d)
    if callable(d):
        return CallableForce(d)
    from .._validate import as_points

    (a,), _ = as_points(d, "disturbance")
    return ConstantAcceleration(a)


def as_forces(disturbance) -> tuple[Force, ...]:
    """The forces of a ``disturbance=`` argument: None, a :class:`Force`, a sequence of them, a callable
    ``(t, r, v) -> (3,)``, a constant (3,) [m/s^2] or a ``PPoly`` d(t).

    Raises
    ------
    ValueError
        Naming ``disturbance`` for anything else (a non-finite vector, a string, ...).
    """
    if disturbance is None:
        return ()
    if isinstance(disturbance, (list, tuple)) and all(isinstance(d, Force) for d in disturbance):
        return tuple(disturbance)  # () or [] too: no forces
    return (_one(disturbance),)


def with_correction(pp, disturbance) -> tuple[Force, ...]:
    """The forces of ``disturbance`` (as :func:`as_forces` takes it) plus a tabulated correction ``pp`` (a PPoly
    d(t), e.g. the exact-minus-fast field along an arc), the correction first.

    A constant (3,) disturbance is folded into the table's constant term (one table; as hopopt always has).
    """
    fs = as_forces(disturbance)
    if len(fs) == 1 and isinstance(fs[0], ConstantAcceleration) and not isinstance(disturbance, Force):
        pp.c[-1] += fs[0].a
        return (TabulatedAcceleration(pp),)
    return (TabulatedAcceleration(pp), *fs)


def at_time(forces, t0: float) -> tuple[Force, ...]:
    """Each of ``forces`` (a sequence of :class:`Force`) on a clock started at ``t0`` [s] (:meth:`Force.at_time`)."""
    return tuple(f.at_time(t0) for f in forces)


def total(forces, t, r, v) -> np.ndarray | None:
    """Sum of the forces' accelerations (3,) or (n, 3) [m/s^2] in their order, or None without forces."""
    d = None
    for f in forces:
        a = f.acceleration(t, r, v)
        d = np.array(a, dtype=float) if d is None else d + a
    return d


def total_jacobian(forces, t, r, v):
    """(sum of d d/dr or None, sum of d d/dv or None) at one point."""
    dr = dv = None
    for f in forces:
        j = f.jacobian(t, r, v)
        if j is None:
            continue
        jr, jv = j
        if jr is not None:
            dr = np.array(jr, float) if dr is None else dr + jr
        if jv is not None:
            dv = np.array(jv, float) if dv is None else dv + jv
    return dr, dv


def total_potential(forces, t, r):
    """Sum of the forces' potentials at ``r``, or None when one of them has none."""
    s = 0.0
    for f in forces:
        p = f.potential(t, r)
        if p is None:
            return None
        s = s + p
    return s


def native_descriptors(forces) -> list[NativeForce] | None:
    """Every force's :class:`NativeForce`, or None when one has none (the arc runs on SciPy)."""
    out = []
    for f in forces:
        n = f.native()
        if n is None:
            return None
        out.append(n)
    return out


# ---------------------------------------------------------------------------------------------------------------
# Issue 18 (helper "catalogue"): solar radiation pressure with shadowing, and an extended binary primary.
# Kept in separate classes below the physics helper's kinds; they reuse InertialAcceleration's native kind.
# ---------------------------------------------------------------------------------------------------------------
#: solar radiation pressure at 1 au [N/m^2]: total solar irradiance 1361 W/m^2 (Kopp & Lean 2011) / c
SOLAR_PRESSURE_1AU = 1361.0 / 299_792_458.0


def _unit(x, name: str) -> np.ndarray:
    a = _vec3(x, name)
    n = float(np.linalg.norm(a))
    if not n > 0:
        raise ValueError(f"{name} must be a non-zero direction (3,), got {x!r}")
    return a / n


def _rz(theta):
    c, s = np.cos(theta), np.sin(theta)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


class SolarRadiationPressure(InertialAcceleration):
    """Cannonball solar radiation pressure, the Sun fixed in inertial space (so turning at -w in the body frame).

    ``d = -(1 + reflectivity) P_sun(d_au) (area / mass) s_hat(t)`` with ``s_hat`` the unit vector to the Sun,
    ``P_sun = 1361 W/m^2 / c / d_au^2`` (4.54e-6 N/m^2 at 1 au). With ``shadow`` a body, points whose ray to the
    Sun meets the body's mesh get none (a ray cast per evaluation: the arc then runs on SciPy).

    Parameters
    ----------
    area_to_mass : float [m^2/kg]
        Cross-section over mass (a 1 kg rover of 0.01 m^2: 0.01).
    reflectivity : float
        0 (absorbs) .. 1 (reflects all back): the radiation-pressure coefficient is ``1 + reflectivity``.
    sun_direction : (3,) float
        Direction to the Sun in the inertial frame that coincides with the body frame at the epoch.
    spin_rate : float [rad/s]
        The frame's spin (``body.spin_rate``; :meth:`for_body` takes it from the body).
    distance_au : float [au]
        Heliocentric distance (Ryugu at arrival: ~0.99 au).
    shadow : Body, optional
        Body whose mesh casts the shadow (normally the body of the frame).
    t0 : float [s]
        Time of the arc's t = 0 after the epoch.
    """

    name = "srp"

    def __init__(self, area_to_mass: float, reflectivity: float, sun_direction, spin_rate: float, *,
                 distance_au: float = 1.0, shadow=None, t0: float = 0.0):
        self.area_to_mass = _finite(area_to_mass, "area_to_mass", "m^2/kg")
        if not self.area_to_mass >= 0:
            raise ValueError(f"area_to_mass must be >= 0 [m^2/kg], got {area_to_mass!r}")
        self.reflectivity = _finite(reflectivity, "reflectivity", "-")
        if not 0.0 <= self.reflectivity <= 1.0:
            raise ValueError(f"reflectivity must be in [0, 1] (radiation-pressure coefficient 1 + reflectivity), "
                             f"got {reflectivity!r}")
        self.distance_au = _finite(distance_au, "distance_au", "au")
        if not self.distance_au > 0:
            raise ValueError(f"distance_au must be > 0 [au], got {distance_au!r}")
        self.sun_direction = _unit(sun_direction, "sun_direction")
        #: magnitude |d| [m/s^2] in sunlight
        self.magnitude = ((1.0 + self.reflectivity) * SOLAR_PRESSURE_1AU / self.distance_au**2
                          * self.area_to_mass)
        super().__init__(-self.magnitude * self.sun_direction, spin_rate, t0)
        self.shadow = shadow

    @classmethod
    def for_body(cls, body, area_to_mass: float, reflectivity: float = 0.0, sun_direction=(1.0, 0.0, 0.0), *,
                 distance_au: float = 1.0, shadow: bool = True, t0: float = 0.0) -> SolarRadiationPressure:
        """SRP in ``body``'s frame (its spin), shadowed by ``body`` unless ``shadow=False``."""
        return cls(area_to_mass, reflectivity, sun_direction, body.spin_rate, distance_au=distance_au,
                   shadow=body if shadow else None, t0=t0)

    def sun_direction_at(self, t) -> np.ndarray:
        """Unit vector to the Sun (3,) in the body frame at time ``t`` [s]."""
        c, s = self._cs(t)
        x, y, z = self.sun_direction
        return np.array([c * x + s * y, -s * x + c * y, z])

    def in_shadow(self, t, r) -> np.ndarray | bool:
        """Whether the ray from ``r`` (3,) or (n, 3) [m] to the Sun meets the shadowing body (False without one)."""
        r = np.asarray(r, dtype=float)
        pts = np.atleast_2d(r)
        if self.shadow is None:
            hit = np.zeros(len(pts), dtype=bool)
        else:
            s = self.sun_direction_at(t)
            mesh = self.shadow.mesh
            # start a hair off the point towards the Sun: a point on a sunlit facet does not shadow itself
            orig = pts + 1e-7 * float(mesh.scale) * s
            hit = np.asarray(mesh.ray.intersects_any(orig, np.broadcast_to(s, pts.shape)), dtype=bool)
        return bool(hit[0]) if r.ndim == 1 else hit

    def acceleration(self, t, r, v):
        d = super().acceleration(t, r, v)
        if self.shadow is None:
            return d
        lit = ~np.atleast_1d(self.in_shadow(t, r))
        return d * lit[:, None] if np.ndim(r) > 1 else d * float(lit[0])

    def casadi(self, t, r, v):
        if self.shadow is not None:
            raise NotImplementedError("SolarRadiationPressure with shadow has no CasADi form (a ray cast); "
                                      "build it with shadow=None for the transcriptions")
        return super().casadi(t, r, v)

    def native(self):
        return super().native() if self.shadow is None else None

    def __repr__(self):
        return (f"SolarRadiationPressure(area_to_mass={self.area_to_mass!r}, reflectivity={self.reflectivity!r}, "
                f"sun_direction={self.sun_direction.tolist()}, spin_rate={self.spin_rate!r}, "
                f"distance_au={self.distance_au!r}, shadow={None if self.shadow is None else self.shadow.name!r})")


class ExtendedPrimary(Force):
    """A binary's primary as an extended body (its own field, e.g. polyhedral), seen from the secondary's frame.

    The frame is centred on the secondary's centre of mass and rotates with the circular mutual orbit at
    ``frame_rate`` (the secondary's spin when synchronous); the primary's centre sits at the fixed position p and
    the primary spins relative to the frame at ``primary.spin_rate - frame_rate`` about +z:

        d(t, r) = R(t) g_P(R(t)^T (r - p)) - R(t) g_P(-R(t)^T p),    R(t) = Rz(phase + (w_P - n)(t + t0)),

    the primary's pull minus its pull on the secondary's centre of mass (the frame origin's acceleration), so
    d(t, 0) = 0. With a point-mass primary this is :class:`PointMass` (checked in ``tests/test_binary.py``).

    Parameters
    ----------
    primary : Body
        The primary, in its own body frame (origin at its centre of mass), with the field to use.
    position : (3,) float [m]
        Primary's centre in the secondary's frame.
    frame_rate : float [rad/s]
        The frame's rotation rate n (mean motion of the mutual orbit).
    phase : float [rad]
        Primary's rotation angle relative to the frame at t = -t0.
    t0 : float [s]
    """

    name = "extended_primary"

    def __init__(self, primary, position, frame_rate: float, *, phase: float = 0.0, t0: float = 0.0):
        self.primary = primary
        self.position = _vec3(position, "position")
        if not float(self.position @ self.position) > 0:
            raise ValueError("position must be non-zero: the primary's centre cannot be the secondary's")
        self.frame_rate = _finite(frame_rate, "frame_rate", "rad/s")
        self.phase = _finite(phase, "phase", "rad")
        self.t0 = _finite(t0, "t0", "s")
        self.relative_rate = float(primary.spin_rate) - self.frame_rate

    def rotation(self, t) -> np.ndarray:
        """R(t) (3, 3): primary body frame -> secondary frame."""
        return _rz(self.phase + self.relative_rate * (float(t) + self.t0))

    def acceleration(self, t, r, v):
        rot = self.rotation(t)
        r = np.asarray(r, dtype=float)
        pts = np.atleast_2d(r) - self.position
        e = self.primary.evaluate(np.vstack([pts @ rot, -self.position @ rot]))
        g = e.acceleration @ rot.T
        d = g[:-1] - g[-1]
        return d[0] if r.ndim == 1 else d

    def jacobian(self, t, r, v):
        rot = self.rotation(t)
        rho = (np.asarray(r, dtype=float) - self.position) @ rot
        T = self.primary.gravity_gradient(rho)
        return rot @ T @ rot.T, None

    def potential(self, t, r):
        if self.relative_rate != 0.0:
            return None  # the field turns in the frame: no time-independent potential
        rot = self.rotation(0.0)
        r = np.asarray(r, dtype=float)
        pts = np.atleast_2d(r)
        e = self.primary.evaluate(np.vstack([(pts - self.position) @ rot, -self.position @ rot]))
        g0 = e.acceleration[-1] @ rot.T
        u = e.potential[:-1] - pts @ g0
        return float(u[0]) if r.ndim == 1 else u

    def at_time(self, t0):
        """A copy with ``t0`` [s] added to its own (the primary turned further)."""
        t0 = _finite(t0, "t0", "s")
        return self if t0 == 0.0 else _with(self, t0=self.t0 + t0)

    def check(self, body):
        w = float(body.spin_rate)
        if abs(self.frame_rate - w) > 1e-12 * max(abs(w), 1e-300):
            raise ValueError(f"ExtendedPrimary was made for a frame rotating at {self.frame_rate!r} rad/s but the "
                             f"secondary {body.name!r} spins at {w!r} rad/s: the frame is the secondary's (give it "
                             "the mutual orbit's period as its rotation period)")

    def __repr__(self):
        return (f"ExtendedPrimary({self.primary.name!r}, position={self.position.tolist()}, "
                f"frame_rate={self.frame_rate!r}, phase={self.phase!r})")


__all__ += ["SOLAR_PRESSURE_1AU", "SolarRadiationPressure", "ExtendedPrimary"]
