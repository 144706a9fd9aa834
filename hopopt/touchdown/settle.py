"""Repeated ballistic arcs and contacts until the rover rests, escapes or runs out of budget.

The rest criterion (one rule, documented in :class:`~hopopt.touchdown.ContactModel`): bouncing ends
at the first contact whose rebound apex, predicted in the local effective gravity (gravity plus
centrifugal, along the contact normal) as ``(v_out . n)^2 / (2 g_n)``, is below
``contact.rest_height``. The remaining infinitely many smaller bounces take the closed-form time
``2 (v_out . n) / (g_n (1 - e_n))`` (a geometric series in uniform gravity, the ``tail_time``), and
then a **sliding phase** moves the rover along the surface with the tangential rebound velocity,
under local effective gravity, Coriolis and Coulomb friction ``mu N``, until it stops where static
friction holds (``|g_t| <= mu g_n``, i.e. ``tan(slope) <= mu``). The rover rests at the end of the
sliding phase; ``rest_time`` = time of that contact + ``tail_time`` + ``slide_time``.

Disturbance forces (``disturbance=``, :mod:`hopopt.dynamics.forces`: a binary's primary, solar radiation
pressure, ...) act on every flight and in the sliding phase, and enter the local effective gravity of the rest
criterion. They are read on settle's clock: at settle time ``t`` the force is ``force(t, r, v)``, each flight
chunk propagated with the forces moved to its own start (:meth:`~hopopt.dynamics.forces.Force.at_time`), so a
force that turns with time (SRP, a primary spinning in the frame) is continuous across chunks and bounces.

Escape: a flight that finds no contact is continued in chunks of doubling length; it is reported
as escaped when it leaves ``escape_radius`` or, beyond twice the body's radius, recedes with
non-negative inertial energy ``|v + w x r|^2 / 2 - U(r)``.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field

import numpy as np

from .. import _validate as V
from ..dynamics import ImpactSearch, Trajectory, eom, jacobi_constant, locate_impact, propagate
from ..dynamics import forces as F
from .contact import ContactModel, impulse

log = logging.getLogger(__name__)

#: default time budget of a settle [s] (3.5 days)
MAX_TIME = 3.0e5
#: escape radius in body radii (as hopopt.campaigns)
ESCAPE_RADII = 10.0
#: speed below which a sliding rover counts as stopped [m/s]
STOP_SPEED = 1e-5
#: largest sliding step [s]
SLIDE_DT_MAX = 5.0
#: samples per arc for the apex height and the path length
ARC_SAMPLES = 17


@dataclass
class Contact:
    """One impact of the bounce sequence (body frame, velocities relative to the rotating surface).

    Attributes
    ----------
    time : float [s]
    point : (3,) float [m]
    facet : int
    normal : (3,) float
        Outward unit contact normal used by the impact law.
    v_in, v_out : (3,) float [m/s]
    regime : str
        "stick", "slip", "frictionless" (see :func:`hopopt.touchdown.contact.impulse`).
    e_n, mu, e_t : float
        Parameters on this facet.
    apex_height : float [m]
        Highest point above the surface of the arc that ended at this contact.
    jacobi_in, jacobi_out : float [m^2/s^2]
        Jacobi integral before and after (never larger after).
    rest : bool
        This contact met the rest criterion (bouncing ended here).
    """

    time: float
    point: np.ndarray
    facet: int
    normal: np.ndarray
    v_in: np.ndarray
    v_out: np.ndarray
    regime: str
    e_n: float
    mu: float
    e_t: float
    apex_height: float
    jacobi_in: float
    jacobi_out: float
    rest: bool = False

    @property
    def speed_in(self) -> float:
        """|v_in| [m/s]."""
        return float(np.linalg.norm(self.v_in))

    @property
    def speed_out(self) -> float:
        """|v_out| [m/s]."""
        return float(np.linalg.norm(self.v_out))

    @property
    def angle_in(self) -> float:
        """Angle of -v_in from the normal [rad] (0: straight down)."""
        return float(np.arccos(np.clip(-self.v_in @ self.normal / max(self.speed_in, 1e-300), -1, 1)))

    @property
    def angle_out(self) -> float:
        """Angle of v_out from the normal [rad]."""
        return float(np.arccos(np.clip(self.v_out @ self.normal / max(self.speed_out, 1e-300), -1, 1)))


@dataclass
class SettleResult:
    """Where and when a rover comes to rest after a ballistic arc (body frame, SI units).

    Attributes
    ----------
    contacts : list of Contact
    arcs : list of (float, Trajectory)
        Start time [s] and arc of every ballistic flight segment.
    status : {"rest", "escaped", "budget", "failed"}
    success : bool
        ``status == "rest"``.
    escaped : bool
    message : str
    rest_point : (3,) float [m]
        NaN unless at rest.
    rest_facet : int
        -1 unless at rest.
    rest_time : float [s]
        NaN unless at rest (includes ``tail_time`` and ``slide_time``).
    tail_time : float [s]
        Closed-form duration of the bounces below the rest criterion.
    slide_time, slide_distance : float [s, m]
    slide_path : (k, 3) float [m]
        Points of the sliding phase (empty if none).
    path_length : float [m]
        Length of all arcs plus the sliding distance.
    t0 : float [s]
    contact : ContactModel
    gravity_evaluations, nfev : int
    wall_time : float [s]
    first_arc_wall_time : float [s]
        Wall time of the first flight (the cost of "first contact" alone).
    """

    contacts: list
    arcs: list
    status: str
    success: bool
    escaped: bool
    message: str
    rest_point: np.ndarray
    rest_facet: int
    rest_time: float
    tail_time: float
    slide_time: float
    slide_distance: float
    slide_path: np.ndarray
    path_length: float
    t0: float
    contact: ContactModel
    gravity_evaluations: int
    nfev: int
    wall_time: float
    first_arc_wall_time: float
    slide_times: np.ndarray = field(default_factory=lambda: np.empty(0))

    @property
    def n_contacts(self) -> int:
        """Resolved contacts (the last one met the rest criterion when at rest)."""
        return len(self.contacts)

    @property
    def first_contact(self) -> Contact | None:
        """The first impact (or None)."""
        return self.contacts[0] if self.contacts else None

    @property
    def travel(self) -> float:
        """Surface distance [m] from the first contact to the rest point (NaN if not at rest or no contact)."""
        if not self.contacts or not self.success:
            return float("nan")
        return float(np.linalg.norm(self.rest_point - self.contacts[0].point))

    def sample(self, n_per_arc: int = 100) -> tuple[np.ndarray, np.ndarray]:
        """Times (k,) [s] and positions (k, 3) [m] along the whole sequence (arcs, then sliding)."""
        ts, ps = [], []
        for t0, tr in self.arcs:
            tt = np.linspace(tr.t[0], tr.t[-1], n_per_arc)
            ts.append(t0 + tt)
            ps.append(tr.positions_at(tt))
        if len(self.slide_path):
            ts.append(self.slide_times)
            ps.append(self.slide_path)
        return np.concatenate(ts), np.vstack(ps)

    def plot(self, body, **kw):
        """3-D path with contact markers and height above the surface vs time; see :func:`plot_settle`."""
        from .plot import plot_settle
        return plot_settle(self, body, **kw)


def _effective_gravity(body, r: np.ndarray, forces=(), t: float = 0.0) -> np.ndarray:
    """Gravity plus centrifugal acceleration (3,) [m/s^2] at rest in the rotating frame (plus ``forces`` at ``t``)."""
    w2 = body.spin_rate ** 2
    g = body.acceleration(r) + w2 * np.array([r[0], r[1], 0.0])
    return g + F.total(forces, t, r, np.zeros(3)) if forces else g


def _arc_apex_length(body, tr: Trajectory, t_end: float) -> tuple[float, float]:
    """Highest signed height (sampled, refined by a parabola through the best sample and its neighbours) [m]
    and the polyline length [m] of an arc up to ``t_end``."""
    ts = np.linspace(tr.t[0], t_end, ARC_SAMPLES)
    p = tr.positions_at(ts)
    h = body.signed_height(p)
    k = int(np.argmax(h))
    top = float(h[k])
    if 0 < k < len(h) - 1:
        a, b, c = h[k - 1], h[k], h[k + 1]
        den = a - 2 * b + c
        if den < 0:
            top = float(b - 0.125 * (c - a) ** 2 / den)
    return top, float(np.linalg.norm(np.diff(p, axis=0), axis=1).sum())


def _slide(body, model: ContactModel, p, f, v, t, t_end, max_steps, ds, forces=()):
    """Sliding phase: (status, point, facet, velocity, time, path (k, 3), times (k,), distance)."""
    path, times = [p.copy()], [t]
    dist = 0.0
    for _ in range(max_steps):
        n = model.normal(body, p, f)
        g = eom.acceleration(p, v, body.acceleration(p), body.spin_rate)  # gravity, centrifugal and Coriolis
        if forces:
            g = g + F.total(forces, t, p, v)
        gn = float(g @ n)
        v = v - (v @ n) * n
        if gn >= 0:
            return "liftoff", p, f, v, t, np.array(path), np.array(times), dist
        N = -gn
        gt = g - gn * n
        sgt = float(np.linalg.norm(gt))
        mu = model.at(f)[1]
        speed = float(np.linalg.norm(v))
        if speed < STOP_SPEED:
            if sgt <= mu * N:
                return "rest", p, f, np.zeros(3), t, np.array(path), np.array(times), dist
            a = gt * (1.0 - mu * N / sgt)
            dt = min(SLIDE_DT_MAX, np.sqrt(2.0 * ds / float(np.linalg.norm(a))))
            v_new = a * dt
        else:
            a = gt - mu * N * v / speed
            dt = min(SLIDE_DT_MAX, ds / speed)
            v_new = v + a * dt
            if sgt <= mu * N and v_new @ v <= 0:  # friction stops it within this step
                along = -float(a @ v) / speed
                dt = speed / along if along > 0 else dt
                v_new = np.zeros(3)
        if t + dt > t_end:
            return "budget", p, f, v, t, np.array(path), np.array(times), dist
        step = 0.5 * (v + v_new) * dt
        q, _, fq = body.surface.closest((p + step)[None])
        dist += float(np.linalg.norm(q[0] - p))
        p, f, t = q[0], int(fq[0]), t + dt
        nn = model.normal(body, p, f)
        vt = v_new - (v_new @ nn) * nn
        s = float(np.linalg.norm(vt))
        v = vt * (float(np.linalg.norm(v_new)) / s) if s > 0 else vt  # follow the surface, keep the speed
        path.append(p.copy())
        times.append(t)
    return "budget", p, f, v, t, np.array(path), np.array(times), dist


@dataclass(frozen=True)
class SlideOptions:
    """The sliding phase of :func:`settle` (after the last bounce that meets the rest criterion).

    Attributes
    ----------
    enabled : bool
        Run it (else the rover rests at the last contact, ``slide_time`` 0).
    step : float [m]
        Distance per sliding step (the rest point is resolved to about this).
    max_steps : int
        Budget of sliding steps.
    """

    enabled: bool = True
    step: float = 0.1
    max_steps: int = 20000

    def __post_init__(self):
        object.__setattr__(self, "enabled", V.boolean(self.enabled, "SlideOptions.enabled"))
        object.__setattr__(self, "step", V.positive(self.step, "SlideOptions.step", "m"))
        object.__setattr__(self, "max_steps", V.positive_int(self.max_steps, "SlideOptions.max_steps"))


#: old settle keyword -> SlideOptions field
_SLIDE_MOVED = {"max_slide_steps": "max_steps", "slide_step": "step"}


def _slide_options(slide, deprecated: dict) -> SlideOptions:
    """``slide`` (a bool or SlideOptions) with the deprecated ``max_slide_steps`` / ``slide_step`` folded in."""
    import dataclasses
    import warnings

    unknown = sorted(set(deprecated) - set(_SLIDE_MOVED))
    if unknown:
        raise TypeError(f"settle() got unexpected keyword argument(s) {unknown}")
    if isinstance(slide, SlideOptions):
        out = slide
    elif isinstance(slide, (bool, np.bool_)):
        out = SlideOptions(enabled=bool(slide))
    else:
        raise ValueError(f"slide must be True, False or a hopopt.touchdown.SlideOptions, got {slide!r}")
    for old, value in deprecated.items():
        new = _SLIDE_MOVED[old]
        warnings.warn(f"settle({old}=...) is deprecated, use settle(..., slide=SlideOptions({new}=...))",
                      DeprecationWarning, stacklevel=3)
        out = dataclasses.replace(out, **{new: value})
    return out


def _disturbance(disturbance, body) -> tuple:
    """The forces of ``disturbance`` (checked against ``body``), as :func:`hopopt.dynamics.propagate` takes it."""
    try:
        fs = F.as_forces(disturbance)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"disturbance: {exc}") from None
    for f in fs:
        f.check(body)
    return fs


@dataclass
class _Run:
    """Mutable state of one :func:`settle` (the current flight start, what has been found so far)."""

    body: object
    model: ContactModel
    t0: float
    t_end: float
    max_time: float
    esc_r: float
    rtol: float
    forces: tuple
    cur_r: np.ndarray
    cur_v: np.ndarray
    cur_t: float
    contacts: list = field(default_factory=list)
    arcs: list = field(default_factory=list)
    nev: int = 0
    nfev: int = 0
    first_wall: float | None = None
    length: float = 0.0
    status: str = "budget"
    msg: str = ""
    rest: dict = field(default_factory=lambda: dict(point=np.full(3, np.nan), facet=-1, time=float("nan"), tail=0.0,
                                                    slide_t=0.0, slide_d=0.0, path=np.empty((0, 3)),
                                                    times=np.empty(0)))


def _flight_start(s: _Run):
    """Surface point below the start, predicted fall time and apex, and whether the rover starts in contact."""
    body, model = s.body, s.model
    q, _, fq = body.surface.closest(s.cur_r[None])
    n0 = model.normal(body, q[0], int(fq[0]))
    g0 = _effective_gravity(body, q[0], s.forces, s.cur_t)
    gn = -float(g0 @ n0)
    hh = max(float(body.signed_height(s.cur_r)), 0.0)
    vn = float(s.cur_v @ n0)
    if gn > 0:
        t_pred = (vn + np.sqrt(vn * vn + 2 * gn * hh)) / gn
        apex = hh + max(vn, 0.0) ** 2 / (2 * gn)
    else:
        t_pred, apex = s.t_end - s.cur_t, body.radius
    # in contact: moving into the surface, or resting on it while effective gravity presses it down
    on_surface = float(body.signed_height(s.cur_r)) < 1e-9 * body.radius and (vn < 0 or (vn <= 0 and gn > 0))
    return q[0], int(fq[0]), t_pred, apex, on_surface


def _flight(s: _Run):
    """One flight: propagate in chunks until an impact, an escape or the budget. (hit or None, on_surface)."""
    body = s.body
    q, fq, t_pred, apex, on_surface = _flight_start(s)
    liftoff = min(0.05, 0.25 * apex)
    spacing = min(0.5, max(1e-4, apex / 8))
    chunk = max(1.5 * t_pred, 1e-3)
    w0 = time.perf_counter()
    hit = (0.0, q, fq) if on_surface else None  # starting in contact: an impact now (or, at rest, sliding)
    while not on_surface:
        remaining = s.t_end - s.cur_t
        if remaining <= 0:
            s.msg = f"budget: max_time={s.max_time:g} s reached in flight"
            break
        tr = propagate(body, s.cur_r, s.cur_v, min(chunk, remaining), rtol=s.rtol,
                       stop_at_impact=ImpactSearch(spacing=spacing, liftoff_height=liftoff),
                       **({"disturbance": list(F.at_time(s.forces, s.cur_t))} if s.forces else {}))
        s.nev, s.nfev = s.nev + tr.gravity_evaluations, s.nfev + tr.nfev
        if not tr.success:
            s.status, s.msg = "failed", f"integrator failed at t = {s.cur_t:.6g} s: {tr.message}"
            break
        s.arcs.append((s.cur_t, tr))
        if tr.impact_time is None and body.signed_height(tr.final_state[:3]) < 0 and not _relocate(s, tr, spacing):
            break
        if tr.impact_time is not None:
            hit = (tr.impact_time, np.asarray(tr.impact_point, float), int(tr.impact_facet))
            break
        _, seg = _arc_apex_length(body, tr, tr.t[-1])
        s.length += seg
        s.cur_t += float(tr.t[-1])
        s.cur_r, s.cur_v = tr.final_state[:3].copy(), tr.final_state[3:].copy()
        if _escaped(s):
            break
        liftoff = min(liftoff, 0.5 * max(float(body.signed_height(s.cur_r)), 0.0))
        chunk *= 2.0
    if s.first_wall is None:
        s.first_wall = time.perf_counter() - w0
    return hit, on_surface


def _relocate(s: _Run, tr, spacing: float) -> bool:
    """The arc rose less than the lift-off height and came back in: search again from its start (False: failed)."""
    hit = locate_impact(s.body, tr, spacing=spacing / 4, liftoff_height=0.0)
    if hit is None:
        s.status, s.msg = "failed", (f"rebound at t = {s.cur_t:.6g} s went into the body without a located "
                                     "contact (a concave crease finer than the impact search)")
        return False
    ti = hit[0]
    tr.impact_time, tr.impact_point, tr.impact_facet = hit
    keep = tr.t < ti
    tr.t = np.append(tr.t[keep], ti)
    tr.states = np.vstack([tr.states[keep], tr.state_at(ti)])
    return True


def _escaped(s: _Run) -> bool:
    """Beyond the escape radius, or receding with non-negative inertial energy beyond twice the radius."""
    body = s.body
    d = s.cur_r - body.center_of_mass
    dist = float(np.linalg.norm(d))
    vi = s.cur_v + np.cross(body.omega, s.cur_r)
    energy = 0.5 * float(vi @ vi) - float(body.potential(s.cur_r))
    if dist > s.esc_r or (energy >= 0 and float(d @ vi) > 0 and dist > 2 * body.radius):
        s.status, s.msg = "escaped", (f"escaped: {dist:.4g} m from the centre of mass at t = {s.cur_t:.6g} s, "
                                      f"inertial energy {energy:.3g} m^2/s^2"
                                      + (f", after {len(s.contacts)} contacts" if s.contacts else ""))
        return True
    return False


def _impact(s: _Run, hit, on_surface: bool) -> Contact:
    """Resolve the contact ``hit`` = (arc time, point, facet) with the impact law; appended to ``s.contacts``."""
    body, model = s.body, s.model
    ti, pi, fi = hit
    if on_surface:
        apex_h, v_in = 0.0, s.cur_v.copy()
    else:
        t0_arc, tr = s.arcs[-1]
        apex_h, seg = _arc_apex_length(body, tr, ti)
        s.length += seg
        s.cur_t = t0_arc + ti
        v_in = tr.state_at(ti)[3:]
    n = model.normal(body, pi, fi)
    if v_in @ n >= 0 and not on_surface:  # a smoothed normal that the arc crosses "from below": use the facet's
        n = np.asarray(body.mesh.face_normals[fi], float)
    e_n, mu, e_t = model.at(fi)
    v_out, regime = impulse(v_in, n, e_n, mu, e_t)
    jac = jacobi_constant(body, np.array([np.r_[pi, v_in], np.r_[pi, v_out]]), _conservative(s.forces, pi))
    c = Contact(time=s.cur_t, point=pi, facet=fi, normal=n, v_in=v_in, v_out=v_out, regime=regime, e_n=e_n,
                mu=mu, e_t=e_t, apex_height=apex_h, jacobi_in=float(jac[0]), jacobi_out=float(jac[1]))
    s.contacts.append(c)
    return c


def _conservative(forces, r) -> tuple:
    """``forces`` when every one has a potential (then in the contacts' Jacobi integral), else () (the body's)."""
    return forces if forces and F.total_potential(forces, 0.0, r) is not None else ()


def _after_contact(s: _Run, c: Contact, slide: SlideOptions) -> str:
    """Rest criterion, tail and sliding phase after contact ``c``: "bounce", "liftoff" or "done"."""
    body, model = s.body, s.model
    pi, fi, n, v_out, e_n = c.point, c.facet, c.normal, c.v_out, c.e_n
    gn = -float(_effective_gravity(body, pi, s.forces, s.cur_t) @ n)
    vn_out = float(v_out @ n)
    if not (gn > 0 and e_n < 1 and vn_out * vn_out / (2 * gn) < model.rest_height):
        return "bounce"
    c.rest = True
    tail = 2.0 * vn_out / (gn * (1.0 - e_n))
    vt = v_out - vn_out * n
    t_tail = s.cur_t + tail
    if slide.enabled:
        st, p, f, vel, ts, path, times, sd = _slide(body, model, pi, fi, vt, t_tail, s.t_end, slide.max_steps,
                                                    slide.step, s.forces)
    else:
        st, p, f, vel, ts, path, times, sd = ("rest", pi, fi, np.zeros(3), t_tail, pi[None], np.array([t_tail]), 0.0)
    s.rest.update(tail=tail, slide_t=ts - t_tail, slide_d=sd, path=path, times=times)
    s.length += sd
    if st == "rest":
        s.status = "rest"
        s.rest.update(point=p, facet=f, time=ts)
        s.msg = (f"at rest after {len(s.contacts)} contacts at t = {ts:.6g} s ({ts - s.t0:.4g} s after the start; "
                 f"tail {tail:.3g} s, sliding {ts - s.cur_t - tail:.3g} s over {sd:.3g} m)")
    elif st == "liftoff":
        s.cur_r, s.cur_v, s.cur_t = p, vel, ts
        return "liftoff"
    else:
        s.msg = f"budget: sliding did not stop within max_time or {slide.max_steps} steps ({sd:.3g} m slid)"
    return "done"


def settle(body, r, v, t: float = 0.0, *, contact: ContactModel | None = None, disturbance=None,
           max_time: float = MAX_TIME, max_contacts: int = 200, escape_radius: float | None = None,
           rtol: float = 1e-10, slide: bool | SlideOptions = True, **deprecated) -> SettleResult:
    """Follow a rover from ``(r, v)`` through its bounces until it rests, escapes or runs out of budget.

    Parameters
    ----------
    body : Body
        Its field (exact, fast, point mass) propagates the arcs; its mesh gives the contacts.
    r : (3,) float [m]
        Start (on or above the surface).
    v : (3,) float [m/s]
        Velocity relative to the rotating surface.
    t : float [s]
        Start time (contact and rest times are on this clock, and so are the disturbance forces).
    contact : ContactModel, optional
        Impact law and rest criterion (default ``ContactModel()``: e_n 0.5, mu 0.5, rest below 2 cm).
    disturbance : Force, sequence of Force, callable, (3,) float [m/s^2] or PPoly, optional
        Forces besides the body's gravity (:mod:`hopopt.dynamics.forces`), as :func:`hopopt.dynamics.propagate`
        takes them, read on this function's clock (module docstring): in every flight, the sliding phase and
        the rest criterion's effective gravity.
    max_time : float [s]
        Budget from ``t``.
    max_contacts : int
        Budget of resolved contacts.
    escape_radius : float [m], optional
        Default 10 body radii.
    rtol : float
        Propagation tolerance.
    slide : bool or SlideOptions
        Run the sliding phase (else rest at the last contact, ``slide_time`` 0); a :class:`SlideOptions` also
        sets its step [m] and step budget.
    **deprecated
        ``max_slide_steps``, ``slide_step`` (now ``slide=SlideOptions(max_steps=..., step=...)``) still work for
        one release, each with a ``DeprecationWarning``.

    Returns
    -------
    SettleResult
        ``status`` "rest", "escaped", "budget" (time, contacts or sliding steps) or "failed" (integrator).

    Raises
    ------
    ValueError
        Bad arguments, ``r`` inside the body, per-facet parameters that do not match the mesh.
    """
    t_start = time.perf_counter()
    slide = _slide_options(slide, deprecated)
    V.body(body, "body")
    r = V.vector3(r, "r")
    v = V.vector3(v, "v", "m/s")
    t = V.real(t, "t", "s")
    model = (contact if contact is not None else ContactModel())
    if not isinstance(model, ContactModel):
        raise ValueError(f"contact must be a hopopt.touchdown.ContactModel, got {type(model).__name__}")
    model.check(body)
    max_time = V.positive(max_time, "max_time", "s")
    max_contacts = V.positive_int(max_contacts, "max_contacts")
    esc_r = ESCAPE_RADII * body.radius if escape_radius is None else V.positive(escape_radius, "escape_radius", "m")
    forces = _disturbance(disturbance, body)
    h0 = body.signed_height(r)
    if h0 < -1e-6 * body.radius:
        raise ValueError(f"r = {np.round(r, 3).tolist()} m is {-h0:.3g} m inside the body: start on or above the "
                         "surface (e.g. body.closest_point(r)[0])")
    s = _Run(body=body, model=model, t0=t, t_end=t + max_time, max_time=max_time, esc_r=esc_r, rtol=rtol,
             forces=forces, cur_r=r.copy(), cur_v=v.copy(), cur_t=t)
    while s.status == "budget" and not s.msg:
        if len(s.contacts) >= max_contacts:
            s.msg = f"budget: {max_contacts} contacts without coming to rest"
            break
        hit, on_surface = _flight(s)
        if hit is None:
            break
        c = _impact(s, hit, on_surface)
        step = _after_contact(s, c, slide)
        if step == "liftoff":
            continue
        if step == "done":
            break
        s.cur_r, s.cur_v = c.point, c.v_out
    success = s.status == "rest"
    if s.status == "budget" and not s.msg:
        s.msg = "budget exhausted"
    (log.debug if success else log.info)("settle: %s", s.msg)
    rest = s.rest
    return SettleResult(
        contacts=s.contacts, arcs=s.arcs, status=s.status, success=success, escaped=s.status == "escaped",
        message=s.msg, rest_point=np.asarray(rest["point"], float), rest_facet=int(rest["facet"]),
        rest_time=float(rest["time"]), tail_time=float(rest["tail"]), slide_time=float(rest["slide_t"]),
        slide_distance=float(rest["slide_d"]), slide_path=rest["path"], slide_times=rest["times"],
        path_length=float(s.length), t0=float(t), contact=model, gravity_evaluations=int(s.nev), nfev=int(s.nfev),
        wall_time=time.perf_counter() - t_start, first_arc_wall_time=float(s.first_wall or 0.0))


def settle_hop(hop, contact: ContactModel | None = None, *, body=None, **options) -> SettleResult:
    """:func:`settle` from a hop's launch state (``hop.r0``, ``hop.v0``) on ``body`` (default the hop's own).

    The first contact is found by propagation, not assumed at ``hop.rf``: a hop solved on the fast field
    lands on the exact one off ``rf`` by the field's error. A hop solved under forces (``solve_hop(...,
    disturbance=...)``) settles under them with ``disturbance=`` (the launch at t = 0, as the hop was solved).
    """
    b = body if body is not None else getattr(hop, "_body", None)
    if b is None:
        raise ValueError("body is required for a hop without a stored body (e.g. loaded from disk)")
    return settle(b, hop.r0, hop.v0, contact=contact, **options)
