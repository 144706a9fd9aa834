"""Planning that knows about bounces: predicted rest point and spread of planned hops, and a landing penalty.

:func:`plan_rest_points` post-processes a :class:`~hopopt.PlanResult` (or any list of hops): each hop is
settled from its launch with a contact model, optionally with a Monte Carlo over launch errors and
contact parameters. :func:`landing_travel` is a closed-form estimate of the post-contact travel of a
landing (flat ground, uniform gravity) cheap enough to be a planning cost; :func:`landing_penalty`
turns it into one.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .contact import ContactModel, impulse
from .settle import _effective_gravity, settle
from .uncertainty import monte_carlo


@dataclass
class RestPrediction:
    """Where a planned hop's rover comes to rest.

    Attributes
    ----------
    index : int
        Hop number in the plan.
    target : (3,) float [m]
        The hop's planned landing point.
    first_contact : (3,) float [m]
    rest_point : (3,) float [m]
        NaN unless the nominal settle rested.
    travel : float [m]
        |rest point - target|: how far the rover ends from where the plan put it.
    n_contacts : int
    rest_time : float [s]
        From the launch.
    landing_speed, landing_angle : float [m/s, rad]
        At the first contact (angle from the normal).
    estimate : float [m]
        :func:`landing_travel` of the first contact (the cheap planning estimate).
    spread : (2,) float [m]
        1-sigma semi-axes of the Monte Carlo rest points (NaN without a Monte Carlo).
    escape_probability : float
        From the Monte Carlo (NaN without one).
    success : bool
    message : str
    settle : SettleResult
    monte_carlo : TouchdownMonteCarlo or None
    """

    index: int
    target: np.ndarray
    first_contact: np.ndarray
    rest_point: np.ndarray
    travel: float
    n_contacts: int
    rest_time: float
    landing_speed: float
    landing_angle: float
    estimate: float
    spread: np.ndarray
    escape_probability: float
    success: bool
    message: str
    settle: object
    monte_carlo: object = None


def landing_travel(v_in, normal, g_n: float, contact: ContactModel, facet: int = 0, max_bounces: int = 200) -> float:
    """Closed-form post-contact travel [m] of a landing on flat ground in uniform gravity.

    Bounces follow the impact law of ``contact`` (its parameters on ``facet``): bounce ``k`` with
    normal speed ``u_k`` and tangential speed ``w_k`` covers ``2 u_k w_k / g_n``, until the rest
    criterion; then the rover slides ``w^2 / (2 mu g_n)`` (infinite when ``mu = 0`` and ``w > 0``).

    Parameters
    ----------
    v_in : (3,) float [m/s]
        Velocity at contact relative to the surface.
    normal : (3,) float
        Outward unit normal.
    g_n : float [m/s^2]
        Effective gravity into the surface (> 0).
    contact : ContactModel
    facet : int
    """
    e_n, mu, e_t = contact.at(facet)
    n = np.asarray(normal, float)
    v = np.asarray(v_in, float)
    total = 0.0
    for _ in range(max_bounces):
        v, _ = impulse(v, n, e_n, mu, e_t)
        u = float(v @ n)
        w = float(np.linalg.norm(v - u * n))
        if u * u / (2 * g_n) < contact.rest_height or e_n == 0:
            if w == 0:
                return total
            return total + (w * w / (2 * mu * g_n) if mu > 0 else float("inf"))
        total += 2 * u * w / g_n
        v = v - 2 * u * n  # arrive again with the normal component reversed (flat ground)
    return total


def landing_penalty(hop, body, contact: ContactModel, weight: float = 1.0) -> float:
    """``weight * landing_travel`` of a hop's arrival [m times weight]: prefers slower, steeper landings.

    A cost term for ranking hops or paths (e.g. with ``weight`` in m/s per m to add to a delta-v).
    """
    rf = np.asarray(hop.rf, float)
    _, _, f = body.closest_point(rf)
    n = contact.normal(body, rf, int(f))
    g_n = -float(_effective_gravity(body, rf) @ n)
    if g_n <= 0:
        return float("inf")
    return weight * landing_travel(np.asarray(hop.vf, float), n, g_n, contact, int(f))


class LandingPenalty:
    """Planner hop cost [m/s]: ``weight`` [m/s per m] times the closed-form post-contact travel of the arrival.

    Pass it to the EA as ``plan_path(..., method="ea", ea=EAOptions(evolve={"hop_penalty": LandingPenalty(body,
    contact, weight)}))``: every converged hop's cost (its launch speed plus constraint penalties) gets
    :func:`landing_penalty` added, so the search trades delta-v for slower, steeper landings. The travel is
    :func:`landing_travel` at the hop's arrival (``edge.rf``, ``edge.vf``) on ``body`` (flat ground, local
    effective gravity); ``weight = 0`` leaves the costs unchanged.

    Parameters
    ----------
    body : Body
        Body whose mesh normal and effective gravity are used at the arrival point.
    contact : ContactModel, optional
    weight : float [m/s per m]
    """

    def __init__(self, body, contact: ContactModel | None = None, weight: float = 1e-3):
        if not (np.isfinite(weight) and weight >= 0):
            raise ValueError(f"weight = {weight!r}: use a finite weight >= 0 [m/s per m of post-contact travel]")
        self.body = body
        self.contact = contact if contact is not None else ContactModel()
        self.weight = float(weight)
        #: hops priced so far
        self.calls = 0

    def __call__(self, hop) -> float:
        self.calls += 1
        if self.weight == 0:
            return 0.0
        return landing_penalty(hop, self.body, self.contact, self.weight)


def plan_rest_points(plan, body, contact: ContactModel | None = None, *, n_samples: int = 0,
                     speed_sigma: float = 0.0, angle_sigma: float = 0.0, e_n_range=None, mu_range=None,
                     seed=None, executor=None, settle_options: dict | None = None,
                     disturbance=None) -> list[RestPrediction]:
    """Predicted rest point (and, with ``n_samples``, spread) of each hop of a plan.

    Parameters
    ----------
    plan : PlanResult or sequence of HopResult
    body : Body
        Body to settle on (e.g. ``body.exact``).
    contact : ContactModel, optional
    n_samples : int
        Monte Carlo samples per hop (0: nominal only).
    speed_sigma, angle_sigma, e_n_range, mu_range, seed, executor
        See :func:`hopopt.touchdown.monte_carlo` (hop ``i`` uses seed ``seed + i`` when ``seed`` is an int).
    settle_options : dict, optional
    disturbance : optional
        Forces besides gravity the hops fly under (e.g. the plan's ``SearchOptions.disturbance``), each hop on
        its own launch clock (t = 0 at its launch, as :func:`hopopt.solve_hop` flies it).

    Returns
    -------
    list of RestPrediction
    """
    model = contact if contact is not None else ContactModel()
    hops = list(getattr(plan, "hops", plan))
    out = []
    opts = dict(settle_options or {})
    for i, hop in enumerate(hops):
        res = settle(body, hop.r0, hop.v0, contact=model, disturbance=disturbance, **opts)
        fc = res.first_contact
        mc = None
        spread, p_esc = np.full(2, np.nan), float("nan")
        if n_samples:
            mc = monte_carlo(body, hop.r0, hop.v0, contact=model, speed_sigma=speed_sigma, angle_sigma=angle_sigma,
                             e_n_range=e_n_range, mu_range=mu_range, n_samples=n_samples,
                             seed=None if seed is None else int(seed) + i, executor=executor, settle_options=opts,
                             disturbance=disturbance)
            spread, p_esc = mc.rest_semi_axes, mc.escape_probability
        est = float("nan")
        if fc is not None:
            g_n = -float(_effective_gravity(body, fc.point) @ fc.normal)
            est = landing_travel(fc.v_in, fc.normal, g_n, model, fc.facet) if g_n > 0 else float("inf")
        rf = np.asarray(hop.rf, float)
        out.append(RestPrediction(
            index=i, target=rf, first_contact=np.full(3, np.nan) if fc is None else fc.point,
            rest_point=res.rest_point, travel=float(np.linalg.norm(res.rest_point - rf)), n_contacts=res.n_contacts,
            rest_time=res.rest_time, landing_speed=float("nan") if fc is None else fc.speed_in,
            landing_angle=float("nan") if fc is None else fc.angle_in, estimate=est, spread=spread,
            escape_probability=p_esc, success=res.success, message=res.message, settle=res, monte_carlo=mc))
    return out
