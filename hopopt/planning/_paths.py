"""The refiners' shared path layer: seed checks, bounds, polish, violation reports and the result.

Used by both refiners, :func:`hopopt.planning.refine.refine_ipopt` (multiple shooting, Ipopt) and
:func:`hopopt.planning.scp.refine_scp` (successive convexification), so that they check a seed path,
bound its transfer times, re-solve ("polish") its hops, name its violated constraints and build their
:class:`RefineResult` one way. Nothing here builds CasADi expressions.
"""

from __future__ import annotations

import inspect
import time
from dataclasses import dataclass, field, fields

import numpy as np

from .. import _validate as V
from .._validate import options_object, options_with_deprecated
from ..constraints import HopLimits, Violation  # the one rule and the one violation record (issue 16)
from ..geometry import local_normals
from ..hop import HopError, HopOptions, solve_hop

OBJECTIVES = ("sum_speed", "sum_speed_squared")
#: a refined path is returned when its total dv is at most the seed's times (1 + this) (integration round-off)
SEED_DV_RTOL = 1e-6

@dataclass
class RefineResult:
    """A refined multi-hop path, body frame, SI units.

    Attributes
    ----------
    nodes : (H+1, 3) float [m]
        Surface nodes (on the mesh).
    tofs : (H,) float [s]
    v0s : (H, 3) float [m/s]
        Launch velocities relative to the surface (the polished ones when
        ``hops`` is not empty).
    hops : list of HopResult
        Each hop re-solved by :func:`~hopopt.hop.solve_hop` (empty without polish).
    total_dv : float [m/s]
        sum |v0_i|.
    success : bool
        The optimiser converged, the path is feasible and every polished hop
        converged and is admissible.
    message : str
    iterations : int
        Optimiser iterations over all outer (surface hand-over) passes.
    stats : dict
        Solver statistics: ``status``, ``objective``, ``outer_iterations``,
        ``solver_time`` [s], ``seed_dv`` [m/s], per-pass lists, ...
    violations : list of Violation
    wall_time : float [s]
    """

    nodes: np.ndarray
    tofs: np.ndarray
    v0s: np.ndarray
    hops: list
    total_dv: float
    success: bool
    message: str
    iterations: int
    stats: dict = field(default_factory=dict)
    violations: list = field(default_factory=list)
    wall_time: float = 0.0

    @property
    def n_hops(self) -> int:
        return len(self.tofs)


@dataclass(frozen=True)
class RefineOptions:
    """The settings both refiners share (:func:`~hopopt.planning.refine.refine_ipopt`,
    :func:`~hopopt.planning.scp.refine_scp`); body frame, SI units.

    Attributes
    ----------
    max_cone_deg : float [deg]
        Launch and landing cone half-angle about the local normal, in (0, 90).
    escape : {"paper", "rotating"} or bool or None
        Launch-speed criterion (:func:`hopopt.escape.launch_speed_limit`): ``"paper"`` (or True) enforces
        |v0|^2 <= 2 U(r0); ``"rotating"`` negative inertial energy, |v0 + omega x r0|^2 <= 2 U(r0) (``omega`` the
        body's spin, ``r0`` the launch node, moving with it); False or None: not checked.
    clearance_min : float [m]
        Interior interval nodes at least this far above the tangent plane of their closest facet
        (``refine_scp``: only checked on the polished hops).
    objective : {"sum_speed", "sum_speed_squared"}
        sum sqrt(|v0|^2 + eps^2) or sum |v0|^2.
    polish : bool or Body
        True: re-solve every hop with :func:`~hopopt.hop.solve_hop` on ``body.exact``; a Body: on that body's
        field; False: no polish (``hops`` empty).
    free_tof : bool
        Optimise the times of flight (else fixed at the seed's).
    tof_bounds : (2,) float [s], optional
        Bounds on every tof; default (seed / 20, seed * 20) per hop.
    surface_tol : float [m]
        Free seed nodes within this of the mesh; projection distance of the free nodes that ends the facet
        hand-over.
    polish_tol : float [m]
        Arrival miss of the polished hops.
    angle_tol_deg : float [deg]
        Cone excess of polished (and, ``refine_ipopt``, verified) hops tolerated before it is reported.
    node_step : float [m], optional
        Largest move of a free node per pass (a box in its tangent plane); default a quarter of the median
        seed chord.
    max_iter : int, optional
        Iterations: Ipopt's per pass (default 100 for ``integrator="stm"``, 500 for the others), SCP
        iterations (default 60).
    rtol : float, optional
        Propagation tolerance: ``refine_ipopt`` (``"stm"``) of its chart passes (default 1e-8), ``refine_scp``
        of every linearisation (default 1e-10).
    """

    max_cone_deg: float = 45.0
    escape: str | bool | None = True
    clearance_min: float = 0.0
    objective: str = "sum_speed"
    polish: object = True
    free_tof: bool = True
    tof_bounds: tuple | None = None
    surface_tol: float = 1e-3
    polish_tol: float = 1e-3
    angle_tol_deg: float = 0.1
    node_step: float | None = None
    max_iter: int | None = None
    rtol: float | None = None

    def __post_init__(self):
        _check_common(self.max_cone_deg, self.objective, None, self.clearance_min)
        _check_fields(self, {
            "escape": _escape_check, "free_tof": V.boolean, "surface_tol": _with(V.nonnegative, "m"),
            "polish_tol": _with(V.positive, "m"), "angle_tol_deg": _with(V.nonnegative, "deg"),
            "node_step": _opt(V.positive, "m"), "max_iter": _opt(V.nonnegative_int), "rtol": _opt(V.rtol)})

    @classmethod
    def coerce(cls, value, name: str = "options"):
        return options_object(value, cls, name)


def _escape_check(value, name):
    if value is None or isinstance(value, (bool, np.bool_)):
        return value
    from ..escape import CRITERIA

    if not isinstance(value, str) or value not in CRITERIA:
        raise ValueError(f"{name}={value!r}: use one of {', '.join(repr(c) for c in CRITERIA)}, True (= 'paper') "
                         "or False / None (not checked)")
    return value


def _escape_criterion(escape) -> str | None:
    """``RefineOptions.escape`` as a criterion name: ``"paper"`` / ``"rotating"``, or None (not checked)."""
    if isinstance(escape, str):
        return escape
    return "paper" if escape else None


def _escape_limits(body, P, V0, escape) -> np.ndarray | None:
    """Launch-speed limits [m/s], (H,), of the hops from ``P[:H]`` with velocities ``V0`` (H, 3) under the
    criterion ``escape`` (None when not checked); along each hop's own launch direction for ``"rotating"``."""
    crit = _escape_criterion(escape)
    if crit is None:
        return None
    H = len(V0)
    if crit == "paper":
        return np.atleast_1d(body.escape_speed(P[:H]))
    from ..escape import launch_speed_limit

    V0 = np.asarray(V0, float).reshape(H, 3)
    moving = np.linalg.norm(V0, axis=1) > 0
    d = np.where(moving[:, None], V0, 1.0)  # a zero speed is within any limit; its direction is immaterial
    return np.atleast_1d(launch_speed_limit(body, np.asarray(P[:H], float), d, crit))


def _opt(check, *args):
    """A checker(value, name) that accepts None and else calls ``check(value, name, *args)``."""
    return lambda v, n: V.optional(check, v, n, *args)


def _with(check, *args):
    """A checker(value, name) calling ``check(value, name, *args)`` (a unit, the choices)."""
    return lambda v, n: check(v, n, *args)


def _check_fields(obj, checks: dict) -> None:
    """Check fields of an options dataclass (``checks``: field -> checker(value, name)); the values stay as given,
    a ValueError names ``Class.field``."""
    for name, check in checks.items():
        check(getattr(obj, name), f"{type(obj).__name__}.{name}")


def _fold_options(func: str, groups: dict, deprecated: dict, *, warn: bool = True, stacklevel: int = 4) -> dict:
    """The refiners' options objects with their old flat keywords folded in (:func:`hopopt._validate.
    options_with_deprecated`; ``stacklevel`` 4 points a warning at the refiner's caller)."""
    return options_with_deprecated(func, groups, deprecated, warn=warn, stacklevel=stacklevel)


def _signature_with_deprecated(fn, classes):
    """``fn``'s signature for introspection: its own parameters, then (for the deprecation release) the option
    fields as keywords, so that callers that check keyword names against it still accept them."""
    sig = inspect.signature(fn)
    own = [p for p in sig.parameters.values() if p.kind is not inspect.Parameter.VAR_KEYWORD]
    names = {p.name for p in own}
    old = [inspect.Parameter(f.name, inspect.Parameter.KEYWORD_ONLY, default=f.default)
           for cls in classes for f in fields(cls) if f.name not in names]
    return sig.replace(parameters=own + old)


# ---------------------------------------------------------------------- shared helpers
def _plane_basis(n: np.ndarray) -> np.ndarray:
    """(2, 3) orthonormal tangent vectors of the plane with unit normal ``n``."""
    a = np.array([1.0, 0.0, 0.0]) if abs(n[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    t1 = a - (a @ n) * n
    t1 /= np.linalg.norm(t1)
    t2 = np.cross(n, t1)
    return np.stack([t1, t2])


@dataclass
class _Path:
    nodes: np.ndarray  # (H+1, 3) on the mesh
    tofs: np.ndarray  # (H,)
    v0s: np.ndarray  # (H, 3)
    fixed: np.ndarray  # (H+1,) bool
    normals: np.ndarray  # (H+1, 3) cone normals
    user_normals: bool
    facets: np.ndarray  # (H+1,) facet of each node
    seed_dv: float


def _prepare(body, nodes, tofs, v0, waypoint_mask, normals, surface_tol) -> _Path:
    """Validate a seed path and fill in missing launch velocities."""
    P = np.asarray(nodes, dtype=float)
    if P.ndim != 2 or P.shape[1] != 3 or len(P) < 2:
        raise ValueError(f"nodes must be an (H+1, 3) array of surface points [m] with H >= 1, "
                         f"got shape {np.shape(nodes)}")
    if not np.all(np.isfinite(P)):
        raise ValueError("nodes hold non-finite coordinates; pass finite surface points [m]")
    H = len(P) - 1
    T = np.atleast_1d(np.asarray(tofs, dtype=float))
    if T.shape != (H,):
        raise ValueError(f"tofs must have one entry per hop, shape ({H},), got shape {T.shape}")
    if not np.all(np.isfinite(T)) or np.any(T <= 0):
        raise ValueError(f"tofs must be finite and > 0 [s], got {T.tolist()}")
    fixed = np.zeros(H + 1, dtype=bool)
    if waypoint_mask is not None:
        m = np.asarray(waypoint_mask, dtype=bool)
        if m.shape != (H + 1,):
            raise ValueError(f"waypoint_mask must be ({H + 1},) bool (one per node), got shape {m.shape}")
        fixed |= m
    fixed[0] = fixed[-1] = True
    q, d, f = body.surface.closest(P)
    far = d > surface_tol
    if far.any():
        i = int(np.argmax(d))
        raise ValueError(f"nodes[{i}]={P[i].round(3).tolist()} is {d[i]:.3g} m off the surface "
                         f"(surface_tol={surface_tol:g} m): pass surface points, e.g. body.closest_point(nodes)[0]")
    P = np.where(fixed[:, None], P, q)
    if normals is None:
        N = local_normals(body.surface, P, body.normal_radius)
        user_normals = False
    else:
        N = np.asarray(normals, dtype=float)
        if N.shape != (H + 1, 3):
            raise ValueError(f"normals must be ({H + 1}, 3) unit vectors, got shape {N.shape}")
        N = N / np.linalg.norm(N, axis=1, keepdims=True)
        user_normals = True
    if v0 is None:
        V = np.empty((H, 3))
        for i in range(H):
            h = solve_hop(body, P[i], P[i + 1], T[i], on_failure="return",
                          options=HopOptions(clearance=False, surface_tol=max(surface_tol, 1.0)))
            V[i] = h.v0
    else:
        V = np.asarray(v0, dtype=float)
        if V.shape != (H, 3) or not np.all(np.isfinite(V)):
            raise ValueError(f"v0 must be finite, shape ({H}, 3) [m/s], got shape {np.shape(v0)}")
    return _Path(P, T, V.copy(), fixed, N, user_normals, np.asarray(f), float(np.linalg.norm(V, axis=1).sum()))


def _tof_limits(tofs: np.ndarray, tof_bounds) -> tuple[np.ndarray, np.ndarray]:
    """Per-hop (low, high) transfer-time bounds [s]: ``tof_bounds`` for every hop, or 1/20..20x the seed."""
    if tof_bounds is None:
        return tofs / 20.0, tofs * 20.0
    lo, hi = (float(x) for x in tof_bounds)
    if not (0 < lo < hi):
        raise ValueError(f"tof_bounds must be (low, high) with 0 < low < high [s], got {tof_bounds!r}")
    return np.full(len(tofs), lo), np.full(len(tofs), hi)


def _check_common(max_cone_deg, objective, max_hop, clearance_min):
    if not (0.0 < float(max_cone_deg) < 90.0):
        raise ValueError(f"max_cone_deg must be in (0, 90) [deg], got {max_cone_deg!r}")
    if objective not in OBJECTIVES:
        raise ValueError(f"objective={objective!r}: use one of {OBJECTIVES}")
    if max_hop is not None and not float(max_hop) > 0:
        raise ValueError(f"max_hop must be > 0 [m] or None, got {max_hop!r}")
    if not np.isfinite(clearance_min):
        raise ValueError(f"clearance_min must be finite [m], got {clearance_min!r}")


def _polish_body(body, polish):
    if polish is True:
        return body.exact
    if polish is False or polish is None:
        return None
    if hasattr(polish, "gravity") and hasattr(polish, "mesh"):
        return polish
    raise ValueError(f"polish must be True (exact field), False, or a Body, got {type(polish).__name__}")


def _polish(pbody, nodes, tofs, v0s, tol):
    """Re-solve every hop on ``pbody`` from the refined launch velocities."""
    hops, viol = [], []
    for i in range(len(tofs)):
        try:
            h = solve_hop(pbody, nodes[i], nodes[i + 1], tofs[i], guess=v0s[i], tol=tol, on_failure="return",
                          options=HopOptions(surface_tol=1.0))
        except (HopError, ValueError) as exc:  # pragma: no cover - solve_hop returns with on_failure="return"
            viol.append(Violation("hop_solve", i, float("nan"), "", str(exc), "hop"))
            continue
        hops.append(h)
        if not h.success:
            viol.append(Violation("hop_solve", i, h.miss, "m", f"hop {i}: {h.message}", "hop"))
    return hops, viol


def _hop_violations(hops, max_cone_deg, max_hop, clearance_min, angle_tol_deg, escape, body=None):
    """The polished hops judged by the one admissibility rule, :class:`~hopopt.constraints.HopLimits` (angles from
    solve_hop's local normals; tolerance bands: ``angle_tol_deg``, 1 mm of clearance, 1e-6 of the chord).

    The arc must not pass below the surface (``clearance_min`` > 0 is the NLP's constraint on its interval
    nodes and is not re-imposed on the polished arc); hops that did not converge are reported by :func:`_polish`.
    """
    lim = HopLimits(max_cone_deg=max_cone_deg, escape=_escape_criterion(escape),
                    min_clearance=min(clearance_min, 0.0), max_chord=max_hop, angle_tol_deg=angle_tol_deg,
                    clearance_tol=1e-3, chord_rtol=1e-6, require_clearance=False)
    return [v for i, h in enumerate(hops) if h.success for v in lim.violations(h, body, index=i)]


def _finish(t0, path_nodes, tofs, v0s, pbody, polish_tol, max_cone_deg, max_hop, clearance_min, escape,
            solver_ok, solver_msg, iterations, stats, violations, angle_tol_deg):
    hops = []
    if pbody is not None:
        hops, pv = _polish(pbody, path_nodes, tofs, v0s, polish_tol)
        violations = violations + pv
        if len(hops) == len(tofs):
            v0s = np.stack([h.v0 for h in hops])
        violations += _hop_violations(hops, max_cone_deg, max_hop, clearance_min, angle_tol_deg, escape, pbody)
    total = float(np.linalg.norm(v0s, axis=1).sum())
    success = bool(solver_ok and not violations)
    if success:
        message = f"{solver_msg}; total dv {total:.5g} m/s (seed {stats.get('seed_dv', float('nan')):.5g} m/s)"
    else:
        worst = "; ".join(v.message for v in violations[:4])
        message = f"{solver_msg}" + (f"; violated: {worst}" if violations else "")
    return RefineResult(nodes=path_nodes, tofs=np.asarray(tofs, float), v0s=np.asarray(v0s, float), hops=hops,
                        total_dv=total, success=success, message=message, iterations=int(iterations), stats=stats,
                        violations=violations, wall_time=time.perf_counter() - t0)


def _limit_violations(add, i, v0, vf, n0, n1, ve, chord, *, max_cone_deg, angle_tol_deg, speed_tol, max_hop,
                      chord_tol):
    """The refinement's one statement of the per-hop limits on raw arrays (at its own cone normals): launch and
    landing cones, launch speed against the escape limit ``ve`` [m/s] (None: not checked) and the chord vector
    (None: not checked) against ``max_hop``, each beyond its tolerance band; a NaN is a violation. Calls
    ``add(name, i, amount, unit, text)`` for each one (the NLP's last iterate and the returned path use it with
    their own bands)."""
    for name, v, n in (("launch_cone", v0, n0), ("landing_cone", vf, n1)):
        ang = float(np.rad2deg(np.arccos(np.clip(v @ n / max(np.linalg.norm(v), 1e-300), -1, 1))))
        if not ang - max_cone_deg <= angle_tol_deg:
            add(name, i, ang - max_cone_deg, "deg", f"{name.replace('_', ' ')} {ang:.3f} deg > {max_cone_deg:g} deg")
    if ve is not None:
        sp, ve = float(np.linalg.norm(v0)), float(ve)
        if not sp - ve <= speed_tol:
            add("escape", i, sp - ve, "m/s", f"|v0| {sp:.4g} m/s > escape speed {ve:.4g} m/s")
    if chord is not None:
        c = float(np.linalg.norm(chord))
        if not c - max_hop <= chord_tol:
            add("max_hop", i, c - max_hop, "m", f"chord {c:.6g} m > max_hop {max_hop:g} m")


def _path_violations(body, P, V0, tofs, ends, normals, *, max_cone_deg, escape, max_hop, chord_hops,
                     clearance_min, arrival_tol, angle_tol_deg, stage, trajs=None, speed_tol=0.0):
    """Named violations (physical units) of a path at its returned nodes.

    ``ends`` : (H, 6) arrival states on the checked field; ``trajs`` : Trajectories for the clearance
    (None: not checked).
    """
    from ..hop import arc_clearance

    out = []
    H = len(tofs)

    def add(name, i, amt, unit, text):
        out.append(Violation(name, int(i), float(amt), unit, f"hop {i}: {text}", stage))

    ve = _escape_limits(body, P, V0, escape)
    for i in range(H):
        miss = float(np.linalg.norm(ends[i, :3] - P[i + 1]))
        if not miss <= arrival_tol:
            add("arrival", i, miss, "m", f"arrival misses node {i + 1} by {miss:.3g} m > {arrival_tol:g} m")
        _limit_violations(add, i, V0[i], -ends[i, 3:], normals[i], normals[i + 1], None if ve is None else ve[i],
                          P[i + 1] - P[i] if max_hop is not None and i in chord_hops else None,
                          max_cone_deg=max_cone_deg, angle_tol_deg=angle_tol_deg, speed_tol=speed_tol,
                          max_hop=max_hop, chord_tol=1e-9 * max_hop if max_hop is not None else 0.0)
        if trajs is not None:
            h = float(arc_clearance(body, trajs[i], P[i], P[i + 1]))
            if not h > min(clearance_min, 0.0) - 1e-3:
                add("clearance", i, -h, "m", f"arc passes {-h:.3g} m below the surface")
    return out


def _seed_result(t0, path, message, stats, violations, iterations) -> RefineResult:
    """The seed path returned by a failed refinement (never worse than the seed)."""
    stats = dict(stats)
    stats["returned"] = "seed"
    return RefineResult(nodes=path.nodes.copy(), tofs=path.tofs.copy(), v0s=path.v0s.copy(), hops=[],
                        total_dv=path.seed_dv, success=False, message=message, iterations=int(iterations),
                        stats=stats, violations=violations, wall_time=time.perf_counter() - t0)


def _fixed_chord_violations(path: _Path, max_hop) -> list:
    """Hops between two fixed nodes that are farther apart than ``max_hop`` (no refinement can shorten them)."""
    out = []
    if max_hop is None:
        return out
    for i in range(len(path.tofs)):
        c = float(np.linalg.norm(path.nodes[i + 1] - path.nodes[i]))
        if path.fixed[i] and path.fixed[i + 1] and c > max_hop:
            out.append(Violation("max_hop", i, c - max_hop, "m",
                                 f"hop {i}: fixed nodes {i} and {i + 1} are {c:.4g} m apart > max_hop "
                                 f"{max_hop:g} m", "input"))
    return out
