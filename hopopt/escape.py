"""Launch-speed limits that keep a hop bound to the body, and an escape classifier by propagation.

:func:`launch_speed_limit` is the one place admissibility asks "how fast may a launch from ``r`` in
direction ``d`` be?"; :class:`hopopt.constraints.HopLimits` calls it with its ``escape`` criterion.

Criteria
--------
``"paper"``
    ``|v| < sqrt(2 U(r))``: zero energy in the body frame, ignoring the spin (the paper's constraint,
    Kalita & Thangavelautham). It is off by up to ``+-|omega x r|`` in speed.
``"rotating"``
    Negative energy in the inertial frame at launch:
    ``E = |v + omega x r|^2 / 2 - U(r) < 0`` with ``v`` the launch velocity relative to the body frame.
    Along the unit direction ``d``, with ``u = omega x r``, this is the speed

        s_max(d) = -d.u + sqrt((d.u)^2 + 2 U - |u|^2),

    largest for a launch against the spin (westward) and smallest along it (eastward), where it is
    ``sqrt(2U) - |u|``; without a direction the limit is that smallest value (safe in every direction).

Why the inertial energy, and not the Jacobi integral
----------------------------------------------------
In the frame rotating with the body the Jacobi integral ``C = |v|^2/2 - |omega x r|^2/2 - U`` is
conserved, and ``C`` below the effective potential's saddle values keeps an arc inside its zero-velocity
surface: a rigorous *sufficient* condition for staying bound, but one that rejects every launch able to
rise above the synchronous-orbit altitude, and that says nothing about the launches it rejects. The
inertial energy is conserved exactly when the field is axisymmetric about the spin axis (then the
potential does not change in the inertial frame): its sign is then the exact escape test for a launch
that rises from the surface (``E < 0``: an ellipse that comes back, ``E >= 0``: an open conic that does
not). For an irregular body the field changes with time in the inertial frame and ``E`` drifts during
the first revolution close to the surface, so the criterion is the launch-state test, correct to the
non-axisymmetric part of the field (measured by propagation in ``docs/bodies.md``: right for 92-100 % of
random launches on the catalogue bodies, against 69-94 % for the paper's; on elongated Eros a launch up to
30 % below the limit can still gain energy from the turning field and escape, so it is no guarantee there);
far away the drift dies out (as the quadrupole, ~ (R/r)^3), which is
what :func:`escapes` uses to decide by propagation: it flies the arc out to a decisive distance (20 body
radii) and takes the sign of the energy there. ``docs/bodies.md`` compares the two criteria on each
catalogue body.
"""

from __future__ import annotations

import logging

import numpy as np

from ._validate import as_points, positive

log = logging.getLogger(__name__)

CRITERIA = ("paper", "rotating")
#: distance, in circumscribing radii, beyond which :func:`escapes` decides by the sign of the energy
DECISIVE_RADII = 20.0


def _directions(direction, n: int) -> np.ndarray:
    d, _ = as_points(direction, "direction")
    if len(d) not in (1, n):
        raise ValueError(f"direction: {len(d)} directions for {n} launch points; give one or one per point")
    norm = np.linalg.norm(d, axis=1)
    if not (norm > 0).all():
        raise ValueError("direction: a zero vector has no direction; give a non-zero (3,) launch direction")
    return np.broadcast_to(d / norm[:, None], (n, 3))


def launch_speed_limit(body, r, direction=None, criterion: str = "paper") -> np.ndarray | float:
    """Largest launch speed from ``r`` along ``direction`` that the criterion accepts.

    Parameters
    ----------
    body : Body
    r : (3,) or (n, 3) float [m]
        Launch points, body frame.
    direction : (3,) or (n, 3) float, optional
        Launch directions in the body frame (normalised here); the paper's criterion ignores it.
        ``None`` with ``"rotating"``: the smallest limit over all directions, ``sqrt(2U) - |omega x r|``.
    criterion : {"paper", "rotating"}
        See the module docstring.

    Returns
    -------
    float or (n,) float [m/s]
        0 where no launch speed is bound (a point spinning faster than its local orbital speed).
    """
    if criterion == "paper":
        return body.escape_speed(r)
    if criterion != "rotating":
        raise ValueError(f"criterion={criterion!r}: use one of {CRITERIA}")
    pts, single = as_points(r, "r")
    two_u = 2.0 * np.abs(np.atleast_1d(body.potential(pts)))
    u = np.cross(body.omega, pts)
    uu = np.einsum("ij,ij->i", u, u)
    if direction is None:
        s = np.sqrt(two_u) - np.sqrt(uu)
    else:
        d = _directions(direction, len(pts))
        a = np.einsum("ij,ij->i", d, u)
        disc = a * a + two_u - uu
        s = np.where(disc >= 0.0, -a + np.sqrt(np.maximum(disc, 0.0)), 0.0)
    s = np.maximum(s, 0.0)
    return float(s[0]) if single else s


def inertial_energy(body, r, v) -> np.ndarray | float:
    """Energy per unit mass in the inertial frame, ``|v + omega x r|^2 / 2 - U(r)`` [m^2/s^2].

    Parameters
    ----------
    r : (3,) or (n, 3) float [m]
    v : (3,) or (n, 3) float [m/s]
        Velocity relative to the rotating body frame.
    """
    pts, single = as_points(r, "r")
    vel, _ = as_points(v, "v")
    w = vel + np.cross(body.omega, pts)
    e = 0.5 * np.einsum("ij,ij->i", w, w) - np.atleast_1d(body.potential(pts))
    return float(e[0]) if single else e


def escapes(body, r, v, *, t_max: float | None = None, decisive_radii: float = DECISIVE_RADII,
            rtol: float = 1e-9) -> bool:
    """Whether a launch from the surface point ``r`` with body-frame velocity ``v`` escapes, by propagation.

    The arc is flown in the rotating frame (SciPy DOP853 on the body's field, independent of the hop
    solvers) until it either comes back to the surface (bound: ``False``) or reaches ``decisive_radii``
    circumscribing radii from the centre, where the field is a point mass to the quadrupole's
    ``(R/r)^2`` and the sign of the inertial energy with ``GM/|r|`` decides (``>= 0``: escapes).

    Parameters
    ----------
    body : Body
    r : (3,) float [m]
        Launch point (on or just above the surface).
    v : (3,) float [m/s]
        Launch velocity relative to the body frame.
    t_max : float [s], optional
        Give up after this time (default: 50 circular-orbit periods at the decisive distance).
    decisive_radii : float
    rtol : float

    Returns
    -------
    bool

    Raises
    ------
    RuntimeError
        When neither happens before ``t_max`` (e.g. a launch into a long-lived orbit).
    """
    from scipy.integrate import solve_ivp

    r0 = np.asarray(r, dtype=float).reshape(3)
    v0 = np.asarray(v, dtype=float).reshape(3)
    decisive_radii = positive(decisive_radii, "decisive_radii")
    R = body.radius
    rd = decisive_radii * R
    gm = body.gm
    if t_max is None:
        t_max = 50.0 * 2.0 * np.pi * np.sqrt(rd**3 / gm)
    w = body.spin_rate
    h0 = float(body.signed_height(r0))
    eps = 1e-6 * R

    from .dynamics.eom import state_derivative

    def rhs(t, y):
        return state_derivative(y[:3], y[3:], body.acceleration(y[:3]), w)

    def far(t, y):
        return float(np.dot(y[:3], y[:3])) - rd * rd
    far.terminal, far.direction = True, 1.0

    def ground(t, y):
        rr = float(np.linalg.norm(y[:3]))
        if rr > R:  # outside the circumscribing sphere: above the surface (positive, no surface query)
            return rr - R + eps
        return float(body.signed_height(y[:3])) - min(h0, 0.0) + eps
    ground.terminal, ground.direction = True, -1.0

    scale = np.array([R, R, R, *(3 * [np.sqrt(gm / R)])])
    sol = solve_ivp(rhs, (0.0, float(t_max)), np.concatenate([r0, v0]), method="DOP853", rtol=rtol,
                    atol=rtol * scale, events=(far, ground))
    if not sol.success:
        raise RuntimeError(f"escapes: the integration failed ({sol.message})")
    if len(sol.t_events[1]):
        log.debug("escapes: back on the surface after %.0f s", sol.t_events[1][0])
        return False
    if len(sol.t_events[0]):
        y = sol.y_events[0][0]
        vi = y[3:] + np.cross(body.omega, y[:3])
        e = 0.5 * float(vi @ vi) - gm / float(np.linalg.norm(y[:3]))
        log.debug("escapes: at %.0f radii after %.0f s, energy %.3g m^2/s^2", decisive_radii, sol.t_events[0][0], e)
        return e >= 0.0
    raise RuntimeError(f"escapes: neither back on the surface nor at {decisive_radii:g} radii after "
                       f"t_max={t_max:.4g} s (an orbit?); pass a larger t_max")
