"""Two-body Lambert solver (Izzo 2015) and the exact point-mass hop guess on a spinning body.

The solver follows D. Izzo, "Revisiting Lambert's problem", Celest. Mech. Dyn. Astr. 121 (2015) 1-15:
the problem is reduced to the transfer parameter ``lambda`` and the non-dimensional time of flight
``T``, and ``T(x) = T`` is solved for Lancaster's variable ``x`` by Householder (4th order) iterations.
``T(x)`` uses Battin's hypergeometric series for ``|x - 1| < 0.01``, Lagrange's equation for
``0.01 <= |x - 1| < 0.2`` and Lancaster's expression elsewhere (as in Izzo's pykep).

Differences from the reference implementations, all for accuracy near degenerate geometries:

* ``lambda = sqrt(r1 r2) cos(theta/2) / s`` and ``sigma = 2 sqrt(r1 r2) sin(theta/2) / c``, with the half
  angles from ``sin(theta) = |r1 x r2| / (r1 r2)`` and ``cos(theta)`` without cancellation, replace
  ``sqrt(1 - c/s)`` and ``sqrt(1 - rho^2)``, which lose half the digits near 180 deg and 0 deg
  (lamberthub's tangential speed is off by ~eps / sigma^2 relative: 2e-3 at 1e-7 rad).
* The transfer plane is always the plane through r1 (the arc's start), so the rounding of
  ``r1 x r2`` near 0/180 deg only tilts it about r1: the arrival point stays exact to ~eps |r2|.
* Below ``COLLINEAR_SIN`` (positions (anti)parallel) the plane is taken from a reference direction
  ``normal`` (default +z); see :func:`lambert`.

The 3-vector arithmetic is written out on Python floats: for single small vectors this is several
times faster than NumPy calls (see ``benchmarks/lambert.py``).
"""

from __future__ import annotations

import logging
import math

import numpy as np

from . import _validate

__all__ = ["COLLINEAR_SIN", "LambertError", "hop_guess", "lambert"]

log = logging.getLogger(__name__)

#: Below this sin(transfer angle), r1 and r2 count as (anti)parallel and the transfer plane is taken
#: from the reference direction ``normal``; the arrival point then lies off that plane by at most
#: ``COLLINEAR_SIN * |r2|`` (3e-8 m for |r2| = 300 m).
COLLINEAR_SIN = 1e-10
#: A reference direction closer than this (sin of the angle) to r1 cannot define a plane through r1.
_NORMAL_PARALLEL_SIN = 1e-8

_PI = math.pi
_LN2 = math.log(2.0)
#: non-dimensional flight time above which the zero-revolution guess uses the x -> -1 asymptote
_LONG_T = 100.0
#: relative residual |T(x) - T| / T accepted after the iterations stopped
_T_RESIDUAL = 1e-9


class LambertError(ValueError):
    """Bad input to, or no solution of, Lambert's problem (a ``ValueError``)."""


# --------------------------------------------------------------------------------------------------
# input handling


def _vec3(a, name: str, unit: str) -> tuple[float, float, float]:
    """Return ``a`` as three finite Python floats or raise LambertError naming ``name``."""
    if type(a) is np.ndarray and a.shape == (3,):
        x, y, z = a.tolist()
        if type(x) is float and type(y) is float and type(z) is float:
            if math.isfinite(x + y + z) or (math.isfinite(x) and math.isfinite(y) and math.isfinite(z)):
                return x, y, z
            raise LambertError(f"{name} must be finite [{unit}], got {[x, y, z]}; pass finite coordinates")
    try:
        arr = np.asarray(a)
    except (TypeError, ValueError):
        raise LambertError(f"{name} must be a (3,) vector of real numbers [{unit}], got {a!r}") from None
    if arr.dtype.kind not in "fiu":
        raise LambertError(f"{name} must be a (3,) vector of real numbers [{unit}], got {a!r}")
    if arr.shape != (3,):
        raise LambertError(f"{name} must have shape (3,) [{unit}], got shape {arr.shape}: pass one vector "
                           "(x, y, z); for several, call once per row")
    x, y, z = arr.astype(np.float64).tolist()
    if not (math.isfinite(x) and math.isfinite(y) and math.isfinite(z)):
        raise LambertError(f"{name} must be finite [{unit}], got {[x, y, z]}; pass finite coordinates")
    return x, y, z


def _positive(value, name: str, unit: str) -> float:
    """The shared positive-number check (strings, booleans, NaN, inf and <= 0 rejected) as a LambertError."""
    try:
        return _validate.positive(value, name, unit)
    except ValueError as exc:
        raise LambertError(str(exc)) from None


# --------------------------------------------------------------------------------------------------
# time-of-flight equation and its derivatives (Izzo 2015, eqs. 18-22)


def _hyp2f1b(z: float) -> float:
    """Battin's 2F1(3, 1; 5/2; z) by its series (|z| small here)."""
    s = 1.0
    term = 1.0
    j = 0
    while True:
        term = term * (3.0 + j) * (1.0 + j) / (2.5 + j) * z / (j + 1.0)
        s_new = s + term
        if s_new == s:
            return s
        s = s_new
        j += 1
        if j > 1000:  # pragma: no cover - |z| < 1 guaranteed by the callers
            return s


def _tof(x: float, lam: float, n: int) -> float:
    """Non-dimensional time of flight T(x) for ``n`` complete revolutions."""
    dist = abs(x - 1.0)
    if 0.01 <= dist < 0.2:
        # Lagrange's equation
        a = 1.0 / (1.0 - x * x)
        if a > 0.0:
            alfa = 2.0 * math.acos(x)
            beta = 2.0 * math.asin(math.sqrt(lam * lam / a))
            if lam < 0.0:
                beta = -beta
            return a * math.sqrt(a) * ((alfa - math.sin(alfa)) - (beta - math.sin(beta)) + 2.0 * _PI * n) * 0.5
        alfa = 2.0 * math.acosh(x)
        beta = 2.0 * math.asinh(math.sqrt(-lam * lam / a))
        if lam < 0.0:
            beta = -beta
        return -a * math.sqrt(-a) * ((beta - math.sinh(beta)) - (alfa - math.sinh(alfa))) * 0.5
    e = x * x - 1.0
    rho = abs(e)
    z = math.sqrt(1.0 + lam * lam * e)
    if dist < 0.01:
        # Battin's series
        eta = z - lam * x
        s1 = 0.5 * (1.0 - lam - x * eta)
        q = 4.0 / 3.0 * _hyp2f1b(s1)
        t = (eta * eta * eta * q + 4.0 * lam * eta) * 0.5
        if n:
            t += n * _PI / (rho * math.sqrt(rho))
        return t
    # Lancaster's expression
    y = math.sqrt(rho)
    g = x * z - lam * e
    if e < 0.0:
        d = n * _PI + math.acos(max(-1.0, min(1.0, g)))
    else:
        d = math.log(_hyp_log_arg(x, z, y, e, lam))
    return (x - lam * z - d / y) / e


def _hyp_log_arg(x: float, z: float, y: float, e: float, lam: float) -> float:
    """``y (z - lam x) + (x z - lam e)`` of Lancaster's hyperbolic branch (x > 1, z = sqrt(1 + lam^2 e),
    y = sqrt(e), e = x^2 - 1), free of cancellation: for lam > 0 both differences cancel as x grows
    (short flight times), and are computed as (1 - lam^2) / (z + lam x) and (x^2 + lam^2 e) / (x z + lam e)."""
    if lam > 0.0:
        return y * (1.0 - lam * lam) / (z + lam * x) + (x * x + lam * lam * e) / (x * z + lam * e)
    return y * (z - lam * x) + x * z - lam * e


def _derivs(x: float, t: float, lam: float) -> tuple[float, float, float]:
    """dT/dx, d2T/dx2, d3T/dx3 at x given T(x) = t (Izzo 2015, eq. 22)."""
    l2 = lam * lam
    l3 = l2 * lam
    umx2 = 1.0 - x * x
    if umx2 == 0.0:  # x == 1 exactly: step off the removable singularity
        x = 1.0 + 2.220446049250313e-16
        umx2 = 1.0 - x * x
    y = math.sqrt(1.0 - l2 * umx2)
    y2 = y * y
    y3 = y2 * y
    d1 = (3.0 * t * x - 2.0 + 2.0 * l3 * x / y) / umx2
    d2 = (3.0 * t + 5.0 * x * d1 + 2.0 * (1.0 - l2) * l3 / y3) / umx2
    d3 = (7.0 * x * d2 + 8.0 * d1 - 6.0 * (1.0 - l2) * l2 * l3 * x / (y3 * y2)) / umx2
    return d1, d2, d3


def _householder(x: float, t_target: float, lam: float, n: int, maxiter: int, rtol: float) -> tuple[float, int, bool]:
    """Solve T(x) = t_target by Householder (4th-order) steps; returns (x, iterations, whether a step was
    held back at a domain bound, after which a small step no longer proves convergence)."""
    sqrt = math.sqrt
    l2 = lam * lam
    l3 = l2 * lam
    c2 = 2.0 * (1.0 - l2) * l3
    c3 = 6.0 * (1.0 - l2) * l2 * l3
    clamped = False
    for it in range(1, maxiter + 1):
        # T(x) (inlined _tof for the common Lancaster branch)
        dist = x - 1.0 if x > 1.0 else 1.0 - x
        umx2 = 1.0 - x * x
        if dist < 0.2 or n:
            t = _tof(x, lam, n)
            if umx2 == 0.0:
                x = 1.0 + 2.220446049250313e-16
                umx2 = 1.0 - x * x
            y = sqrt(1.0 - l2 * umx2)
        else:
            e = -umx2
            y = sqrt(1.0 + l2 * e)  # = z in Izzo's notation
            if e < 0.0:
                g = x * y - lam * e
                d = math.acos(g if -1.0 < g < 1.0 else (1.0 if g > 0.0 else -1.0))
                ye = sqrt(umx2)
            else:
                ye = sqrt(e)
                d = math.log(_hyp_log_arg(x, y, ye, e, lam))
            t = (x - lam * y - d / ye) / e
        # derivatives (Izzo 2015, eq. 22)
        y3 = y * y * y
        d1 = (3.0 * t * x - 2.0 + 2.0 * l3 * x / y) / umx2
        d2 = (3.0 * t + 5.0 * x * d1 + c2 / y3) / umx2
        d3 = (7.0 * x * d2 + 8.0 * d1 - c3 * x / (y3 * y * y)) / umx2
        delta = t - t_target
        d1s = d1 * d1
        den = d1 * (d1s - delta * d2) + d3 * delta * delta / 6.0
        if den == 0.0:
            break
        x_new = x - delta * (d1s - delta * d2 * 0.5) / den
        if not math.isfinite(x_new):
            break
        # stay in the domain: x > -1 (T -> inf at x = -1), and x < 1 with revolutions (T -> inf at x = 1):
        # a step past a bound (a long flight time's first steps overshoot) goes half-way to it instead
        if x_new <= -1.0:
            x_new, clamped = 0.5 * (x - 1.0), True
        elif n and x_new >= 1.0:
            x_new, clamped = 0.5 * (x + 1.0), True
        step = x_new - x
        if step < 0.0:
            step = -step
        if step <= rtol * (x if x > 1.0 else (-x if x < -1.0 else 1.0)):
            return x_new, it, clamped
        x = x_new
    raise LambertError(f"Lambert iterations did not converge in maxiter={maxiter} (last x={x!r}, T={t_target!r}, "
                       f"lambda={lam!r}, revs={n}); raise maxiter or loosen rtol")


def _t_min(lam: float, n: int) -> float:
    """Minimum non-dimensional time of flight for ``n >= 1`` revolutions (Halley on dT/dx = 0)."""
    x = 0.0
    t = _tof(x, lam, n)
    for _ in range(50):
        d1, d2, d3 = _derivs(x, t, lam)
        den = d2 * d2 - d1 * d3 * 0.5
        if den == 0.0:
            break
        x_new = x - d1 * d2 / den
        if not math.isfinite(x_new) or abs(x_new) >= 1.0:
            break
        t = _tof(x_new, lam, n)
        if abs(x_new - x) < 1e-13:
            break
        x = x_new
    return t


# --------------------------------------------------------------------------------------------------
# core solver on Python floats


def _solve(r1, r2, tof, mu, revs, low_path, maxiter, rtol, nref, mode):
    """Izzo's algorithm.  ``mode``: +1 prograde, -1 retrograde (w.r.t. ``nref``), 2 short way, -2 long way.

    Returns (v1 tuple, v2 tuple, iterations).
    """
    sqrt = math.sqrt
    x1, y1, z1 = r1
    x2, y2, z2 = r2
    r1n = sqrt(x1 * x1 + y1 * y1 + z1 * z1)
    r2n = sqrt(x2 * x2 + y2 * y2 + z2 * z2)
    if not (r1n < math.inf and r2n < math.inf):
        raise LambertError(f"|r1| or |r2| overflows ({list(r1)}, {list(r2)} m); rescale the problem")
    if r1n == 0.0:
        raise LambertError("r1 must not be the zero vector (it is measured from the attracting centre) [m]")
    if r2n == 0.0:
        raise LambertError("r2 must not be the zero vector (it is measured from the attracting centre) [m]")
    cx, cy, cz = x2 - x1, y2 - y1, z2 - z1
    c = sqrt(cx * cx + cy * cy + cz * cz)
    if c == 0.0:
        raise LambertError(f"r1 and r2 coincide ({list(r1)} m): the transfer is undefined; pass distinct positions")
    s = 0.5 * (r1n + r2n + c)
    rr = r1n * r2n

    # transfer-plane normal h = r1 x r2. Near 0/180 deg its rounding error (~eps |r1| |r2|) tilts the plane
    # about r1 by ~eps / sin(angle), which moves the arrival point by only ~eps |r2|.
    hx = y1 * z2 - z1 * y2
    hy = z1 * x2 - x1 * z2
    hz = x1 * y2 - y1 * x2
    hn = sqrt(hx * hx + hy * hy + hz * hz)
    # half-angle functions from sin and cos without cancellation: |u1 + u2| = 2 cos(theta/2), |u1 - u2| = 2 sin(theta/2)
    sin_t = hn / rr
    cos_t = (x1 * x2 + y1 * y2 + z1 * z2) / rr
    if cos_t >= 0.0:
        opc = 1.0 + cos_t
        omc = sin_t * sin_t / opc
    else:
        omc = 1.0 - cos_t
        opc = sin_t * sin_t / omc
    srr = sqrt(rr)
    lam = srr / s * sqrt(0.5 * opc)       # = sqrt(1 - c/s), Izzo's lambda for theta <= 180 deg
    sigma = srr * sqrt(2.0 * omc) / c     # = sqrt(1 - rho^2)
    if lam > 1.0:
        lam = 1.0
    if sigma > 1.0:
        sigma = 1.0
    rho = (r1n - r2n) / c

    nx, ny, nz = nref
    if sin_t < COLLINEAR_SIN:
        # (anti)parallel: plane through r1 perpendicular to the reference direction's component normal to r1
        d = (nx * x1 + ny * y1 + nz * z1) / (r1n * r1n)
        hx, hy, hz = nx - d * x1, ny - d * y1, nz - d * z1
        hn = sqrt(hx * hx + hy * hy + hz * hz)
        nn = sqrt(nx * nx + ny * ny + nz * nz)
        if hn < _NORMAL_PARALLEL_SIN * nn and cos_t > 0.0:
            # transfer angle ~0: the arc is radial (tangential speed ~ sigma ~ 0), any plane through r1 will do
            ax, ay, az = abs(x1), abs(y1), abs(z1)
            if ax <= ay and ax <= az:
                hx, hy, hz = 0.0, -z1, y1
            elif ay <= az:
                hx, hy, hz = z1, 0.0, -x1
            else:
                hx, hy, hz = -y1, x1, 0.0
            hn = sqrt(hx * hx + hy * hy + hz * hz)
            nx, ny, nz = hx, hy, hz  # prograde = short way
        elif hn < _NORMAL_PARALLEL_SIN * nn:
            raise LambertError(
                f"r1 and r2 are (anti)parallel (sin(angle) = {sin_t:.1e} < {COLLINEAR_SIN:g}) and the reference "
                f"direction normal={list(nref)} is parallel to r1, so the transfer plane is undefined; pass "
                "normal=<the desired angular-momentum direction, not parallel to r1>")
        log.debug("lambert: r1, r2 (anti)parallel; transfer plane from normal=%s", nref)
    if mode == 2:
        long_way = False
    elif mode == -2:
        long_way = True
    else:
        long_way = (hx * nx + hy * ny + hz * nz < 0.0) != (mode < 0)
    if long_way:
        lam = -lam
        hn = -hn
    # tangential directions i_h x i_r (sign of the way folded into hn)
    f1 = 1.0 / (hn * r1n)
    f2 = 1.0 / (hn * r2n)
    t1x, t1y, t1z = (hy * z1 - hz * y1) * f1, (hz * x1 - hx * z1) * f1, (hx * y1 - hy * x1) * f1
    t2x, t2y, t2z = (hy * z2 - hz * y2) * f2, (hz * x2 - hx * z2) * f2, (hx * y2 - hy * x2) * f2
    if lam >= 1.0 or lam <= -1.0:
        raise LambertError(f"degenerate geometry (|lambda| = 1: chord c = {c!r} m vs semi-perimeter s = {s!r} m); "
                           "pass distinct, non-coincident positions")

    t_target = sqrt(2.0 * mu / (s * s * s)) * tof
    l2 = lam * lam
    t00 = math.acos(lam) + lam * sqrt(1.0 - l2)

    if revs == 0:
        t1 = 2.0 / 3.0 * (1.0 - l2 * lam)
        if t_target >= _LONG_T:
            # long flight: x -> -1 where T ~ pi / (1 - x^2)^1.5 (Lagrange's equation with alpha -> 2 pi);
            # Izzo's guess -(T - T00) / (T - T00 + 4) lies far closer to the pole than the root there
            x0 = -math.sqrt(1.0 - (_PI / t_target) ** (2.0 / 3.0))
        elif t_target >= t00:
            x0 = -(t_target - t00) / (t_target - t00 + 4.0)
        elif t_target <= t1:
            x0 = t1 * (t1 - t_target) / (0.4 * (1.0 - l2 * l2 * lam) * t_target) + 1.0
        else:
            x0 = (t_target / t00) ** (_LN2 / math.log(t1 / t00)) - 1.0
    else:
        nmax = int(t_target // _PI)
        if revs > nmax:
            raise LambertError(f"no solution with revs={revs}: tof={tof!r} s allows at most {nmax} revolution(s) "
                               "for this geometry; lower revs or lengthen tof")
        if t_target < t00 + revs * _PI:
            t_min = _t_min(lam, revs)
            if t_target < t_min:
                raise LambertError(f"no solution with revs={revs}: tof={tof!r} s is below the minimum "
                                   f"{t_min / t_target * tof!r} s for {revs} revolution(s); lower revs or "
                                   "lengthen tof")
        q = ((revs * _PI + _PI) / (8.0 * t_target)) ** (2.0 / 3.0)
        x_left = (q - 1.0) / (q + 1.0)
        q = ((8.0 * t_target) / (revs * _PI)) ** (2.0 / 3.0)
        x_right = (q - 1.0) / (q + 1.0)
        x0 = max(x_left, x_right) if low_path else min(x_left, x_right)

    try:
        x, nit, clamped = _householder(x0, t_target, lam, revs, maxiter, rtol)
    except LambertError as exc:
        if 1e-200 < t_target < 1e12:
            raise
        natural = sqrt(s * s * s / mu)
        raise LambertError(f"{exc}. tof={tof!r} s is extreme for this geometry (non-dimensional T={t_target:.4g}): "
                           f"use a tof closer to the natural time sqrt(s^3 / mu) = {natural:.4g} s") from None
    # a held-back step or an extreme T: check the root (plain Householder convergence needs no check)
    resid = abs(_tof(x, lam, revs) - t_target) if clamped or not 1e-6 < t_target < 1e6 else 0.0
    if not resid <= _T_RESIDUAL * t_target:
        raise LambertError(
            f"Lambert iterations stopped at x={x!r} with the flight time off by {resid / t_target:.2e} (relative): "
            f"tof={tof!r} s is too extreme for this geometry (non-dimensional T={t_target:.4g}, {revs} revs) to be "
            "solved in double precision; use a tof closer to the natural time sqrt(s^3 / mu) = "
            f"{sqrt(s * s * s / mu):.4g} s")
    y = sqrt(1.0 - l2 * (1.0 - x * x))

    gamma = sqrt(0.5 * mu * s)
    ly = lam * y
    a = ly - x
    b = ly + x
    vr1 = gamma * (a - rho * b) / r1n
    vr2 = -gamma * (a + rho * b) / r2n
    vt = gamma * sigma * (y + lam * x)
    g1 = vr1 / r1n
    g2 = vr2 / r2n
    vt1 = vt / r1n
    vt2 = vt / r2n
    v1 = (g1 * x1 + vt1 * t1x, g1 * y1 + vt1 * t1y, g1 * z1 + vt1 * t1z)
    v2 = (g2 * x2 + vt2 * t2x, g2 * y2 + vt2 * t2y, g2 * z2 + vt2 * t2z)
    if not math.isfinite(v1[0] + v1[1] + v1[2] + v2[0] + v2[1] + v2[2]):
        raise LambertError(f"non-finite Lambert solution (x={x!r}, lambda={lam!r}) for r1={list(r1)}, r2={list(r2)}, "
                           f"tof={tof!r}, mu={mu!r}; check the inputs")
    return v1, v2, nit


def _solve_checked(r1, r2, tof, mu, revs, low_path, maxiter, rtol, nref, mode):
    """:func:`_solve`, with any floating-point failure of an extreme input turned into a LambertError."""
    try:
        return _solve(r1, r2, tof, mu, revs, low_path, maxiter, rtol, nref, mode)
    except LambertError:
        raise
    except (ValueError, ZeroDivisionError, OverflowError) as exc:
        c = math.dist(r1, r2)
        s = 0.5 * (math.hypot(*r1) + math.hypot(*r2) + c)
        natural = math.sqrt(s * s * s / mu) if s < 1e100 else math.inf
        log.debug("lambert: %s: %r for tof=%r", type(exc).__name__, exc, tof)
        raise LambertError(
            f"tof={tof!r} s cannot be solved in double precision for this geometry; use a tof between ~1e-30 and "
            f"~1e10 times the natural time sqrt(s^3 / mu) = {natural:.4g} s (s = {s:.4g} m semi-perimeter, "
            f"mu = {mu!r} m^3/s^2)") from None


def _check_common(tof, mu, revs, maxiter, rtol):
    if type(tof) is not float or not 0.0 < tof < math.inf:
        tof = _positive(tof, "tof", "s")
    if type(mu) is not float or not 0.0 < mu < math.inf:
        mu = _positive(mu, "mu", "m^3/s^2")
    if type(revs) is not int:
        if isinstance(revs, bool) or not isinstance(revs, (int, np.integer)):
            raise LambertError(f"revs must be an integer >= 0 (complete revolutions), got {revs!r}")
        revs = int(revs)
    if revs < 0:
        raise LambertError(f"revs must be an integer >= 0 (complete revolutions), got {revs!r}")
    if type(maxiter) is not int:
        if isinstance(maxiter, bool) or not isinstance(maxiter, (int, np.integer)):
            raise LambertError(f"maxiter must be an integer >= 1, got {maxiter!r}")
        maxiter = int(maxiter)
    if maxiter < 1:
        raise LambertError(f"maxiter must be an integer >= 1, got {maxiter!r}")
    if type(rtol) is not float or not 0.0 < rtol <= 0.1:
        try:
            rtol = _validate.rtol(rtol)
        except ValueError as exc:
            raise LambertError(str(exc)) from None
    return tof, mu, revs, maxiter, rtol


_ZHAT = (0.0, 0.0, 1.0)


def lambert(r1, r2, tof, mu, *, prograde=True, revs=0, low_path=True, maxiter=35, rtol=1e-12, normal=None):
    """Solve the two-body Lambert problem: velocities of the conic from ``r1`` to ``r2`` in ``tof``.

    Izzo's (2015) algorithm: Householder iterations on Lancaster's ``x`` for the non-dimensional
    time of flight ``T(lambda, x)``, with Battin's series near ``x = 1``. Works for transfer angles
    down to exactly 0 deg (radial arcs) and at 180 deg (see ``normal``). Typically 2-4 iterations.

    Parameters
    ----------
    r1, r2 : (3,) float [m]
        Initial and final positions relative to the attracting centre, in an inertial frame.
    tof : float [s]
        Time of flight, > 0.
    mu : float [m^3/s^2]
        Gravitational parameter GM, > 0.
    prograde : bool
        ``True``: the angular momentum h points to the same side as the reference direction
        (``normal``, default +z), i.e. counter-clockwise seen from it; ``False``: the opposite sense.
        This picks between the transfer angle theta < 180 deg and 360 deg - theta.
    revs : int
        Number of complete revolutions (>= 0).
    low_path : bool
        For ``revs > 0``, which of the two solutions: ``True`` the one from the right-branch guess
        (as lamberthub/poliastro), ``False`` the other.
    maxiter : int
        Maximum Householder iterations.
    rtol : float
        Convergence when the step in ``x`` is below ``rtol * max(1, |x|)``; in (0, 0.1].
    normal : (3,) float or None
        Reference direction for ``prograde`` (default +z). When r1 and r2 are (anti)parallel
        (sin(angle) < ``COLLINEAR_SIN`` = 1e-10) it also fixes the transfer plane: the plane through
        r1 perpendicular to the component of ``normal`` normal to r1, with h along that component for
        ``prograde=True``. Default plane without a hint: the one whose normal is closest to +z (the
        plane through r1 and the horizontal direction z x r1), travelled counter-clockwise about +z
        for ``prograde=True``. If ``normal`` (or +z) is parallel to r1: at ~0 deg the arc is radial
        and any plane through r1 is used (``prograde=True`` then means the short, radial way); at
        ~180 deg a ``LambertError`` asks for ``normal``.

    Returns
    -------
    v1, v2 : (3,) float [m/s]
        Velocities at ``r1`` (departure) and ``r2`` (arrival), inertial.

    Raises
    ------
    LambertError
        (a ``ValueError``) for tof <= 0, mu <= 0, non-finite or zero positions, r1 == r2, no
        solution with ``revs`` revolutions, an undefined plane, or no convergence.

    Examples
    --------
    >>> v1, v2 = lambert([200.0, 0, 0], [0, 150.0, 10.0], 3600.0, 2.34)
    """
    r1t = _vec3(r1, "r1", "m")
    r2t = _vec3(r2, "r2", "m")
    tof, mu, revs, maxiter, rtol = _check_common(tof, mu, revs, maxiter, rtol)
    nref = _ZHAT if normal is None else _normal(normal)
    v1, v2, _ = _solve_checked(r1t, r2t, tof, mu, revs, bool(low_path), maxiter, rtol, nref, 1 if prograde else -1)
    return np.array(v1), np.array(v2)


def _normal(normal) -> tuple[float, float, float]:
    n = _vec3(normal, "normal", "1")
    if n[0] == 0.0 and n[1] == 0.0 and n[2] == 0.0:
        raise LambertError("normal must be a non-zero direction (the desired angular-momentum side), got [0, 0, 0]")
    return n


def hop_guess(gm, omega, r0, rf, tof, *, center=(0.0, 0.0, 0.0), way="short", normal=None):
    """Launch and arrival velocities of the point-mass hop from ``r0`` to ``rf`` on a spinning body.

    The body spins at constant ``omega = (0, 0, w)`` about the axis through ``center`` (its centre of
    mass). Lambert's problem is solved in the inertial frame that coincides with the body frame at
    launch: from ``r0 - center`` to ``Rz(w tof) (rf - center)``; the velocities are then mapped back,
    ``v0 = v0_in - omega x (r0 - center)`` and ``vf = Rz(-w tof) vf_in - omega x (rf - center)``.
    For a point-mass field ``gm`` at ``center`` this is the exact rotating-frame hop (no iteration);
    for an irregular field it is the shooting method's first guess.

    Parameters
    ----------
    gm : float [m^3/s^2]
        Gravitational parameter of the body.
    omega : (3,) float [rad/s]
        Spin vector, along z: ``(0, 0, w)`` (w may be 0 or negative).
    r0, rf : (3,) float [m]
        Launch and target points, body frame.
    tof : float [s]
        Time of flight.
    center : (3,) float [m]
        Centre of mass (attracting point, on the spin axis), body frame.
    way : {"short", "long"}
        ``"short"``: transfer angle (inertial) below 180 deg; ``"long"``: 360 deg minus it.
    normal : (3,) float or None
        Reference angular-momentum direction (body frame = inertial at launch), only used when the
        inertial positions are (anti)parallel; see :func:`lambert` (default +z). It must not be parallel
        to ``r0 - center``, so a radial surface normal is not suitable.

    Returns
    -------
    v0, vf : (3,) float [m/s]
        Launch and arrival velocities relative to the rotating body frame, body frame.

    Raises
    ------
    LambertError
        (a ``ValueError``) for bad inputs (named) or a degenerate geometry.
    """
    gm = _positive(gm, "gm", "m^3/s^2")
    tof = _positive(tof, "tof", "s")
    ox, oy, w = _vec3(omega, "omega", "rad/s")
    if abs(ox) > 1e-12 * abs(w) or abs(oy) > 1e-12 * abs(w):
        raise LambertError(f"omega must be along z, (0, 0, w) [rad/s], got {[ox, oy, w]}; express the positions in a "
                           "body frame whose z axis is the spin axis")
    if way == "short":
        mode = 2
    elif way == "long":
        mode = -2
    else:
        raise LambertError(f"way must be 'short' or 'long', got {way!r}")
    cx, cy, cz = _vec3(center, "center", "m")
    ax, ay, az = _vec3(r0, "r0", "m")
    bx, by, bz = _vec3(rf, "rf", "m")
    nref = _ZHAT if normal is None else _normal(normal)
    px, py, pz = ax - cx, ay - cy, az - cz
    qx, qy, qz = bx - cx, by - cy, bz - cz
    if px == 0.0 and py == 0.0 and pz == 0.0:
        raise LambertError(f"r0 must differ from center={[cx, cy, cz]} m (the attracting point); pass a surface point")
    if qx == 0.0 and qy == 0.0 and qz == 0.0:
        raise LambertError(f"rf must differ from center={[cx, cy, cz]} m (the attracting point); pass a surface point")
    th = w * tof
    cs, sn = math.cos(th), math.sin(th)
    q_in = (cs * qx - sn * qy, sn * qx + cs * qy, qz)
    v0_in, vf_in, _ = _solve_checked((px, py, pz), q_in, tof, gm, 0, True, 35, 1e-12, nref, mode)
    v0 = np.array((v0_in[0] + w * py, v0_in[1] - w * px, v0_in[2]))
    fx, fy, fz = vf_in
    vf = np.array((cs * fx + sn * fy + w * qy, -sn * fx + cs * fy - w * qx, fz))
    return v0, vf
