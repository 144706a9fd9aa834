"""Hop admissibility and surface points: each rule written once (issue 16).

Every solver and planner asks the same two questions, and this module is the one place that answers them:

* **Is this hop admissible?** :class:`HopLimits` holds the limits (cone, escape criterion, clearance, chord and
  the tolerance bands around them); :meth:`HopLimits.violations` lists what a hop breaks as :class:`Violation`
  records, :meth:`HopLimits.admissible` says whether the list is empty. ``HopResult.violations``,
  ``rrt.Edge.violations`` and the plan's final checks call it (the swarm and the refinement adopt it too).
* **Is this point on the surface?** :func:`surface_point` applies the one off-surface policy (below).

What a hop must provide
-----------------------
Anything with the attributes of :class:`HopLike`: ``r0``, ``rf`` [m], ``v0`` [m/s] (``None`` when no velocity
was found), ``success``, ``message``, ``launch_angle``, ``landing_angle`` [rad] (the paper's cone angles from
the local normals), ``escape_speed`` [m/s] (sqrt(2 U(r0)) on the field that produced ``v0``, or NaN) and
``clearance`` [m]. :class:`hopopt.hop.HopResult` and :class:`hopopt.planning.rrt.Edge` carry all of them. A hop
whose ``escape_speed`` is the limit under another criterion says so in ``escape_criterion`` (default ``"paper"``:
an :class:`~hopopt.planning.rrt.Edge` of a search under ``HopLimits(escape="rotating")`` carries the rotating one).
The angles come with the hop because only its solver knows the normals it used.

The rules (each with its own test in ``tests/test_constraints.py``)
-------------------------------------------------------------------
``hop_solve``
    ``success`` must be true. A hop that did not converge reports only this: its angles, speed and clearance
    describe an arc that does not reach the target.
``escape``
    |v0| < limit + ``speed_tol``, the limit from :func:`hopopt.escape.launch_speed_limit` with the ``escape``
    criterion (``None``: not checked). The hop's own ``escape_speed`` is used when it is finite and its
    ``escape_criterion`` (default ``"paper"``) is this criterion (it is that function's value on the field that
    produced ``v0``); otherwise ``body`` is needed.
    A speed equal to the limit is a violation (zero energy is not bound).
``launch_cone``, ``landing_cone``
    angle <= ``max_cone_deg`` + ``angle_tol_deg``; a NaN angle is a violation.
``clearance``
    clearance > ``min_clearance`` - ``clearance_tol``. **NaN means "not computed"** (``solve_hop(...,
    clearance=False)``, or a search that skipped the surface query): that is a violation too, reported as such
    ("clearance not computed"), because an arc that was never checked against the mesh may pass through it.
    (The swarm used to ignore a NaN clearance and so admit unchecked arcs.) ``require_clearance=False``
    accepts NaN for callers that check the arc another way.
``max_hop``
    chord |rf - r0| <= ``max_chord`` (1 + ``chord_rtol``), when ``max_chord`` is set.

Off-surface points
------------------
A point at distance d from the mesh (``tol`` is the caller's ``surface_tol``):

* d <= :data:`SNAP_SILENT` (5 cm): on the surface; projected onto the mesh silently when ``project``;
* d <= ``tol``: accepted; with ``project`` it is projected and a ``UserWarning`` says by how much;
* d > ``tol``: a ``ValueError`` naming the point, its distance and side and the fix; with ``snap=True``
  it is projected with a warning instead (not for ``snap_inside=False`` points inside the body).

``project=False`` (the hop solver, which flies between the points it is given) never moves a point.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np

from . import _validate as V

__all__ = ["HopLike", "HopLimits", "Violation", "PAPER_LIMITS", "SNAP_SILENT", "surface_point"]

#: points closer than this to the mesh count as surface points and are projected silently [m]
SNAP_SILENT = 0.05

@dataclass(frozen=True)
class Violation:
    """A constraint a hop or path breaks.

    Attributes
    ----------
    name : str
        Constraint family: "hop_solve", "escape", "launch_cone", "landing_cone", "clearance", "max_hop"
        (from :class:`HopLimits`), and the refinement's "continuity", "arrival", "surface", "cone_or_escape".
    hop : int or None
        Hop index (0-based), node index for "surface"; None if global or unknown.
    amount : float
        By how much the limit is exceeded, in ``unit`` (NaN when not measurable, e.g. a clearance not computed).
    unit : str
        "m", "m/s", "deg" or "".
    message : str
        Readable reason; ``str(violation)`` is this message.
    stage : str
        Where it was found: "hop" (a solved hop), or the refinement's "input" / "nlp" (its default, kept from
        ``hopopt.planning.refine.Violation``).
    """

    name: str
    hop: int | None
    amount: float
    unit: str
    message: str
    stage: str = "nlp"

    def __str__(self) -> str:
        return self.message


@runtime_checkable
class HopLike(Protocol):
    """What :class:`HopLimits` reads from a hop (``HopResult``, ``rrt.Edge``, or any object with these)."""

    r0: np.ndarray
    rf: np.ndarray
    v0: np.ndarray | None
    success: bool
    message: str
    launch_angle: float
    landing_angle: float
    escape_speed: float
    clearance: float


def _speed(hop) -> float:
    v0 = getattr(hop, "v0", None)
    return float(np.linalg.norm(v0)) if v0 is not None else float("inf")


@dataclass(frozen=True)
class HopLimits:
    """The admissibility limits of a ballistic hop (defaults: the paper's).

    Parameters
    ----------
    max_cone_deg : float [deg]
        Largest launch and landing angle from the local outward normal, in (0, 90].
    escape : {"paper", "rotating"} or None
        Launch-speed criterion of :func:`hopopt.escape.launch_speed_limit`; None: speed not limited.
    min_clearance : float [m]
        The arc must stay more than this above the mesh away from its ends.
    max_chord : float [m], optional
        Largest hop chord |rf - r0| (a plan's ``max_hop``); None: not limited.
    angle_tol_deg : float [deg]
        Tolerance band added to ``max_cone_deg`` (e.g. an optimiser's round-off), >= 0.
    speed_tol : float [m/s]
        Tolerance band added to the escape limit, >= 0.
    clearance_tol : float [m]
        Tolerance band subtracted from ``min_clearance``, >= 0.
    chord_rtol : float
        Relative tolerance of the chord limit, >= 0.
    require_clearance : bool
        A NaN (not computed) clearance is a violation (default; see the module docstring).
    """

    max_cone_deg: float = 45.0
    escape: str | None = "paper"
    min_clearance: float = 0.0
    max_chord: float | None = None
    angle_tol_deg: float = 0.0
    speed_tol: float = 0.0
    clearance_tol: float = 0.0
    chord_rtol: float = 1e-9
    require_clearance: bool = True

    def __post_init__(self):
        from .escape import CRITERIA

        set_ = object.__setattr__
        set_(self, "max_cone_deg", V.in_range(self.max_cone_deg, "max_cone_deg", 0.0, 90.0, "deg", low_open=True))
        if self.escape is not None:
            set_(self, "escape", V.choice(self.escape, "escape", CRITERIA))
        set_(self, "min_clearance", V.real(self.min_clearance, "min_clearance", "m"))
        set_(self, "max_chord", V.optional(V.positive, self.max_chord, "max_chord", "m"))
        for name, unit in (("angle_tol_deg", "deg"), ("speed_tol", "m/s"), ("clearance_tol", "m"),
                           ("chord_rtol", "")):
            set_(self, name, V.nonnegative(getattr(self, name), name, unit))
        set_(self, "require_clearance", V.boolean(self.require_clearance, "require_clearance"))

    # ---------------------------------------------------------------- derived limits
    @property
    def max_cone(self) -> float:
        """``max_cone_deg`` in radians (without the tolerance band) [rad]."""
        return math.radians(self.max_cone_deg)

    @property
    def cone_limit(self) -> float:
        """Largest admitted cone angle, tolerance band included [rad]."""
        return math.radians(self.max_cone_deg + self.angle_tol_deg)

    def speed_limit(self, hop, body=None) -> float:
        """Launch-speed limit [m/s] of ``hop`` under ``escape`` (inf when ``escape`` is None).

        The hop's finite ``escape_speed`` is used when its ``escape_criterion`` (default ``"paper"``) is
        ``escape``; otherwise (another criterion, or a hop without one) :func:`hopopt.escape.launch_speed_limit`
        is evaluated on ``body``.
        """
        if self.escape is None:
            return float("inf")
        ve = getattr(hop, "escape_speed", None)
        if getattr(hop, "escape_criterion", "paper") == self.escape and ve is not None and np.isfinite(ve):
            return float(ve)
        if body is None:
            raise ValueError(f"HopLimits(escape={self.escape!r}) needs body= to evaluate the launch-speed limit "
                             "of a hop without a finite escape_speed")
        from .escape import launch_speed_limit

        v0 = getattr(hop, "v0", None)
        return float(launch_speed_limit(body, np.asarray(hop.r0, float), v0, self.escape))

    # ---------------------------------------------------------------- the rules
    def violations(self, hop, body=None, *, index: int | None = None, stage: str = "hop") -> list[Violation]:
        """What ``hop`` breaks (empty when it is admissible); see the module docstring for each rule.

        Parameters
        ----------
        hop : HopLike
        body : Body, optional
            Needed only for an ``escape`` criterion the hop's ``escape_speed`` does not answer.
        index : int, optional
            Hop index: stored in ``Violation.hop`` and prefixed to the messages ("hop 3: ...").
        stage : str
            ``Violation.stage`` of the records.
        """
        pre = "" if index is None else f"hop {index}: "

        def v(name, amount, unit, text):
            return Violation(name, index, float(amount), unit, pre + text, stage)

        if not hop.success:
            return [v("hop_solve", float("nan"), "", f"not converged: {hop.message}")]
        out = []
        speed = _speed(hop)
        if self.escape is not None:
            ve = self.speed_limit(hop, body)
            if not speed < ve + self.speed_tol:
                out.append(v("escape", speed - ve, "m/s",
                             f"launch speed {speed:.4g} m/s >= escape speed {ve:.4g} m/s"))
        lim = self.cone_limit
        for name, a in (("launch", hop.launch_angle), ("landing", hop.landing_angle)):
            if not a <= lim:
                out.append(v(f"{name}_cone", math.degrees(a) - self.max_cone_deg, "deg",
                             f"{name} angle {math.degrees(a):.1f} deg > {self.max_cone_deg:g} deg"))
        c = float(hop.clearance)
        if math.isnan(c):
            if self.require_clearance:
                out.append(v("clearance", float("nan"), "m", "clearance not computed: the arc was not checked "
                                                           "against the mesh (solve with clearance=True)"))
        elif not c > self.min_clearance - self.clearance_tol:
            if self.min_clearance == 0.0:
                text = f"arc passes through the body (clearance {c:.3g} m)"
            else:
                text = f"clearance {c:.3g} m <= min_clearance {self.min_clearance:g} m"
            out.append(v("clearance", self.min_clearance - c, "m", text))
        if self.max_chord is not None:
            chord = float(np.linalg.norm(np.asarray(hop.rf, float) - np.asarray(hop.r0, float)))
            if chord > self.max_chord * (1 + self.chord_rtol):
                out.append(v("max_hop", chord - self.max_chord, "m",
                             f"chord {chord:.2f} m > max_hop {self.max_chord:g} m"))
        return out

    def admissible(self, hop, body=None) -> bool:
        """True when :meth:`violations` is empty."""
        return not self.violations(hop, body)


#: the paper's limits: cones 45 deg, speed below sqrt(2 U), positive clearance, no chord limit
PAPER_LIMITS = HopLimits()


# -------------------------------------------------------------------- surface points
def surface_point(body, p, name: str, *, tol: float, snap: bool = False, project: bool = True,
                  snap_inside: bool = True, stacklevel: int = 2) -> np.ndarray:
    """Apply the off-surface policy (module docstring) to point ``p``; the point to use (3,) [m].

    Parameters
    ----------
    body : Body
    p : (3,) float [m]
        A finite point (validated by the caller).
    name : str
        Argument name for messages ("start", "waypoints[1]", ...).
    tol : float [m]
        The caller's ``surface_tol``.
    snap : bool
        Project points beyond ``tol`` (with a warning) instead of raising.
    project : bool
        Return the projection onto the mesh (False: the point itself, never moved; ``snap`` must be False).
    snap_inside : bool
        With ``snap``, also project points more than ``tol`` inside the body (False: those raise).
    stacklevel : int
        Of the warning, counted from the caller of this function.

    Raises
    ------
    ValueError
        The point lies more than ``tol`` from the mesh (and is not snapped).
    """
    p = np.asarray(p, dtype=float)
    if not project:
        if snap:
            raise ValueError("surface_point: snap=True needs project=True")
        h = float(body.surface.signed_height(p[None])[0][0])
        if abs(h) > tol:
            side = "inside" if h < 0 else "above"
            raise ValueError(f"{name}={p.round(3).tolist()} is {abs(h):.3g} m {side} the surface "
                             f"(surface_tol={tol:g} m): pass a surface point, e.g. body.closest_point({name})[0]")
        return p
    q, d, _ = body.closest_point(p)
    d = float(d)
    q = np.asarray(q, float)
    if d <= SNAP_SILENT:
        return q
    h = float(body.signed_height(p))
    side = "inside" if h < 0 else "above"
    if not snap_inside and h < -tol:
        raise ValueError(f"{name}={np.round(p, 3).tolist()} is {d:.3g} m inside {body.name} (surface_tol="
                         f"{tol:g} m): it must be a surface point (snap does not move points inside the body); the "
                         f"nearest one is {np.round(q, 3).tolist()}")
    if d > tol and not snap:
        raise ValueError(f"{name}={np.round(p, 3).tolist()} is {d:.3g} m {side} the surface of {body.name} "
                         f"(surface_tol={tol:g} m): pass a surface point, raise surface_tol, or use "
                         f"snap=True to move it to the nearest surface point")
    warnings.warn(f"{name}={np.round(p, 3).tolist()} is {d:.3g} m {side} the surface; snapped to the nearest "
                  f"surface point {np.round(q, 3).tolist()}", UserWarning, stacklevel=stacklevel + 1)
    return q
