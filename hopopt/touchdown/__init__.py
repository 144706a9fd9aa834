"""Touchdown: bounces, settling and landing uncertainty on a polyhedral body.

- :class:`ContactModel` and :func:`impulse`: the impact law (normal restitution, Coulomb friction or
  tangential restitution, facet or smoothed normals, per-facet parameters) and the rest criterion.
- :func:`settle` -> :class:`SettleResult`: repeated arcs until rest, escape or budget.
- :func:`first_contact_covariance` -> :class:`LinearCovariance`: the first-contact ellipse from the STM.
- :func:`monte_carlo` -> :class:`TouchdownMonteCarlo`: seeded first-contact and rest-point scatter over
  launch errors and contact parameters on any executor.
- :func:`plan_rest_points`: predicted rest point and spread of each hop of a plan;
  :func:`landing_penalty`: a cost that prefers slow, steep landings; :class:`LandingPenalty`: the same as
  the EA's ``hop_penalty`` hook of :func:`hopopt.plan_path`; ``PlanResult.rest_points``.
- :mod:`hopopt.touchdown.plot`: bounce sequence and rest-density plots.
"""

from __future__ import annotations

from .contact import ContactModel, impulse
from .planning import LandingPenalty, RestPrediction, landing_penalty, landing_travel, plan_rest_points
from .settle import Contact, SettleResult, SlideOptions, settle, settle_hop
from .uncertainty import (
                          LinearCovariance,
                          MonteCarloOptions,
                          TouchdownMonteCarlo,
                          first_contact_covariance,
                          launch_covariance,
                          monte_carlo,
                          surface_lonlat,
)

__all__ = ["Contact", "ContactModel", "LandingPenalty", "LinearCovariance", "MonteCarloOptions", "SettleResult",
           "SlideOptions", "TouchdownMonteCarlo", "RestPrediction", "first_contact_covariance", "impulse",
           "landing_penalty", "landing_travel", "launch_covariance", "monte_carlo", "plan_rest_points", "settle",
           "settle_hop", "surface_lonlat"]
