"""Public multi-hop planner: :func:`plan_path` and :class:`PlanResult`.

Pipeline (each stage timed in ``PlanResult.timings``):

1. **search** (:func:`_search_stage`) on a cheaper body (``SearchOptions.body``: by default the same mesh with
   the fast field, which on the full Gaskell Itokawa model is now also the
   cheapest choice: Figure 6 ``ea+scp`` took 19.6 s searching there against
   24.2 s on the exact field of the 4k decimation, ``benchmarks/plan.py``):
   surface RRT (``method="rrt"``) or RRT samples evolved by the EA
   (``method="ea"``, ``"ea+refine"``, ``"ea+scp"``), leg by leg through the waypoints;
2. **refinement** (:func:`_refine_stage`; ``"ea+refine"``: :func:`hopopt.planning.refine.refine_ipopt`,
   ``"ea+scp"``: :func:`hopopt.planning.scp.refine_scp`) of the EA's best path,
   on the search body (``refine_ipopt`` checks its returned nodes on the search field and returns
   the EA's path when it fails; the exact-field check is the final stage below);
3. **final solve and verification** (:func:`_verify_stage`) on the planning body: intermediate nodes
   are projected onto its mesh, each hop is solved again from the search
   launch velocity (on the fast field and polished on the exact one when the
   body has the exact field), checked for admissibility on this mesh by
   ``HopLimits(max_chord=max_hop, escape=SearchOptions.escape)`` (speed < the escape criterion's limit, cones
   <= 45 deg, clearance > 0, chord <= max_hop)
   and re-propagated on the exact field with an independent integrator
   (:meth:`HopResult.verify`); misses above ``VerifyOptions.tol`` are reported. A hop
   that fails on the final mesh is retried with a few scaled transfer times.
   When a refined path fails there, the EA's path is verified instead (the
   optimiser drives the constraints to their bounds on the search mesh).

When the search mesh differs from the planning mesh the search leaves margins
(``SearchOptions.cone_margin_deg``, default 3 deg, and the mesh gap off ``max_hop``) so that
the search's hops stay admissible on the finer mesh.
"""

from __future__ import annotations

import logging
import math
import time
import warnings
from dataclasses import dataclass, field, fields, replace

import numpy as np

from .. import _validate as V
from .._validate import positive
from ..constraints import PAPER_LIMITS, SNAP_SILENT, HopLimits, surface_point
from ..escape import CRITERIA
from ..hop import HopOptions, solve_hop
from .evolution import evolve, evolve_keywords
from .rrt import HopOracle, surface_rrt

log = logging.getLogger(__name__)

METHODS = ("rrt", "ea", "ea+refine", "ea+scp")
#: cone slack [deg] given to the refinement (its integrator differs from the final solver's)
REFINE_CONE_SLACK_DEG = 0.25
#: a refinement that did not report success is still used when it lowers the Delta-v and no constraint is
#: violated by more than this (in the violation's unit: m/s, deg or m)
REFINE_ACCEPT_VIOLATION = 1e-3
#: transfer-time factors tried when a hop fails on the planning mesh
REPAIR_TOF_FACTORS = (1.15, 1.3, 0.9)


@dataclass
class PlanResult:
    """A multi-hop plan on the planning body, body frame, SI units.

    Attributes
    ----------
    hops : list of HopResult
        Final hops, solved on the planning body (exact field, or fast polished on exact).
    nodes : (n+1, 3) float [m]
        Start, intermediate landing points, waypoints, goal (on the planning mesh).
    tofs : (n,) float [s]
    total_dv : float [m/s]
        Sum of launch speeds.
    margins : dict of (n,) float arrays
        ``escape`` = v_e - |v0| [m/s] (v_e under ``SearchOptions.escape``), ``launch_cone_deg`` /
        ``landing_cone_deg`` = 45 deg - angle,
        ``clearance`` [m], ``range`` = max_hop - chord [m], ``verify_miss`` [m]; all > 0 (miss: small) when feasible.
    success : bool
        Every hop converged, is admissible and verified within ``verify_tol``.
    message : str
    method : str
    timings : dict [s]
        "rrt", "ea", "refine", "verify" and "total".
    history_best, history_mean : (G+1,) float [m/s]
        EA cost per generation (summed over legs); empty for ``method="rrt"``.
    hops_solved : int
        Hop solves (search and final; cache hits not counted).
    gravity_evaluations : int
    legs : list of (int, int)
        Node index ranges [first, last] of each leg between waypoints.
    search_dv : float [m/s]
        Total launch speed of the search's path (EA best, before refinement).
    refined_dv : float [m/s] or None
        Total launch speed after refinement (on the search body); still set when the refined path
        failed on the planning body and the EA's path was returned instead (then the message says so and
        ``stage_results["refine_rejected"]`` is True).
    wall_time : float [s]
    """

    hops: list
    nodes: np.ndarray
    tofs: np.ndarray
    total_dv: float
    margins: dict
    success: bool
    message: str
    method: str
    timings: dict
    history_best: np.ndarray
    history_mean: np.ndarray
    hops_solved: int
    gravity_evaluations: int
    legs: list
    search_dv: float = float("nan")
    refined_dv: float | None = None
    wall_time: float = 0.0
    search_nodes: np.ndarray | None = None
    stage_results: dict = field(default_factory=dict, repr=False)

    @property
    def n_hops(self) -> int:
        return len(self.tofs)

    @property
    def chords(self) -> np.ndarray:
        """(n,) float [m] hop lengths."""
        return np.linalg.norm(np.diff(self.nodes, axis=0), axis=1)

    @property
    def delta_vs(self) -> np.ndarray:
        """(n,) float [m/s] launch speeds."""
        return np.array([h.delta_v for h in self.hops])

    def rest_points(self, body, contact=None, **options) -> list:
        """Predicted rest point and spread of each hop (:func:`hopopt.touchdown.plan_rest_points`)."""
        from ..touchdown import plan_rest_points
        return plan_rest_points(self, body, contact, **options)

    def table(self) -> str:
        """Plain-text table of the hops."""
        rows = ["hop  chord[m]  tof[s]   |v0|[m/s]  v_e[m/s]  launch[deg]  landing[deg]  clear[m]  miss[m]"]
        for i, h in enumerate(self.hops):
            rows.append(f"{i:3d} {self.chords[i]:9.2f} {h.tof:8.1f} {h.delta_v:10.5f} {h.escape_speed:9.5f} "
                        f"{math.degrees(h.launch_angle):11.2f} {math.degrees(h.landing_angle):13.2f} "
                        f"{h.clearance:9.2f} {self.margins['verify_miss'][i]:8.2e}")
        rows.append(f"total Delta-v {self.total_dv:.5f} m/s over {self.n_hops} hops; success={self.success}")
        return "\n".join(rows)


def _resolve_search_body(body, search_body):
    if search_body is None:
        if body.gravity.name == "exact":
            try:
                return body.fast  # built once per body and shared with solve_hop's fast start
            except Exception as exc:  # noqa: BLE001 - optional module: fall back to the exact field
                warnings.warn(f"plan_path searches on the exact field, not the documented fast field, so the search "
                              f"is ~10-50x slower: {exc}", RuntimeWarning, stacklevel=3)
        return body
    if isinstance(search_body, str):
        return body.fast if search_body == "fast" else body.with_gravity(search_body)
    return search_body


def _same_mesh(a, b) -> bool:
    return a.mesh is b.mesh or (len(a.mesh.faces) == len(b.mesh.faces)
                                and np.array_equal(a.mesh.vertices, b.mesh.vertices))


def _mesh_gap(search, body, n: int = 2000) -> float:
    """Largest distance [m] from sampled planning-mesh points to the search mesh (0 for the same mesh)."""
    if _same_mesh(search, body):
        return 0.0
    p, _ = body.sample_surface(n, seed=12345)
    v = np.asarray(body.mesh.vertices)
    pts = np.vstack([p, v[:: max(1, len(v) // n)]])
    return float(search.closest_point(pts)[1].max())


def _refiner(method: str):
    try:
        if method == "ea+refine":
            from .refine import refine_ipopt as fn
        else:
            from .scp import refine_scp as fn
    except ImportError as exc:
        mod = "hopopt.planning.refine.refine_ipopt" if method == "ea+refine" else "hopopt.planning.scp.refine_scp"
        raise NotImplementedError(f"method={method!r} needs {mod}, which is not available ({exc}); "
                                  "use method='ea' or 'rrt'") from exc
    return fn


# ------------------------------------------------------------------ options
def _executor(v, name):
    if v is not None and not callable(getattr(v, "submit", None)):
        raise ValueError(f"{name} must be a concurrent.futures.Executor (with .submit), got {type(v).__name__}")
    return v


def _search_body(v, name):
    if isinstance(v, str):
        return V.choice(v, name, ("fast", "exact", "point_mass"))
    return V.optional(V.body, v, name)


def _delta_range(v, name):
    if v is None:
        return None
    if isinstance(v, (str, bytes)) or np.ndim(v) != 1 or len(v) != 2:
        raise ValueError(f"{name}={v!r}: pass a pair (a, b) [m] with 0 < a <= b <= max_hop")
    return tuple(positive(x, f"{name}[{i}]", "m") for i, x in enumerate(v))


def _disturbance(v, name):
    """A ``disturbance=`` as :func:`hopopt.solve_hop` takes it (checked here, kept as given), or None."""
    if v is None:
        return None
    from ..dynamics.forces import as_forces

    try:
        return v if as_forces(v) else None
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name}: {exc}") from None


def _kwargs(v, name):
    if v is not None and not isinstance(v, dict):
        raise ValueError(f"{name} must be a dict of keyword arguments, got {type(v).__name__}")
    return v


#: field -> checker(value, name) of the options below (a ValueError names the argument as the caller spelled it)
_CHECKS = {
    "body": _search_body, "tof_mean": lambda v, n: V.optional(positive, v, n, "s"),
    "tof_std": lambda v, n: V.optional(V.nonnegative, v, n, "s"), "tof_tries": V.positive_int,
    "iterations": V.positive_int, "lazy": V.boolean, "star": V.boolean, "goal_bias": V.probability,
    "weight": lambda v, n: V.choice(v, n, ("delta_v", "chord")),
    "cone_margin_deg": lambda v, n: V.optional(V.in_range, v, n, 0.0, 45.0, "deg", high_open=True),
    "rtol": lambda v, n: V.optional(V.rtol, v, n), "executor": _executor, "disturbance": _disturbance,
    "population": lambda v, n: V.integer(v, n, minimum=1), "generations": V.nonnegative_int,
    "inject": lambda v, n: V.optional(V.nonnegative_int, v, n), "delta_range": _delta_range, "evolve": _kwargs,
    "verify_body": lambda v, n: V.optional(V.body, v, n), "tol": lambda v, n: positive(v, n, "m"),
    "surface_tol": lambda v, n: V.nonnegative(v, n, "m"), "snap": V.boolean,
    "escape": lambda v, n: V.choice(v, n, CRITERIA), "refine_starts": lambda v, n: V.integer(v, n, minimum=1),
}


class _Checked:
    """Options dataclasses check every field on construction, naming it ``Class.field``; ``coerce`` takes a dict."""

    _check_as: dict = {}

    def __post_init__(self):
        for f in fields(self):
            check = _CHECKS[self._check_as.get(f.name, f.name)]
            object.__setattr__(self, f.name, check(getattr(self, f.name), f"{type(self).__name__}.{f.name}"))

    @classmethod
    def coerce(cls, value, name: str):
        return V.options_object(value, cls, name)


@dataclass(frozen=True)
class SearchOptions(_Checked):
    """The search stage (surface RRT, and the RRT samples of the EA) on the search body.

    Attributes
    ----------
    body : Body or {"fast", "exact", "point_mass"}, optional
        Body of the search (default: the planning body with the fast field).
    tof_mean, tof_std : float [s], optional
        mu_tau, sigma_tau of the transfer time of new edges; default per edge from the local gravity and
        slope (see :mod:`hopopt.planning.rrt`).
    tof_tries : int
        Transfer-time draws per edge before rejection.
    iterations : int
        RRT iteration budget per sample.
    lazy, star : bool
        Lazy edge checks on the shortest path; RRT* rewiring (eager mode only).
    goal_bias : float
        Probability that the RRT's random state is the goal.
    weight : {"delta_v", "chord"}
        SHORTEST_PATH edge weight: launch speed or chord.
    cone_margin_deg : float [deg], optional
        Cone limit of the search is 45 deg minus this (default 3 when the search mesh differs, else 0).
    rtol : float, optional
        Propagation tolerance of search hops (default :data:`hopopt.planning.rrt.SEARCH_RTOL`).
    executor : concurrent.futures.Executor, optional
        Process pool for the search's batched hop solves (the EA's fitness evaluation; the RRT samples and
        the final stage run in this process). Workers rebuild the search body from its mesh and gravity kind
        with default options; results do not depend on the pool or its size.
    disturbance : Force, sequence of Force, callable, (3,) float [m/s^2] or PPoly, optional
        Forces besides the body's gravity (:mod:`hopopt.dynamics.forces`: a binary's primary, SRP, ...), as
        :func:`hopopt.solve_hop` takes them. The whole plan flies under them: the search's hops (RRT and EA),
        the final solve and the verifying re-propagation. The refiners (``"ea+refine"``, ``"ea+scp"``) do
        not take forces yet: those methods raise a ValueError with a disturbance.
    escape : {"paper", "rotating"}
        The launch-speed criterion of the whole plan (:func:`hopopt.escape.launch_speed_limit`): the paper's
        ``|v0| < sqrt(2U)`` or the rotating frame's negative inertial energy. It judges the search's edges (the
        EA's cost too), the refiners' NLPs (``"ea+refine"``, ``"ea+scp"``: ``RefineOptions.escape``, unless
        ``refine=`` sets its own), the final checks and ``PlanResult.margins["escape"]``.
    """

    body: object = None
    tof_mean: float | None = None
    tof_std: float | None = None
    tof_tries: int = 3
    iterations: int = 300
    lazy: bool = True
    star: bool = False
    goal_bias: float = 0.1
    weight: str = "delta_v"
    cone_margin_deg: float | None = None
    rtol: float | None = None
    executor: object = None
    disturbance: object = None
    escape: str = "paper"


@dataclass(frozen=True)
class EAOptions(_Checked):
    """The evolutionary optimiser (methods "ea", "ea+refine", "ea+scp").

    Attributes
    ----------
    population, generations, inject : int
        EA size N, generations after the initial population, samples injected per generation (default N // 2).
    delta_range : (a, b) float [m], optional
        The RRT samples' Delta ~ U(a, b), b <= max_hop (paper, Figure 6); default fixed max_hop.
    evolve : dict, optional
        More settings of :func:`hopopt.planning.evolution.evolve`: fields of
        :class:`~hopopt.planning.evolution.EvolveOptions` by name (``{"variant": "converge"}``; they take
        precedence over the fields above), an ``"options"`` entry (an ``EvolveOptions``, used as it is), and
        ``callback`` / ``hop_penalty`` (:func:`~hopopt.planning.evolution.evolve_keywords` sorts them).
    refine_starts : int
        ``"ea+refine"`` / ``"ea+scp"``: refine up to this many seeds and keep the cheapest refined path that
        succeeds (:func:`~hopopt.planning.evolution.refine_starts`: the EA's best, its corridor re-cut with the
        short remainder hop at the other end, then at the same end, then the next distinct individuals of the
        final population). 1 (default): the EA's best only. Each seed costs one refinement;
        ``PlanResult.stage_results["refine_starts"]`` records each one's outcome (docs/ea_convergence.md).
    """

    population: int = 10
    generations: int = 20
    inject: int | None = None
    delta_range: tuple | None = None
    evolve: dict | None = None
    refine_starts: int = 1


@dataclass(frozen=True)
class VerifyOptions(_Checked):
    """The final stage on the planning body: its points, the re-solve and the verification of every hop.

    Attributes
    ----------
    body : Body, optional
        Body whose exact field re-propagates the final hops (default the planning body).
    tol : float [m]
        Largest accepted arrival miss of the exact re-propagation.
    surface_tol : float [m]
        Start, goal and waypoints within 5 cm of the mesh are projected silently; within ``surface_tol`` (or
        at any distance with ``snap``) they are snapped with a warning (:func:`hopopt.constraints.surface_point`).
    snap : bool
    """

    _check_as = {"body": "verify_body"}

    body: object = None
    tol: float = 0.1
    surface_tol: float = 1.0
    snap: bool = False


#: old plan_path keyword -> (options group, field)
_MOVED = {
    "search_body": ("search", "body"), "tof_mean": ("search", "tof_mean"), "tof_std": ("search", "tof_std"),
    "tof_tries": ("search", "tof_tries"), "rrt_iterations": ("search", "iterations"), "rrt_lazy": ("search", "lazy"),
    "rrt_star": ("search", "star"), "goal_bias": ("search", "goal_bias"), "weight": ("search", "weight"),
    "cone_margin_deg": ("search", "cone_margin_deg"), "search_rtol": ("search", "rtol"),
    "executor": ("search", "executor"), "population": ("ea", "population"), "generations": ("ea", "generations"),
    "inject": ("ea", "inject"), "delta_range": ("ea", "delta_range"), "ea_options": ("ea", "evolve"),
    "verify_body": ("verify", "body"), "verify_tol": ("verify", "tol"), "surface_tol": ("verify", "surface_tol"),
    "snap": ("verify", "snap"), "refine_options": ("refine", None),
}
_GROUPS = {"search": SearchOptions, "ea": EAOptions, "verify": VerifyOptions}


def _fold_deprecated(groups: dict, deprecated: dict) -> dict:
    """Options groups with the deprecated keywords folded in (each warns, naming its new spelling)."""
    unknown = set(deprecated) - set(_MOVED)
    if unknown:
        raise TypeError(f"plan_path() got unexpected keyword argument(s) {sorted(unknown)}")
    out = {g: cls.coerce(groups[g], g) for g, cls in _GROUPS.items()}
    out["refine"] = _kwargs(groups["refine"], "refine")
    moved: dict = {g: {} for g in _GROUPS}
    for old, value in deprecated.items():
        g, f = _MOVED[old]
        new = "refine={...}" if g == "refine" else f"{g}={_GROUPS[g].__name__}({f}=...)"
        warnings.warn(f"plan_path({old}=...) is deprecated, use plan_path(..., {new})", DeprecationWarning,
                      stacklevel=3)
        if g == "refine":
            out["refine"] = _kwargs(value, old)
        else:
            check = _CHECKS["verify_body" if old == "verify_body" else f]
            moved[g][f] = check(value, old)  # the message names the keyword the caller wrote
    for g, kw in moved.items():
        if kw:
            out[g] = replace(out[g], **kw)
    return out


# ------------------------------------------------------------------ stages
@dataclass
class _Problem:
    """A checked planning request."""

    body: object
    method: str
    max_hop: float
    rng: np.random.Generator
    search: SearchOptions
    ea: EAOptions
    refine: dict | None
    verify: VerifyOptions
    progress: bool
    pts: list          # start, waypoints, goal on the planning mesh
    t_all: float
    timings: dict = field(default_factory=lambda: {"rrt": 0.0, "ea": 0.0, "refine": 0.0, "verify": 0.0})
    stage: dict = field(default_factory=lambda: {"rrt": [], "ea": []})


def _problem(body, start, goal, waypoints, max_hop, method, seed, groups, progress, t_all) -> _Problem:
    """Check every argument (one check each) and put the plan's points on the planning mesh."""
    V.body(body, "body")
    method = V.choice(method, "method", METHODS)
    max_hop = positive(max_hop, "max_hop", "m")
    ea = groups["ea"]
    if ea.delta_range is not None and not (ea.delta_range[0] <= ea.delta_range[1] <= max_hop):
        raise ValueError(f"delta_range={tuple(ea.delta_range)!r}: need 0 < a <= b <= max_hop={max_hop:g} m")
    if method != "rrt":
        V.integer(ea.population, "population", minimum=2)
    progress = V.boolean(progress, "progress")
    try:
        if isinstance(waypoints, (str, bytes)):
            raise TypeError
        waypoints = list(waypoints)
    except TypeError:
        raise ValueError(f"waypoints must be a sequence of (3,) points [m], got {waypoints!r}") from None
    rng = V.seed(seed, "seed")
    if method in ("ea+refine", "ea+scp"):
        _refiner(method)
        if groups["search"].disturbance is not None:
            raise ValueError(f"method={method!r} cannot plan under SearchOptions.disturbance yet (its refiner "
                             "ignores forces): use method='rrt' or 'ea', which fly every stage under them")
    start = V.vector3(start, "start")
    goal = V.vector3(goal, "goal")
    wps = [V.vector3(w, f"waypoints[{i}]") for i, w in enumerate(waypoints)]
    vo = groups["verify"]

    pts = []
    for p, name in [(start, "start"), *((w, f"waypoints[{i}]") for i, w in enumerate(wps)), (goal, "goal")]:
        # waypoints are visited, not just approached: one inside the body is an error even with snap
        pts.append(surface_point(body, p, name, tol=vo.surface_tol, snap=vo.snap,
                                 snap_inside=not name.startswith("waypoints"), stacklevel=3))
    if not (not wps and np.linalg.norm(pts[1] - pts[0]) <= SNAP_SILENT):
        for i in range(len(pts) - 1):
            if np.linalg.norm(pts[i + 1] - pts[i]) <= SNAP_SILENT:
                raise ValueError(f"consecutive plan points {i} and {i + 1} coincide within {SNAP_SILENT:g} m "
                                 f"({np.round(pts[i], 3).tolist()}): drop the repeated waypoint")
    return _Problem(body, method, max_hop, rng, groups["search"], ea, groups["refine"], vo, progress, pts, t_all)


def _zero_hop(pb: _Problem) -> PlanResult:
    """The goal is where the rover stands: a zero-hop plan, not a detour (issue 15, class 10)."""
    d = float(np.linalg.norm(pb.pts[1] - pb.pts[0]))
    timings = {"rrt": 0.0, "ea": 0.0, "refine": 0.0, "verify": 0.0, "total": time.perf_counter() - pb.t_all}
    empty = {k: np.array([]) for k in ("escape", "launch_cone_deg", "landing_cone_deg", "clearance", "range",
                                       "verify_miss")}
    return PlanResult(
        hops=[], nodes=np.asarray(pb.pts[:1]), tofs=np.array([]), total_dv=0.0, margins=empty, success=True,
        message=f"goal is {d:.3g} m from the start (<= {SNAP_SILENT:g} m, the silent snapping distance): already "
                "there, no hop needed", method=pb.method, timings=timings, history_best=np.array([]),
        history_mean=np.array([]), hops_solved=0, gravity_evaluations=0, legs=[], search_dv=0.0, refined_dv=None,
        wall_time=timings["total"], search_nodes=np.asarray(pb.pts[:1]))


@dataclass
class _Search:
    """The search body, its gap to the planning mesh and the margins that gap asks for, its hop oracle."""

    body: object
    gap: float
    cone_margin_deg: float
    max_hop: float     # hop range of the search (the mesh gap taken off max_hop)
    oracle: HopOracle
    pts: list          # plan points on the search mesh


def _search_setup(pb: _Problem) -> _Search:
    so = pb.search
    search = _resolve_search_body(pb.body, so.body)
    gap = _mesh_gap(search, pb.body)
    margin = so.cone_margin_deg if so.cone_margin_deg is not None else (0.0 if gap == 0.0 else 3.0)
    oracle = HopOracle(search, tof_mean=so.tof_mean, tof_std=so.tof_std, tof_tries=so.tof_tries,
                       max_cone_deg=45.0 - float(margin), executor=so.executor,
                       **({} if so.rtol is None else {"rtol": so.rtol}),
                       escape=so.escape, **({} if so.disturbance is None else {"disturbance": so.disturbance}))
    spts = [p if gap == 0.0 else search.closest_point(p)[0] for p in pb.pts]
    return _Search(search, gap, margin, pb.max_hop - 2.0 * min(gap, 0.05 * pb.max_hop), oracle, spts)


@dataclass
class _Path:
    """A path on the search body: nodes, transfer times, launch velocities; which nodes are fixed; its legs."""

    nodes: np.ndarray
    tofs: np.ndarray
    v0: np.ndarray
    fixed: list
    legs: list
    history_best: list = field(default_factory=list)
    history_mean: list = field(default_factory=list)

    @property
    def total_dv(self) -> float:
        return float(np.linalg.norm(self.v0, axis=1).sum())


def _search_leg(pb: _Problem, s: _Search, a, b):
    """One leg's path (nodes, tofs, v0s, EA histories) or a failure message."""
    so, ea = pb.search, pb.ea
    if pb.method == "rrt":
        t0 = time.perf_counter()
        r = surface_rrt(s.oracle, a, b, delta=s.max_hop, rng=pb.rng, iterations=so.iterations,
                        goal_bias=so.goal_bias, lazy=so.lazy, star=so.star, weight=so.weight,
                        stop_at_goal=not so.star)
        pb.timings["rrt"] += time.perf_counter() - t0
        pb.stage["rrt"].append(r)
        if not r.success:
            return r.message
        return r.path, r.tofs, [e.v0 for e in r.edges], None
    dr = None if ea.delta_range is None else (min(ea.delta_range[0], s.max_hop), min(ea.delta_range[1], s.max_hop))
    kw = evolve_keywords(ea.evolve or {}, defaults=dict(
        population=ea.population, generations=ea.generations, delta_range=dr, inject=ea.inject,
        rrt_iterations=so.iterations, goal_bias=so.goal_bias, weight=so.weight, progress=pb.progress))
    er = evolve(s.oracle, a, b, max_hop=s.max_hop, rng=pb.rng, **kw)
    pb.timings["rrt"] += er.timings["rrt"]
    pb.timings["ea"] += er.timings["ea"]
    pb.stage["ea"].append(er)
    if not er.success:
        return er.message
    return er.best.nodes, er.best.tofs, [e.v0 for e in er.best.edges], (er.history_best, er.history_mean)


def _search_stage(pb: _Problem, s: _Search) -> _Path | str:
    """Stage 1: the search, leg by leg through the waypoints; the concatenated path or a failure message."""
    nodes_all, tofs_all, v0_all, fixed, legs, hb, hm = [s.pts[0]], [], [], [True], [], [], []
    for leg in range(len(s.pts) - 1):
        out = _search_leg(pb, s, s.pts[leg], s.pts[leg + 1])
        if isinstance(out, str):
            where = f"leg {leg + 1}/{len(s.pts) - 1}" if len(s.pts) > 2 else "path"
            return f"{where}: {out}"
        nodes, tofs, v0s, hist = out
        if hist is not None:
            hb.append(hist[0])
            hm.append(hist[1])
        nodes_all.extend(nodes[1:])
        tofs_all.extend(tofs)
        v0_all.extend(v0s)
        fixed.extend([False] * (len(nodes) - 2) + [True])
        legs.append((len(nodes_all) - len(nodes), len(nodes_all) - 1))
    return _Path(np.asarray(nodes_all), np.asarray(tofs_all, float), np.asarray(v0_all, float), fixed, legs, hb, hm)


def _refine_stage(pb: _Problem, s: _Search, path: _Path) -> tuple[_Path, float | None]:
    """Stage 2: refine the search's path on the search body; (the path to verify, its refined Delta-v or None).

    With ``EAOptions.refine_starts`` > 1 every seed of :func:`~hopopt.planning.evolution.refine_starts` is
    refined and the cheapest accepted result kept (:func:`_pick_refined`); never one costlier than the EA's path.
    """
    if pb.method not in ("ea+refine", "ea+scp"):
        return path, None
    t0 = time.perf_counter()
    # a hair inside the bounds: the optimiser lands on them, the final re-solve must not cross them
    opts = dict(v0=path.v0, waypoint_mask=np.asarray(path.fixed), max_hop=s.max_hop * (1 - 1e-5),
                max_cone_deg=45.0 - max(float(s.cone_margin_deg), REFINE_CONE_SLACK_DEG), polish=False,
                escape=pb.search.escape)  # the plan's criterion in the refiner's NLP (RefineOptions.escape)
    if pb.method == "ea+refine":
        # the final stage re-solves and verifies every hop on the exact field; the refinement checks
        # its returned path on the search field only (an exact re-propagation here would cost as much again)
        opts.update(verify=None, progress=pb.progress)
    from .refine import refine_keywords

    kind = "ipopt" if pb.method == "ea+refine" else "scp"
    if pb.ea.refine_starts == 1:
        kw = refine_keywords(pb.refine or {}, kind, defaults=opts)
        rr = _refiner(pb.method)(s.body, path.nodes, path.tofs, **kw)
        pb.timings["refine"] = time.perf_counter() - t0
        pb.stage["refine"] = rr
        if _accepted(rr, path.total_dv):
            refined = replace(path, nodes=np.asarray(rr.nodes, float), tofs=np.asarray(rr.tofs, float),
                              v0=np.asarray(rr.v0s, float))
            return refined, float(rr.total_dv)
        log.warning("refinement did not improve a feasible path (%s); keeping the EA's best", rr.message)
        return path, None
    from .evolution import refine_starts

    pop = pb.stage["ea"][0].population if len(pb.stage["ea"]) == 1 else ()
    seeds = refine_starts(s.oracle, path.nodes, path.tofs, path.v0, max_hop=s.max_hop, starts=pb.ea.refine_starts,
                          fixed=path.fixed, population=pop)
    results, records = [], []
    for st in seeds:
        t1 = time.perf_counter()
        # a re-cut or a population member may have other hop counts per leg: its own waypoint mask
        mask = np.asarray(_recut(path, st.nodes)[0])
        kw = refine_keywords(pb.refine or {}, kind, defaults={**opts, "v0": st.v0, "waypoint_mask": mask})
        rr = _refiner(pb.method)(s.body, st.nodes, st.tofs, **kw)
        results.append(rr)
        records.append(_start_record(st, rr, time.perf_counter() - t1))
    k = _pick_refined(records, path.total_dv)
    pb.timings["refine"] = time.perf_counter() - t0
    pb.stage["refine_starts"] = records
    pb.stage["refine"] = results[0 if k is None else k]
    if k is None:
        log.warning("no refinement of %d seeds improved a feasible path (%s); keeping the EA's best", len(seeds),
                    "; ".join(f"{r['label']}: {r['message']}" for r in records))
        return path, None
    rr = results[k]
    refined = replace(path, nodes=np.asarray(rr.nodes, float), tofs=np.asarray(rr.tofs, float),
                      v0=np.asarray(rr.v0s, float))
    refined.fixed, refined.legs = _recut(path, refined.nodes)
    return refined, float(rr.total_dv)


def _worst(rr) -> float:
    return max((abs(float(v.amount)) for v in rr.violations), default=0.0)


def _accepted(rr, seed_dv: float) -> bool:
    """A refinement ``plan_path`` takes: success, or cheaper than the seed with only round-off violations."""
    # the final stage re-solves and re-checks every hop, so round-off violations of the optimiser are harmless
    return bool(rr.success or (np.isfinite(rr.total_dv) and rr.total_dv < seed_dv
                               and _worst(rr) <= REFINE_ACCEPT_VIOLATION))


def _start_record(st, rr, wall: float) -> dict:
    """One refinement start's outcome (``PlanResult.stage_results["refine_starts"]``)."""
    return dict(label=st.label, hops=len(st.tofs), seed_dv=st.search_dv, dv=float(rr.total_dv),
                success=bool(rr.success), worst_violation=_worst(rr), message=rr.message, wall=wall,
                chosen=False)


def _pick_refined(records: list, search_dv: float) -> int | None:
    """Index of the cheapest start to keep (its ``chosen`` set), or None.

    A start counts when its refinement succeeded, or (as with one start) is below its own seed with round-off
    violations only; and, except for the search path itself (the first record), when it is at most the search
    path's ``search_dv``: a re-cut seed may be costlier than the EA's path, its refinement must not be.
    Successes are preferred over round-off acceptances.
    """
    best = None
    for k, r in enumerate(records):
        ok = r["success"] or (np.isfinite(r["dv"]) and r["dv"] < r["seed_dv"]
                              and r["worst_violation"] <= REFINE_ACCEPT_VIOLATION)
        if not ok or not np.isfinite(r["dv"]) or (k > 0 and r["dv"] > search_dv):
            continue
        key = (not r["success"], r["dv"])
        if best is None or key < best[0]:
            best = (key, k)
    if best is None:
        return None
    records[best[1]]["chosen"] = True
    return best[1]


def _recut(path: _Path, nodes: np.ndarray) -> tuple[list, list]:
    """(fixed mask, legs) of a refined path whose legs may have other hop counts than ``path``'s.

    The refiners keep fixed nodes where they are, so each of ``path``'s fixed nodes is found, in order, among
    ``nodes``.
    """
    if len(nodes) == len(path.fixed):
        return path.fixed, path.legs
    idx, j = [], 0
    for p in path.nodes[np.asarray(path.fixed)]:
        d = np.linalg.norm(nodes[j:] - p, axis=1)
        j += int(np.argmin(d))
        if d.min() > 1e-6 * max(1.0, float(np.linalg.norm(p))):
            raise RuntimeError(f"refined path lost the fixed node {p.tolist()} (nearest {d.min():.3g} m)")
        idx.append(j)
    fixed = [False] * len(nodes)
    for i in idx:
        fixed[i] = True
    return fixed, list(zip(idx[:-1], idx[1:], strict=True))


@dataclass
class _Final:
    """Stage 3's verified hops on the planning body."""

    hops: list
    nodes: np.ndarray
    total_dv: float
    margins: dict
    ok: bool
    message: str
    hops_solved: int
    gravity_evaluations: int


def _final_fields(pb: _Problem, s: _Search):
    """(fast field or None, exact body) of the final solve."""
    vb = pb.verify.body if pb.verify.body is not None else pb.body
    fast = None
    if _same_mesh(s.body, vb) and s.body.gravity.name != "exact":
        fast = s.body
    elif vb.gravity.name == "exact":
        try:
            fast = vb.fast
        except Exception as exc:  # noqa: BLE001
            log.info("fast field unavailable for the final solve (%s)", exc)
    return fast, vb.exact


def _final_nodes(pb: _Problem, s: _Search, path: _Path) -> np.ndarray:
    """The path's nodes on the planning mesh: the plan's own points where fixed, projections elsewhere."""
    out = path.nodes.copy()
    k_fixed = 0
    for i in range(len(out)):
        if path.fixed[i]:
            out[i] = pb.pts[k_fixed]
            k_fixed += 1
        elif s.gap > 0.0:
            out[i] = pb.body.closest_point(path.nodes[i])[0]
    return out


def _final_hop(pb: _Problem, fields_, r0, rf, tof0: float, v0, i: int, notes: list):
    """Solve hop ``i`` on the planning body, retrying with scaled transfer times; (best hop, solves, evaluations)."""
    fast, exact = fields_
    dist, limits = pb.search.disturbance, HopLimits(escape=pb.search.escape)
    best, n, ev = None, 0, 0
    f, fallback = 1.0, list(REPAIR_TOF_FACTORS)
    for attempt in range(1 + len(REPAIR_TOF_FACTORS)):
        tof = float(tof0) * f
        guess = v0 if best is None or not best.success else best.v0
        if fast is not None:
            h = solve_hop(fast, r0, rf, tof, guess=guess, on_failure="return", disturbance=dist,
                          options=HopOptions(polish_with=exact, surface_tol=pb.verify.surface_tol))
        else:
            h = solve_hop(exact, r0, rf, tof, guess=guess, on_failure="return", disturbance=dist,
                          options=HopOptions(surface_tol=pb.verify.surface_tol))
        n += 1
        ev += h.gravity_evaluations
        if best is None:
            best = h
        if limits.admissible(h, exact):
            best = h
            if attempt:
                notes.append(f"hop {i}: repaired with tof x{f:.3g}")
            break
        worst = max(h.launch_angle, h.landing_angle)
        cone = PAPER_LIMITS.max_cone
        if h.success and worst > cone and h.delta_v < limits.speed_limit(h, exact):
            # too flat on this mesh: lengthen the flight toward 3 deg inside the cone (flat-ground tof^2 ~ cot)
            g = math.sqrt(math.tan(min(worst, math.radians(89.0))) / math.tan(cone - math.radians(3.0)))
            f *= min(max(g, 1.05), 2.0)
        else:
            f = fallback.pop(0) if fallback else f * 0.9
    return best, n, ev


def _final_stage(pb: _Problem, s: _Search, path: _Path, fields_) -> _Final:
    """Stage 3: re-solve every hop on the planning body, check it (:class:`HopLimits`) and verify it."""
    nodes = _final_nodes(pb, s, path)
    hops, misses, notes = [], [], []
    n_final = ev_final = 0
    it = range(len(path.tofs))
    if pb.progress:
        from tqdm.auto import tqdm
        it = tqdm(it, desc="verify", unit="hop", leave=False)
    for i in it:
        best, n, ev = _final_hop(pb, fields_, nodes[i], nodes[i + 1], path.tofs[i], path.v0[i], i, notes)
        n_final += n
        ev_final += ev
        hops.append(best)
        misses.append(best.verify(fields_[1], disturbance=pb.search.disturbance) if best.success else float("inf"))
    # the paper's cones and clearance, the plan's escape criterion, and the hop range
    limits = HopLimits(max_chord=pb.max_hop, escape=pb.search.escape)
    cone = limits.max_cone
    chords = np.linalg.norm(np.diff(nodes, axis=0), axis=1)
    margins = {
        "escape": np.array([limits.speed_limit(h, fields_[1]) - h.delta_v for h in hops]),
        "launch_cone_deg": np.array([math.degrees(cone - h.launch_angle) for h in hops]),
        "landing_cone_deg": np.array([math.degrees(cone - h.landing_angle) for h in hops]),
        "clearance": np.array([h.clearance for h in hops]),
        "range": pb.max_hop - chords,
        "verify_miss": np.array(misses),
    }
    problems = []
    for i, h in enumerate(hops):
        why = [v.message for v in limits.violations(h, fields_[1])]
        if not misses[i] <= pb.verify.tol:
            why.append(f"exact re-propagation misses by {misses[i]:.3g} m > verify_tol {pb.verify.tol:g} m")
        if why:
            problems.append(f"hop {i}: " + "; ".join(why))
    total = float(sum(h.delta_v for h in hops))
    if not problems:
        msg = f"{len(hops)} admissible hops, total Delta-v {total:.5g} m/s, verified on the exact field"
    else:
        msg = f"{len(problems)} of {len(hops)} hops fail on the planning body: " + " | ".join(problems)
    if notes:
        msg += " (" + "; ".join(notes) + ")"
    return _Final(hops, nodes, total, margins, not problems, msg, n_final, ev_final)


def _verify_stage(pb: _Problem, s: _Search, path: _Path, ea_path: _Path, refined_dv) -> _Final:
    """Stage 3 on the (refined) path; when a refined path fails there, on the EA's path instead."""
    t0 = time.perf_counter()
    fields_ = _final_fields(pb, s)
    fin = _final_stage(pb, s, replace(path, tofs=path.tofs.copy()), fields_)
    if not fin.ok and refined_dv is not None:
        # the optimiser pushes constraints to their bounds on the search mesh; fall back to the EA's path
        alt = _final_stage(pb, s, replace(ea_path, tofs=ea_path.tofs.copy()), fields_)
        n, ev = fin.hops_solved + alt.hops_solved, fin.gravity_evaluations + alt.gravity_evaluations
        if alt.ok:
            alt.message = f"{alt.message} (EA path: the refined path failed on the planning body: {fin.message})"
            fin = alt
            pb.stage["refine_rejected"] = True
        fin.hops_solved, fin.gravity_evaluations = n, ev
    pb.timings["verify"] = time.perf_counter() - t0
    return fin


def _summed(hist: list) -> np.ndarray:
    """EA cost histories of the legs summed per generation (shorter legs padded with their last value)."""
    if not hist:
        return np.array([])
    n = max(len(h) for h in hist)
    return np.sum([np.pad(h, (0, n - len(h)), mode="edge") for h in hist], axis=0)


def _failed(pb: _Problem, s: _Search, msg: str) -> PlanResult:
    pb.timings["total"] = time.perf_counter() - pb.t_all
    return PlanResult(
        hops=[], nodes=np.asarray(pb.pts), tofs=np.array([]), total_dv=float("nan"), margins={}, success=False,
        message=msg, method=pb.method, timings=pb.timings, history_best=np.array([]), history_mean=np.array([]),
        hops_solved=s.oracle.hops_solved, gravity_evaluations=s.oracle.gravity_evaluations, legs=[],
        wall_time=pb.timings["total"], stage_results=pb.stage)


def plan_path(body, start, goal, *, waypoints=(), max_hop: float = 50.0, method: str = "rrt", seed=None,
              search: SearchOptions | dict | None = None, ea: EAOptions | dict | None = None,
              refine: dict | None = None, verify: VerifyOptions | dict | None = None, progress: bool = False,
              **deprecated) -> PlanResult:
    """Plan a sequence of admissible ballistic hops from ``start`` to ``goal`` through ``waypoints``.

    A pipeline of named stages (module docstring): checks and points on the mesh (:func:`_problem`), the
    search (:func:`_search_stage`), the refinement (:func:`_refine_stage`) and the final solve and verification
    (:func:`_verify_stage`).

    Parameters
    ----------
    body : Body
        Planning body: its mesh holds the nodes and its exact field verifies the hops.
    start, goal : (3,) float [m]
        Surface points, body frame (the off-surface policy: :class:`VerifyOptions` ``surface_tol``, ``snap``).
    waypoints : sequence of (3,) float [m]
        Visited in order (each leg planned separately, then concatenated).
    max_hop : float [m]
        Hop range Delta: no chord exceeds it; also the RRT step.
    method : {"rrt", "ea", "ea+refine", "ea+scp"}
    seed : int or numpy.random.Generator, optional
        Same seed, same plan (bit for bit), independent of ``search.executor``.
    search : SearchOptions or dict, optional
        The search stage: search body, transfer-time draws, RRT budget and modes, cone margin, process pool.
    ea : EAOptions or dict, optional
        The evolutionary optimiser: population, generations, injection, Delta range, more ``evolve`` options.
    refine : dict, optional
        Settings of the refinement function (``"ea+refine"``: :func:`~hopopt.planning.refine.refine_ipopt`,
        ``"ea+scp"``: :func:`~hopopt.planning.scp.refine_scp`), flat by field name (``{"max_iter": 50,
        "n_intervals": 2}``) or as its options objects (``{"options": RefineOptions(...), "ipopt":
        IpoptOptions(...)}``); :func:`hopopt.planning.refine.refine_keywords` sorts them. plan_path's own
        defaults for it (the cone limit less the search margin, no polish, the search field's checks only)
        yield to both, an options object counting as the whole choice for its fields.
    verify : VerifyOptions or dict, optional
        The final stage: verification body and tolerance, the points' ``surface_tol`` and ``snap``.
    progress : bool
        tqdm bars.
    **deprecated
        The keywords of before issue 16 (``rrt_iterations``, ``population``, ``verify_tol``, ``snap``,
        ``executor``, ...) still work for one release, each with a ``DeprecationWarning`` naming its new place.

    Returns
    -------
    PlanResult
        ``success=False`` with the reason when no path is found within the budgets.

    Raises
    ------
    ValueError
        Bad input: points off the surface beyond ``surface_tol`` (without ``snap``), ``max_hop <= 0``, an
        unknown method, a waypoint inside the body; every option names itself.
    NotImplementedError
        A refinement method whose module is not available.
    """
    t_all = time.perf_counter()
    groups = _fold_deprecated({"search": search, "ea": ea, "refine": refine, "verify": verify}, deprecated)
    pb = _problem(body, start, goal, waypoints, max_hop, method, seed, groups, progress, t_all)
    if len(pb.pts) == 2 and np.linalg.norm(pb.pts[1] - pb.pts[0]) <= SNAP_SILENT:
        return _zero_hop(pb)
    s = _search_setup(pb)
    found = _search_stage(pb, s)
    if isinstance(found, str):
        return _failed(pb, s, found)
    path, refined_dv = _refine_stage(pb, s, found)
    fin = _verify_stage(pb, s, path, found, refined_dv)
    pb.timings["total"] = time.perf_counter() - t_all
    return PlanResult(
        hops=fin.hops, nodes=fin.nodes, tofs=np.array([h.tof for h in fin.hops]), total_dv=fin.total_dv,
        margins=fin.margins, success=fin.ok, message=fin.message, method=pb.method, timings=pb.timings,
        history_best=_summed(found.history_best), history_mean=_summed(found.history_mean),
        hops_solved=s.oracle.hops_solved + fin.hops_solved,
        gravity_evaluations=s.oracle.gravity_evaluations + fin.gravity_evaluations,
        legs=(found if pb.stage.get("refine_rejected") else path).legs,
        search_dv=found.total_dv, refined_dv=refined_dv, wall_time=pb.timings["total"], search_nodes=path.nodes,
        stage_results=pb.stage)
