"""Refinement of a seed multi-hop path: all hops in one multiple-shooting NLP (CasADi + Ipopt).

A seed path (from :mod:`hopopt.planning.rrt` or :mod:`hopopt.planning.evolution`)
is a list of surface nodes r_0 .. r_H and times of flight tau_1 .. tau_H. The
paper (Kalita & Thangavelautham, "Motion planning", Eqs. 9-10) minimises the
summed launch speed sum |v0_i| subject to the hop constraints: launch and
landing inside a 45 deg cone about the local surface normal, launch below the
escape speed, and (here) a chord of at most ``max_hop`` and a clearance above
the terrain. :func:`refine_ipopt` solves that problem for all hops at once.

The default transcription, ``integrator="stm"`` (:mod:`hopopt.planning.shooting`,
measurements in ``docs/refinement.md``): v0_i and tau_i per hop, each hop integrated
over a few intervals by the compiled integrator with the variational equations (exact
STM Jacobians in one CasADi callback), Gauss-Newton Hessian; free nodes in smooth
surface charts with per-node trust boxes, projected onto the mesh after each pass,
then a pass with every node inside its facet and one with the nodes fixed, so the
constraints are checked (on the NLP's field and, ``verify="exact"``, re-propagated on
the exact field) at the returned nodes; a failed refinement returns its seed.

The earlier transcriptions stay for comparison (``integrator="rk4"``, ``"rk4_graph"``,
``"cvodes"``):

* per hop the launch velocity v0_i and tau_i are variables, and the arc is
  cut into ``n_intervals`` shooting intervals (states at the interval nodes
  are variables, continuity constraints join them); every interval is
  integrated by a fixed-step RK4; all intervals go through one CasADi callback
  with batched gravity and tensor evaluations whose Jacobian is the exact
  derivative of the discrete RK4 map (alternatives: the RK4 as a CasADi graph,
  or ``cvodes`` with ``body.gravity_function()``); Hessian by L-BFGS;
* intermediate nodes move in the tangent plane of their current facet; after
  each solve they are projected back onto the mesh, the facet (plane, normal)
  is handed over, and the NLP is solved again from the previous solution, until
  the projection distance is below ``surface_tol``; first and last node and
  the waypoints are fixed;
* cones in smooth form (v.n)^2 >= cos^2(theta) |v|^2 with v.n >= 0; escape
  |v0|^2 <= 2 U(r0) (``RefineOptions.escape="rotating"``: |v0 + omega x r0|^2,
  the inertial launch velocity); chord |r_{i+1} - r_i|^2 <= max_hop^2; clearance: interior
  interval nodes above the tangent plane of their closest facet by
  ``clearance_min``; objective sum sqrt(|v0|^2 + eps^2);
* variables are scaled (positions by the body radius, speeds by the circular
  speed, times by the seed's median tof).

With ``polish`` every returned hop is re-solved with :func:`hopopt.hop.solve_hop`
on the exact field from the refined v0, so the returned hops are verified HopResults.

:func:`hopopt.planning.scp.refine_scp` solves the same problem by successive
convexification (cvxpy) and returns the same :class:`RefineResult`.

Settings come as options objects: :class:`RefineOptions` (shared with ``refine_scp``: cones, escape,
clearance, objective, polish, bounds, tolerances) and :class:`IpoptOptions` (the transcription, the
integrator and Ipopt). The layers (docs/architecture.md): :mod:`hopopt.planning._paths` (the path helpers
and the result both refiners share), :mod:`hopopt.planning._callbacks` (CasADi callback bases),
:mod:`hopopt.planning.intervals` (interval integrators), :mod:`hopopt.planning.transcription` (the
multiple-shooting NLP of ``"rk4"``/``"rk4_graph"``/``"cvodes"``), :mod:`hopopt.planning.shooting` (the
``"stm"`` NLP), and this module, the driver.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass, fields

import numpy as np

from .. import _validate as V
from ..dynamics import propagate
from ..geometry import local_normals
from ._callbacks import _BatchGravity, _callback_classes  # noqa: F401 - shooting.py and tests import them here
from ._paths import (  # noqa: F401 - re-exported: RefineResult and the shared helpers were defined here before
    OBJECTIVES,
    SEED_DV_RTOL,
    RefineOptions,
    RefineResult,
    Violation,
    _check_common,
    _check_fields,
    _finish,
    _fold_options,
    _opt,
    _path_violations,
    _polish_body,
    _prepare,
    _seed_result,
    _signature_with_deprecated,
    _tof_limits,
    _with,
)
from .intervals import _cvodes_function, _rk4_callback_function, _rk4_function, _rk4_numeric  # noqa: F401

__all__ = ["IpoptOptions", "RefineOptions", "RefineResult", "Violation", "refine_ipopt", "refine_keywords"]

log = logging.getLogger(__name__)

INTEGRATORS = ("stm", "rk4", "rk4_graph", "cvodes")
HESSIANS = ("limited-memory", "gauss-newton")
#: a path of at least this many hops is refined window by window (``IpoptOptions.windows="auto"``)
WINDOW_MIN_HOPS = 16
#: hops per window, and hops shared by consecutive windows (each window's end nodes stay fixed)
WINDOW_HOPS = 10
WINDOW_OVERLAP = 2
WINDOW_MODES = ("auto", "first", "off")


@dataclass(frozen=True)
class IpoptOptions:
    """:func:`refine_ipopt`'s own settings: the transcription, its integrator and Ipopt.

    Attributes
    ----------
    integrator : {"stm", "rk4", "rk4_graph", "cvodes"}
        ``"stm"`` (default): the compiled adaptive integrator with its STM per interval
        (:mod:`hopopt.planning.shooting`). ``"rk4"``: fixed-step RK4 (``n_substeps`` steps per interval) of all
        intervals in one NumPy callback whose Jacobian is the exact derivative of the discrete map (batched
        tensor evaluations); ``"rk4_graph"``: the same RK4 written as a CasADi graph around a batched gravity
        callback (CasADi AD; same numbers, ~3x slower Jacobians); ``"cvodes"``: CVODES per interval with
        ``body.gravity_function()`` (~20x slower) (:mod:`hopopt.planning.intervals`).
    n_intervals : int, optional
        Shooting intervals per hop (default: ``"stm"`` from each hop's tof, see ``tof_interval``; the others 12).
    n_substeps : int
        RK4 steps per interval (``"rk4"``, ``"rk4_graph"``).
    ipopt_options : dict, optional
        Passed to Ipopt (``{"tol": 1e-10}`` etc.); prefix-free Ipopt names.
    max_outer : int, optional
        Largest number of surface hand-over passes (default 8; ``"stm"``: 3 chart passes, then the facet and
        fixed-node passes).
    speed_eps : float [m/s], optional
        Smoothing of |v0|; default 1e-4 times the circular speed.
    pass_rtol : float
        The passes also stop when the objective repeats that of one of the two previous passes to this
        relative tolerance.
    hessian : {"limited-memory", "gauss-newton"}
        ``"stm"``: L-BFGS, or the exact Hessian of objective and constraints without the flow's second
        derivative (chart passes).
    final_hessian : {"limited-memory", "gauss-newton"}
        ``"stm"``: the Hessian of the final (facet, fixed-node) passes; L-BFGS by default, where the exact
        Hessian without the flow's curvature lets the iterates cycle (:class:`~hopopt.planning.shooting.NLPOptions`).
    final_rtol : float
        ``"stm"``: propagation tolerance of the final fixed-node pass (the chart passes':
        :attr:`RefineOptions.rtol`).
    method : {"RK45", "DOP853"}
        ``"stm"``: compiled integrator of the shooting intervals.
    tof_interval : float [s], optional
        ``"stm"`` with ``n_intervals=None``: hop i gets ceil(tau_i / tof_interval) intervals (1 .. 8); default
        a third of the median seed tof.
    move_tol : float [m]
        ``"stm"``: the chart passes end when no node moves more than this.
    verify : "exact", Body or None
        ``"stm"``: re-propagate every returned hop (no re-solve) on this field (``"exact"``: ``body.exact``)
        and check arrival (within ``arrival_tol``), cones, escape, chord and clearance there; None checks on
        ``body``'s own field only.
    arrival_tol : float [m]
        Largest arrival miss of that re-propagation.
    windows : {"auto", "first", "off"}
        ``"stm"``: refine the path window by window (``WINDOW_HOPS`` hops, end nodes fixed, consecutive windows
        sharing ``WINDOW_OVERLAP`` hops; a window that fails is tried again as two halves): ``"auto"`` for paths
        of at least ``WINDOW_MIN_HOPS`` hops, then the whole path in one NLP if a hop stayed unrefined;
        ``"first"`` for any path longer than one window, windows only; ``"off"`` never.
    normal_slope_step : float
        ``"stm"``: in the chart passes the cone normals follow the nodes to first order (slopes of the local
        normals by central differences over this many normal radii; 0: normals constant within a pass).
        Without it the passes optimise against the normals of the previous nodes and drift (docs/refinement.md).
    """

    integrator: str = "stm"
    n_intervals: int | None = None
    n_substeps: int = 4
    ipopt_options: dict | None = None
    max_outer: int | None = None
    speed_eps: float | None = None
    pass_rtol: float = 1e-5
    hessian: str = "gauss-newton"
    final_hessian: str = "limited-memory"
    final_rtol: float = 1e-9
    method: str = "RK45"
    tof_interval: float | None = None
    move_tol: float = 0.01
    verify: object = "exact"
    arrival_tol: float = 0.5
    windows: str = "auto"
    normal_slope_step: float = 0.5

    def __post_init__(self):
        if self.integrator not in INTEGRATORS:
            raise ValueError(f"integrator={self.integrator!r}: use one of {INTEGRATORS}")
        _check_fields(self, {
            "n_intervals": _opt(V.positive_int), "n_substeps": V.positive_int, "ipopt_options": _dict,
            "max_outer": _opt(V.nonnegative_int), "speed_eps": _opt(V.positive, "m/s"), "pass_rtol": V.nonnegative,
            "hessian": _with(V.choice, HESSIANS), "final_hessian": _with(V.choice, HESSIANS),
            "final_rtol": V.rtol, "method": _with(V.choice, ("RK45", "DOP853")),
            "tof_interval": _opt(V.positive, "s"), "move_tol": _with(V.nonnegative, "m"),
            "arrival_tol": _with(V.positive, "m"), "windows": _with(V.choice, WINDOW_MODES),
            "normal_slope_step": V.nonnegative})

    @classmethod
    def coerce(cls, value, name: str = "ipopt"):
        from .._validate import options_object

        return options_object(value, cls, name)


def _dict(v, name):
    if v is not None and not isinstance(v, dict):
        raise ValueError(f"{name} must be a dict of Ipopt options (e.g. {{'tol': 1e-10}}), got {type(v).__name__}")
    return v


#: the refiners' own keywords (never moved into an options object)
_DIRECT = ("v0", "waypoint_mask", "normals", "max_hop", "progress")


def refine_keywords(kwargs: dict, solver: str = "ipopt", defaults: dict | None = None) -> dict:
    """Keyword arguments of a refiner in its current spelling, from a flat dict of settings.

    ``plan_path(..., refine={...})`` and the benchmarks hold a refiner's settings as one flat dict
    (``{"max_cone_deg": 43, "n_intervals": 2, "verify": None}``); the fields of :class:`RefineOptions` go into
    ``options=``, those of :class:`IpoptOptions` (``solver="ipopt"``) or :class:`~hopopt.planning.scp.SCPOptions`
    (``solver="scp"``) into ``ipopt=`` / ``scp=`` (merged into such entries when the dict has them: a flat key
    overrides the object's field). The path's own keywords (``v0``, ``waypoint_mask``, ``normals``,
    ``max_hop``, ``progress``) stay as they are.

    ``defaults`` (flat, same names) apply only where ``kwargs`` sets nothing: neither the key nor an options
    object of the class that holds it (an object is taken as the caller's whole choice for its group).
    """
    if solver == "ipopt":
        extra, cls = "ipopt", IpoptOptions
    elif solver == "scp":
        from .scp import SCPOptions

        extra, cls = "scp", SCPOptions
    else:
        raise ValueError(f"solver={solver!r}: use 'ipopt' or 'scp'")
    kw = dict(kwargs)
    classes = {"options": RefineOptions, extra: cls}
    taken = {f.name for k, c in classes.items() if kw.get(k) is not None for f in fields(c)}
    for k, v in (defaults or {}).items():
        if k not in kw and k not in taken:
            kw[k] = v
    groups = {k: (c, kw.pop(k, None)) for k, c in classes.items()}
    direct = {k: kw.pop(k) for k in list(kw) if k in _DIRECT}
    return {**direct, **_fold_options(f"refine_{solver}", groups, kw, warn=False)}


def refine_ipopt(body, nodes, tofs, *, v0=None, waypoint_mask=None, normals=None, max_hop: float | None = None,
                 options: RefineOptions | dict | None = None, ipopt: IpoptOptions | dict | None = None,
                 progress: bool = False, **deprecated) -> RefineResult:
    """Optimise a seed multi-hop path with multiple shooting and Ipopt (all hops in one NLP).

    Parameters
    ----------
    body : Body
        Its field (``body.gravity``: exact, fast or point mass) is the one the NLP integrates.
    nodes : (H+1, 3) float [m]
        Seed path on the surface (within ``options.surface_tol`` of the mesh for the free nodes; fixed nodes
        within 1 m).
    tofs : (H,) float [s]
        Seed times of flight.
    v0 : (H, 3) float [m/s], optional
        Seed launch velocities; default: :func:`~hopopt.hop.solve_hop` on the seed.
    waypoint_mask : (H+1,) bool, optional
        True for nodes that must stay where they are (first and last always).
    normals : (H+1, 3) float, optional
        Cone normals at the nodes (fixed); default: area-weighted local normals (as in
        :class:`~hopopt.hop.HopResult`), updated when a node moves.
    max_hop : float [m], optional
        Largest chord |r_{i+1} - r_i|.
    options : RefineOptions or dict, optional
        The settings shared with :func:`~hopopt.planning.scp.refine_scp`: cones, escape, clearance, objective,
        polish, tof bounds, tolerances, ``max_iter`` (Ipopt iterations per pass), ``rtol`` (``"stm"``: the
        chart passes' propagation tolerance, default 1e-8).
    ipopt : IpoptOptions or dict, optional
        The transcription: ``integrator``, intervals, passes, Hessian, Ipopt options, the verification.
    progress : bool
        tqdm bar over the passes.
    **deprecated
        The fields of :class:`RefineOptions` and :class:`IpoptOptions` as keywords still work for one release,
        with a ``DeprecationWarning`` naming the new spelling.

    Returns
    -------
    RefineResult
        ``stats`` has ``status`` (Ipopt return status of the last pass), ``objective``, ``solver_time`` [s],
        ``outer_iterations``, ``passes`` (per-pass iterations, status, projection distance), ``seed_dv``,
        ``surface_residual`` [m] (last projection of the free nodes onto the mesh; the verified hops start and
        end on the projected nodes).

    Raises
    ------
    ValueError
        Bad input, named in the message (the path's shapes, nodes off the surface, an option out of range).
    """
    t0 = time.perf_counter()
    g = _fold_options("refine_ipopt", {"options": (RefineOptions, options), "ipopt": (IpoptOptions, ipopt)},
                      deprecated)
    o, io = g["options"], g["ipopt"]
    _check_common(o.max_cone_deg, o.objective, max_hop, o.clearance_min)
    if io.integrator == "stm":
        return _refine_stm(t0, body, nodes, tofs, v0=v0, waypoint_mask=waypoint_mask, max_hop=max_hop,
                           n_intervals=io.n_intervals, max_cone_deg=o.max_cone_deg, escape=o.escape,
                           clearance_min=o.clearance_min, objective=o.objective, ipopt_options=io.ipopt_options,
                           polish=o.polish, free_tof=o.free_tof, tof_bounds=o.tof_bounds, normals=normals,
                           surface_tol=o.surface_tol, max_outer=3 if io.max_outer is None else io.max_outer,
                           polish_tol=o.polish_tol, speed_eps=io.speed_eps, angle_tol_deg=o.angle_tol_deg,
                           max_iter=100 if o.max_iter is None else o.max_iter, node_step=o.node_step,
                           pass_rtol=io.pass_rtol, hessian=io.hessian, final_hessian=io.final_hessian,
                           rtol=1e-8 if o.rtol is None else o.rtol, final_rtol=io.final_rtol, method=io.method,
                           tof_interval=io.tof_interval, move_tol=io.move_tol, verify=io.verify,
                           arrival_tol=io.arrival_tol, progress=progress, windows=io.windows,
                           normal_slope_step=io.normal_slope_step)
    from .transcription import _refine_intervals

    return _refine_intervals(t0, body, nodes, tofs, v0=v0, waypoint_mask=waypoint_mask, normals=normals,
                             max_hop=max_hop, o=o, io=io)


refine_ipopt.__signature__ = _signature_with_deprecated(refine_ipopt, (RefineOptions, IpoptOptions))


# ---------------------------------------------------------------------- the "stm" transcription (shooting.py)
def _refine_stm(t0, body, nodes, tofs, *, v0, waypoint_mask, max_hop, n_intervals, max_cone_deg, escape,
                clearance_min, objective, ipopt_options, polish, free_tof, tof_bounds, normals, surface_tol,
                max_outer, polish_tol, speed_eps, angle_tol_deg, max_iter, node_step, pass_rtol, hessian, rtol,
                final_rtol, method, tof_interval, move_tol, verify, arrival_tol, progress,
                windows="auto", normal_slope_step=0.5, slopes_retry=True,
                final_hessian="limited-memory") -> RefineResult:
    """refine_ipopt with integrator="stm" (see :mod:`hopopt.planning.shooting`); ``slopes_retry``: a third
    attempt with constant cone normals after two failed ones (off inside windows, which halve a failed window)."""
    args = dict(locals())
    from .shooting import solve_passes

    for name_, h_ in (("hessian", hessian), ("final_hessian", final_hessian)):
        if h_ not in HESSIANS:
            raise ValueError(f"{name_}={h_!r}: use one of {HESSIANS}")
    if method not in ("RK45", "DOP853"):
        raise ValueError(f"method={method!r}: use 'RK45' or 'DOP853'")
    if int(max_outer) < 0:
        raise ValueError(f"max_outer must be >= 0, got {max_outer!r}")
    path = _prepare(body, nodes, tofs, v0, waypoint_mask, normals, surface_tol)
    pbody = _polish_body(body, polish)
    if verify == "exact":
        vbody = body.exact
    elif verify is None or verify is False:
        vbody = None
    elif hasattr(verify, "gravity") and hasattr(verify, "mesh"):
        vbody = verify
    else:
        raise ValueError(f"verify must be 'exact', a Body or None, got {verify!r}")
    H = len(path.tofs)
    Vs = float(np.sqrt(body.gm / body.radius))
    eps = (1e-4 * Vs) if speed_eps is None else float(speed_eps)
    tlo, thi = _tof_limits(path.tofs, tof_bounds)
    if not free_tof:
        tlo, thi = path.tofs.copy(), path.tofs.copy()
    if n_intervals is None:
        ti = float(np.median(path.tofs)) / 3.0 if tof_interval is None else float(tof_interval)
        if not ti > 0:
            raise ValueError(f"tof_interval must be > 0 [s], got {tof_interval!r}")
        m = np.clip(np.ceil(path.tofs / ti), 1, 8).astype(int)
    else:
        if int(n_intervals) < 1:
            raise ValueError(f"n_intervals must be >= 1, got {n_intervals!r}")
        m = np.full(H, int(n_intervals))
    pre = []
    chord_hops = [i for i in range(H) if not (path.fixed[i] and path.fixed[i + 1])]
    if max_hop is not None:
        for i in range(H):
            c = float(np.linalg.norm(path.nodes[i + 1] - path.nodes[i]))
            if i not in chord_hops and c > max_hop:
                pre.append(Violation("max_hop", i, c - max_hop, "m",
                                     f"hop {i}: fixed nodes {i} and {i + 1} are {c:.4g} m apart > max_hop "
                                     f"{max_hop:g} m", "input"))
    def attempt(backtrack, slopes=None):
        return solve_passes(body, path, max_cone_deg=max_cone_deg, escape=escape, max_hop=max_hop,
                            clearance_min=clearance_min, objective=objective, eps=eps, tlo=tlo, thi=thi, m=m,
                            hessian=hessian, final_hessian=final_hessian, rtol=rtol, final_rtol=final_rtol,
                            method=method,
                            ipopt_options=ipopt_options, max_iter=max_iter, max_outer=int(max_outer),
                            surface_tol=surface_tol, node_step=node_step, move_tol=move_tol, pass_rtol=pass_rtol,
                            progress=progress, backtrack=backtrack,
                            normal_slope_step=normal_slope_step if slopes is None else slopes)

    tried = []  # attempts whose final pass failed, in order
    if (windows == "first" and H > WINDOW_HOPS) or (windows == "auto" and H >= WINDOW_MIN_HOPS):
        # a long path: one stalled region fails the whole NLP (Ryugu's 30-hop pairs, docs/refinement.md). The
        # hops are coupled only through their shared nodes, so windows of WINDOW_HOPS hops with fixed end nodes
        # are refined one after the other (overlapping, so every free node moves in one), each with every check
        log.info("refine_ipopt: %d hops refined in windows of %d", H, WINDOW_HOPS)
        out = _windowed(path, args, final_rtol)
        if not out["final_ok"] and windows == "auto":
            log.info("refine_ipopt: %s; the whole path in one NLP", out["status"])
            tried.append(out)
            out = attempt(False)
    else:
        out = attempt(False)
        if not out["final_ok"]:
            # second attempt: nodes whose chart points land far off the mesh are backtracked along their charts
            # instead of projected onto terrain the pass never saw (Figure 6 seed 3, docs/refinement.md)
            log.info("refine_ipopt: final pass %s; second attempt with chart backtracking", out["status"])
            tried.append(out)
            out = attempt(True)
        if not out["final_ok"] and slopes_retry and normal_slope_step and not path.user_normals:
            # third: the cone normals constant within each pass, as before normal_slope_step (the slopes steer
            # the passes elsewhere, and on a path at the edge of feasibility that can end in a stalled final
            # pass where the constant normals' passes did not: itokawa_like campaign pair 3, docs/refinement.md)
            log.info("refine_ipopt: final pass %s; third attempt with constant cone normals", out["status"])
            tried.append(out)
            out = attempt(False, 0.0)
    first = tried[0] if tried else None
    for t in tried:
        out["iterations"] += t["iterations"]
    P, V0, tau, Nn = out["nodes"], out["v0s"], out["tofs"], out["normals"]
    passes = out["passes"]
    solver_time = float(sum(p["wall_time"] for p in passes))
    d_surf = float(body.surface.closest(P[~path.fixed])[1].max()) if (~path.fixed).any() else 0.0
    stats = {"status": out["status"], "objective": out["objective"], "solver_time": solver_time,
             "outer_iterations": len(passes), "passes": passes, "seed_dv": path.seed_dv, "n_intervals": m.tolist(),
             "integrator": "stm", "hessian": hessian, "final_hessian": final_hessian,
             "nlp_dv": float(np.linalg.norm(V0, axis=1).sum()),
             "surface_residual": d_surf, "chart_residual": max((p.get("residual", 0.0) for p in passes
                                                                 if not p["final"]), default=0.0),
             "last_chart_residual": next((p.get("residual", 0.0) for p in reversed(passes) if not p["final"]), 0.0),
             "converged": out["converged"], "build_time": out["build_time"], "arc_time": out["arc_time"],
             "arc_evaluations": out["arc_evaluations"], "propagations": out["propagations"],
             "gravity_evaluations": out["gravity_evaluations"],
             "iterations_per_pass": [p["iterations"] for p in passes], "attempts": 1 + len(tried)}
    for o_ in (*tried, out):
        if "windows" in o_:
            stats["windows"] = o_["windows"]
    if first is not None:
        stats["first_attempt"] = {"status": first["status"], "iterations": first["iterations"],
                                  "passes": first["passes"]}
        stats["earlier_attempts"] = [{"status": t["status"], "iterations": t["iterations"]} for t in tried]
    for t in tried:
        stats["solver_time"] += float(sum(p["wall_time"] for p in t["passes"]))
    # checks at the returned nodes: the NLP's own field, then (verify) a re-propagation on the exact one
    Ys = out["arcs"]
    viol = list(pre)
    viol += _path_violations(body, P, V0, tau, Ys[:6].T, Nn, max_cone_deg=max_cone_deg, escape=escape,
                             max_hop=max_hop, chord_hops=chord_hops, clearance_min=clearance_min,
                             arrival_tol=max(1e-3, 1e-4 * float(np.median(np.linalg.norm(np.diff(P, axis=0),
                                                                                           axis=1)))),
                             angle_tol_deg=1e-3, stage="nlp", speed_tol=1e-6 * Vs)
    if d_surf > surface_tol:
        viol.append(Violation("surface", None, d_surf, "m",
                              f"returned nodes {d_surf:.3g} m off the mesh > surface_tol {surface_tol:g} m", "nlp"))
    tv = time.perf_counter()
    if vbody is not None and not viol and out["final_ok"]:
        trajs, ends = [], np.empty((H, 6))
        for i in range(H):
            tr = propagate(vbody, P[i], V0[i], float(tau[i]), rtol=final_rtol)
            trajs.append(tr)
            ends[i] = tr.final_state
        vn = Nn if path.user_normals else local_normals(vbody.surface, P, vbody.normal_radius)
        viol += _path_violations(vbody, P, V0, tau, ends, vn, max_cone_deg=max_cone_deg, escape=escape,
                                 max_hop=max_hop, chord_hops=chord_hops, clearance_min=clearance_min,
                                 arrival_tol=arrival_tol, angle_tol_deg=angle_tol_deg, stage="verify",
                                 trajs=trajs)
        stats["verify_miss"] = [float(np.linalg.norm(ends[i, :3] - P[i + 1])) for i in range(H)]
        stats["verify_field"] = getattr(vbody.gravity, "name", "?")
    stats["verify_time"] = time.perf_counter() - tv
    refined_dv = float(np.linalg.norm(V0, axis=1).sum())
    stats["refined_dv"] = refined_dv
    msg = (f"Ipopt ({hessian}, final {final_hessian}): {out['status']} after {out['iterations']} iterations in "
           f"{len(passes)} pass(es)"
           + ("" if out["converged"] else " (nodes still moving at max_outer)"))
    if not out["final_ok"] or viol:
        why = "; ".join(v.message for v in viol[:4]) if viol else f"final pass {out['status']}"
        return _seed_result(t0, path, f"{msg}; refinement rejected, seed returned: {why}", stats, viol,
                            out["iterations"])
    if refined_dv > path.seed_dv * (1 + SEED_DV_RTOL):
        return _seed_result(t0, path, f"{msg}; refined total dv {refined_dv:.6g} m/s > seed {path.seed_dv:.6g} "
                            "m/s, seed returned", stats, viol, out["iterations"])
    stats["returned"] = "refined"
    res = _finish(t0, P, tau, V0, pbody, polish_tol, max_cone_deg, max_hop, clearance_min, escape,
                  True, msg, out["iterations"], stats, [], angle_tol_deg)
    if not res.success:
        return _seed_result(t0, path, f"{res.message}; seed returned", stats, res.violations, out["iterations"])
    return res


def _windowed(path, args, final_rtol) -> dict:
    """The path refined window by window (:data:`WINDOW_HOPS` hops, end nodes fixed); solve_passes' dict.

    Each window is a :func:`_refine_stm` call of its own (its nodes checked on the refinement's field); a window
    that does not succeed keeps its hops and is tried again as two windows of half its length. The result is
    final only when every hop was in a window that succeeded.
    """
    P, V0, tau = path.nodes.copy(), path.v0s.copy(), path.tofs.copy()
    H = len(tau)
    starts = list(range(0, H - WINDOW_HOPS + 1, WINDOW_HOPS - WINDOW_OVERLAP))
    if starts[-1] + WINDOW_HOPS < H:
        starts.append(H - WINDOW_HOPS)
    queue = [(s, s + WINDOW_HOPS) for s in starts]
    covered = np.zeros(H, bool)
    passes, windows, iterations = [], [], 0
    sub = {k: v for k, v in args.items() if k != "t0"}
    sub.update(verify=None, polish=False, progress=False, windows="off", slopes_retry=False)
    sumk = ("arc_time", "arc_evaluations", "propagations", "gravity_evaluations", "build_time")
    totals = dict.fromkeys(sumk, 0)
    while queue:
        s, e = queue.pop(0)
        mask = path.fixed[s:e + 1].copy()
        mask[[0, -1]] = True
        r = _refine_stm(time.perf_counter(), **dict(sub, nodes=P[s:e + 1], tofs=tau[s:e], v0=V0[s:e],
                                                    waypoint_mask=mask,
                                                    normals=path.normals[s:e + 1] if path.user_normals else None))
        iterations += r.iterations
        for key in sumk:
            totals[key] += r.stats.get(key, 0)
        ok = bool(r.success) and bool(np.array_equal(r.nodes[[0, -1]], P[[s, e]]))
        if ok:
            P[s + 1:e], V0[s:e], tau[s:e] = r.nodes[1:-1], r.v0s, r.tofs
            covered[s:e] = True
        elif e - s > WINDOW_HOPS // 2:
            m = (s + e) // 2  # again as two halves (a smaller NLP around the region that stalled)
            queue[:0] = [(s, m), (m, e)]
        k = len(windows)
        windows.append({"hops": [s, e], "success": ok, "dv": float(r.total_dv),
                        "seed_dv": float(r.stats.get("seed_dv", np.nan)), "iterations": int(r.iterations),
                        "wall_time": float(r.wall_time), "message": r.message[:300]})
        for p in r.stats.get("passes", []):
            passes.append(dict(p, window=k))
        log.info("refine_ipopt: window %d (hops %d-%d): %s, dv %.6g m/s (seed %.6g)", k + 1, s, e - 1,
                 "refined" if ok else "hops kept", r.total_dv, windows[-1]["seed_dv"])
    body = args["body"]
    ends = np.empty((6, H))
    for i in range(H):
        ends[:, i] = propagate(body, P[i], V0[i], float(tau[i]), rtol=final_rtol).final_state
    Nn = path.normals.copy() if path.user_normals else local_normals(body.surface, P, body.normal_radius)
    n_ok = sum(w["success"] for w in windows)
    done = bool(covered.all())
    return {"nodes": P, "v0s": V0, "tofs": tau, "normals": Nn, "passes": passes or [{"final": True,
            "wall_time": 0.0, "iterations": 0}], "iterations": iterations,
            "status": f"windows: {n_ok} of {len(windows)} refined, {int(covered.sum())} of {H} hops covered",
            "final_ok": done, "converged": done, "objective": float(np.linalg.norm(V0, axis=1).sum()),
            **totals, "arcs": ends, "windows": windows}
