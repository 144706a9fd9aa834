"""Surface RRT of admissible ballistic hops (Kalita & Thangavelautham, Figure 4).

The tree's vertices lie on the mesh; an edge is a ballistic hop solved by
:func:`hopopt.hop.solve_hop` with a transfer time drawn from
``tau ~ N(mu_tau, sigma_tau^2)`` (truncated to positive values), and it exists
only when the hop is *admissible*: converged, launch speed below the local
escape speed, launch and landing cone angles <= 45 deg from the local surface
normal, and an arc that stays above the mesh (positive clearance).

Two growth modes:

* eager (``lazy=False``): every STEER step solves its hop before the vertex is
  added (the brief's reading of Figure 4); a few ``tau`` draws are tried before
  the sample is rejected. ``star=True`` adds RRT* parent choice and rewiring.
* lazy (``lazy=True``, default of the planners): the tree is grown
  geometrically (chords <= Delta), the candidate graph adds every node pair
  within Delta, and only the edges on the current shortest path are solved;
  an inadmissible edge is removed and the path re-planned (Lazy PRM, Bohlin &
  Kavraki 2000). This costs about one hop solve per hop of the returned path
  instead of one per tree vertex.

Defaults for the transfer time (why): on flat ground with normal gravity g a
hop of length d launched at elevation e above the chord takes
``sqrt(2 d tan(e) / g)``; e = 45 deg is both the minimum-speed hop and the edge
of the paper's 45 deg cone. On curved or sloped terrain the chord makes angles
phi_0, phi_f with the local normals at its ends (90 deg on flat ground), and the
cones hold when e >= max(phi_0, phi_f) - 45 deg. The mean transfer time is the
flat-ground time at ``e = clip(max(phi_0, phi_f) - 45 deg + TOF_ELEVATION_MARGIN_DEG,
30, 75) deg`` (55 deg on flat ground, about 1.2 sqrt(2 d / g)), and
``sigma_tau = 0.15 mu_tau``. g is the normal component of gravity plus
centrifugal acceleration at the launch point.
"""

from __future__ import annotations

import logging
import math
import time
import warnings
from dataclasses import dataclass, field

import numpy as np
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import dijkstra
from scipy.spatial import cKDTree

from .. import _validate as V
from ..constraints import PAPER_LIMITS, HopLimits
from ..escape import CRITERIA, launch_speed_limit
from ..geometry import local_normals
from ..hop import HopOptions, arc_clearance, solve_hop

log = logging.getLogger(__name__)

#: elevation above the chord of the default mean hop, beyond the one that touches the 45 deg cones [deg]
TOF_ELEVATION_MARGIN_DEG = 10.0
#: sigma_tau / mu_tau
TOF_REL_STD = 0.15
#: draws of tau tried per edge before it is rejected
TOF_TRIES = 3
#: smallest factor on tau of a retry after a cone violation (steeper arc) instead of a fresh draw
RETRY_TOF_FACTOR = 1.1
#: a retry aims at this many degrees inside the cone
RETRY_TARGET_MARGIN_DEG = 6.0
#: lazy mode: after a failed check, check again once this many vertices were added
LAZY_RECHECK = 25
#: shortest tau relative to mu_tau (truncation of the normal draw)
TOF_MIN_FRACTION = 0.3
#: search-stage hop solver settings (the final plan is re-solved at the library defaults)
SEARCH_RTOL = 1e-7
SEARCH_TOL = 0.02
#: hop options of a search edge: no clearance in the solve (computed after the cheaper checks), 2 m surface_tol
_EDGE_OPTIONS = HopOptions(clearance=False, surface_tol=2.0)
#: STEER rejects new vertices closer than this fraction of Delta to their parent
MIN_STEP_FRACTION = 0.2


def __getattr__(name):
    if name == "MAX_CONE":  # deprecated module constant
        _deprecated("hopopt.planning.rrt.MAX_CONE", "hopopt.constraints.PAPER_LIMITS.max_cone (radians)")
        return PAPER_LIMITS.max_cone
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def _key(p: np.ndarray) -> bytes:
    return np.ascontiguousarray(p, dtype=float).tobytes()


@dataclass
class Edge:
    """A hop attempted by the planner (a summary of a :class:`~hopopt.hop.HopResult`).

    Attributes
    ----------
    r0, rf : (3,) float [m]
    tof : float [s]
    v0 : (3,) float [m/s] or None
        Launch velocity (None when the solver raised).
    success : bool
        The shooting method converged.
    message : str
    escape_speed : float [m/s]
        The launch-speed limit of ``r0`` under the search's criterion (``limits.escape``, see
        :attr:`escape_criterion`): sqrt(2 U(r0)) for the paper's, the rotating-frame limit along ``v0``
        (:func:`hopopt.escape.launch_speed_limit`) for ``"rotating"``; so every user of it (the retry rule, the
        EA's cost, :class:`~hopopt.constraints.HopLimits`) applies the one criterion.
    launch_angle, landing_angle : float [rad]
    clearance : float [m]
        NaN when not computed (the cheaper checks already failed).
    gravity_evaluations : int
    wall_time : float [s]
    vf : (3,) float [m/s] or None
        Arrival velocity (None when the solver raised); for landing costs (:class:`hopopt.touchdown.LandingPenalty`).
    """

    r0: np.ndarray
    rf: np.ndarray
    tof: float
    v0: np.ndarray | None
    success: bool
    message: str
    escape_speed: float = float("nan")
    launch_angle: float = float("nan")
    landing_angle: float = float("nan")
    clearance: float = float("nan")
    gravity_evaluations: int = 0
    wall_time: float = 0.0
    limits: HopLimits = PAPER_LIMITS
    vf: np.ndarray | None = None

    @property
    def delta_v(self) -> float:
        """|v0| [m/s] (inf when unsolved)."""
        return float(np.linalg.norm(self.v0)) if self.v0 is not None else float("inf")

    @property
    def chord(self) -> float:
        """|rf - r0| [m]."""
        return float(np.linalg.norm(self.rf - self.r0))

    @property
    def escape_criterion(self) -> str:
        """The criterion of :attr:`escape_speed`: ``limits.escape`` (``"paper"`` when speed is not limited)."""
        return self.limits.escape or "paper"

    @property
    def cone_max(self) -> float:
        """Deprecated: ``limits.max_cone`` [rad]."""
        _deprecated("Edge.cone_max", "Edge.limits.max_cone (radians) or Edge.limits.max_cone_deg")
        return self.limits.max_cone

    @property
    def clearance_min(self) -> float:
        """Deprecated: ``limits.min_clearance`` [m]."""
        _deprecated("Edge.clearance_min", "Edge.limits.min_clearance")
        return self.limits.min_clearance

    def check(self) -> list:
        """What the hop breaks under its search ``limits``, as :class:`hopopt.constraints.Violation`."""
        return self.limits.violations(self)

    @property
    def violations(self) -> list[str]:
        """Reasons the hop is not admissible (empty when it is); messages of :meth:`check`."""
        return [v.message for v in self.check()]

    @property
    def admissible(self) -> bool:
        """Converged, below escape speed, both cones within the limit and clear of the mesh (:meth:`check`)."""
        return not self.check()


def _deprecated(old: str, new: str, stacklevel: int = 3) -> None:
    warnings.warn(f"{old} is deprecated, use {new}", DeprecationWarning, stacklevel=stacklevel)


def solve_edge(body, r0, rf, tof, guess=None, *, rtol=SEARCH_RTOL, tol=SEARCH_TOL, limits: HopLimits | None = None,
               disturbance=None, **deprecated) -> Edge:
    """Solve one hop on ``body`` and summarise it as an :class:`Edge` judged by ``limits`` (default the paper's).

    The arc's clearance (a surface query along it) is computed only when no other limit is broken: an edge that
    fails a cheaper check keeps a NaN clearance, which :class:`~hopopt.constraints.HopLimits` reports as not
    computed. ``cone_max`` [rad] and ``clearance_min`` [m] are deprecated spellings of
    ``limits=HopLimits(max_cone_deg=..., min_clearance=...)``. ``disturbance``: forces besides gravity, as
    :func:`hopopt.solve_hop` takes them.
    """
    limits = _limits_from(limits, deprecated, "solve_edge")
    t0 = time.perf_counter()
    try:
        res = solve_hop(body, r0, rf, tof, on_failure="return", guess=guess, rtol=rtol, tol=tol,
                        disturbance=disturbance, options=_EDGE_OPTIONS)
    except (ValueError, RuntimeError, ArithmeticError, np.linalg.LinAlgError) as exc:
        return Edge(np.asarray(r0, float), np.asarray(rf, float), float(tof), None, False,
                    f"{type(exc).__name__}: {exc}", wall_time=time.perf_counter() - t0, limits=limits)
    e = Edge(res.r0, res.rf, float(tof), np.asarray(res.v0, float), bool(res.success), res.message,
             _escape_speed(body, res, limits), float(res.launch_angle), float(res.landing_angle), float("nan"),
             int(res.gravity_evaluations), 0.0, limits, np.asarray(res.vf, float))
    if res._traj is not None and all(v.name == "clearance" for v in e.check()):
        e.clearance = float(arc_clearance(body, res._traj, res.r0, res.rf))
    e.wall_time = time.perf_counter() - t0
    return e


def _escape_speed(body, res, limits: HopLimits) -> float:
    """The launch-speed limit of a solved hop under ``limits.escape`` (the hop's own sqrt(2U) for the paper's)."""
    if (limits.escape or "paper") == "paper":
        return float(res.escape_speed)
    v0 = np.asarray(res.v0, float)
    return float(launch_speed_limit(body, res.r0, v0 if np.linalg.norm(v0) > 0 else None, limits.escape))


def _limits_from(limits, deprecated: dict, where: str) -> HopLimits:
    """``limits``, or the one the deprecated ``cone_max`` [rad] / ``clearance_min`` [m] keywords describe."""
    unknown = set(deprecated) - {"cone_max", "clearance_min"}
    if unknown:
        raise TypeError(f"{where}() got unexpected keyword argument(s) {sorted(unknown)}")
    if not deprecated:
        return PAPER_LIMITS if limits is None else limits
    if limits is not None:
        raise ValueError(f"{where}: pass limits= or the deprecated cone_max/clearance_min, not both")
    kw = {}
    if "cone_max" in deprecated:
        _deprecated(f"{where}(cone_max=...) [rad]", "limits=HopLimits(max_cone_deg=...) [deg]", 4)
        kw["max_cone_deg"] = math.degrees(V.real(deprecated["cone_max"], "cone_max", "rad"))
    if "clearance_min" in deprecated:
        _deprecated(f"{where}(clearance_min=...)", "limits=HopLimits(min_clearance=...)", 4)
        kw["min_clearance"] = deprecated["clearance_min"]
    return HopLimits(**kw)


# ------------------------------------------------------------------ worker side (process pools)
def _solve_batch(spec, tasks, options):
    """Solve ``tasks`` in a worker on the body of ``spec`` (rebuilt once per worker, cached by content hash)."""
    from ..parallel import get_body

    body = get_body(spec)
    return [solve_edge(body, r0, rf, tof, guess, **options) for r0, rf, tof, guess in tasks]


class HopOracle:
    """Solves, screens and caches the planner's hops on one (search) body.

    Parameters
    ----------
    body : Body
        Field and mesh the search uses (e.g. ``body.with_gravity("fast")`` or a decimated model).
    tof_mean, tof_std : float [s], optional
        Fixed ``mu_tau`` and ``sigma_tau``; default per edge from the local gravity (module docstring).
    tof_tries : int
        Draws of tau per edge before rejection.
    max_cone_deg : float [deg]
        Cone limit of the search (45 in the paper; lower it to leave a margin for a finer final mesh).
        ``cone_max_deg`` is its deprecated spelling.
    min_clearance : float [m]
        Smallest admissible clearance of the search (deprecated spelling ``clearance_min``).
    rtol, tol : float
        Propagation tolerance and arrival miss [m] of search hops.
    executor : concurrent.futures.Executor, optional
        Process pool for :meth:`solve_many`; results do not depend on it.
    disturbance : optional
        Forces besides gravity every search hop flies under (as :func:`hopopt.solve_hop` takes them).
    escape : {"paper", "rotating"}
        The launch-speed criterion of the search (:func:`hopopt.escape.launch_speed_limit`): every edge's
        ``escape_speed`` is its limit under it, and its admissibility checks it.

    Attributes
    ----------
    limits : HopLimits
        The search's admissibility limits.
    hops_solved, cache_hits, gravity_evaluations : int
    solve_time : float [s]
        Summed wall time of hop solves (in workers when parallel).
    """

    def __init__(self, body, *, tof_mean=None, tof_std=None, tof_tries: int = TOF_TRIES, max_cone_deg: float = 45.0,
                 min_clearance: float = 0.0, rtol: float = SEARCH_RTOL, tol: float = SEARCH_TOL, executor=None,
                 disturbance=None, escape: str = "paper", **deprecated):
        for old, new in (("cone_max_deg", "max_cone_deg"), ("clearance_min", "min_clearance")):
            if old in deprecated:
                _deprecated(f"HopOracle({old}=...)", f"HopOracle({new}=...)")
                if new == "max_cone_deg":
                    max_cone_deg = deprecated.pop(old)
                else:
                    min_clearance = deprecated.pop(old)
        if deprecated:
            raise TypeError(f"HopOracle() got unexpected keyword argument(s) {sorted(deprecated)}")
        self.body = V.body(body)
        self.tof_mean = V.optional(V.positive, tof_mean, "tof_mean", "s")
        self.tof_std = V.optional(V.nonnegative, tof_std, "tof_std", "s")
        self.tof_tries = V.positive_int(tof_tries, "tof_tries")
        if executor is not None and not callable(getattr(executor, "submit", None)):
            raise ValueError(f"executor must be a concurrent.futures.Executor (with .submit), got "
                             f"{type(executor).__name__}")
        #: the search's admissibility limits (every edge is judged by them)
        self.limits = HopLimits(max_cone_deg=max_cone_deg, min_clearance=min_clearance,
                                escape=V.choice(escape, "escape", CRITERIA))
        self.options = dict(rtol=V.rtol(rtol, "rtol"), tol=V.positive(tol, "tol", "m"), limits=self.limits,
                            **({} if disturbance is None else {"disturbance": disturbance}))
        self.executor = executor
        self._cache: dict = {}
        self._gn: dict = {}
        self.hops_solved = 0
        self.cache_hits = 0
        self.gravity_evaluations = 0
        self.solve_time = 0.0

    # -------------------------------------------------------------- transfer times
    def _local(self, r: np.ndarray) -> tuple[float, np.ndarray]:
        k = _key(r)
        out = self._gn.get(k)
        if out is None:
            b = self.body
            n = local_normals(b.surface, np.asarray(r, float)[None], b.normal_radius)[0]
            w = b.omega
            a = b.acceleration(r) - np.cross(w, np.cross(w, r))
            g = abs(float(a @ n)) or float(np.linalg.norm(a))
            out = self._gn[k] = (g, n)
        return out

    def normal_gravity(self, r: np.ndarray) -> float:
        """|normal component| of gravity + centrifugal acceleration at surface point ``r`` [m/s^2] (cached)."""
        return self._local(r)[0]

    def tof_params(self, r0, rf) -> tuple[float, float]:
        """(mu_tau, sigma_tau) [s] for the hop r0 -> rf."""
        if self.tof_mean is not None:
            mu = self.tof_mean
            return mu, (self.tof_std if self.tof_std is not None else TOF_REL_STD * mu)
        r0 = np.asarray(r0, float)
        rf = np.asarray(rf, float)
        c = rf - r0
        d = max(float(np.linalg.norm(c)), 1e-6)
        u = c / d
        g0, n0 = self._local(r0)
        _, nf = self._local(rf)
        phi = math.degrees(max(math.acos(np.clip(u @ n0, -1, 1)), math.acos(np.clip(-u @ nf, -1, 1))))
        elev = min(max(phi - 45.0 + TOF_ELEVATION_MARGIN_DEG, 30.0), 75.0)
        mu = math.sqrt(2.0 * d * math.tan(math.radians(elev)) / g0)
        return mu, (self.tof_std if self.tof_std is not None else TOF_REL_STD * mu)

    def sample_tof(self, rng, r0, rf) -> float:
        """One draw of tau ~ N(mu, sigma^2), redrawn below TOF_MIN_FRACTION * mu [s]."""
        mu, sd = self.tof_params(r0, rf)
        for _ in range(20):
            t = mu + sd * float(rng.standard_normal())
            if t > TOF_MIN_FRACTION * mu:
                return t
        return mu

    # -------------------------------------------------------------- solving
    def cached(self, r0, rf, tof):
        return self._cache.get((_key(r0), _key(rf), float(tof)))

    def solve(self, r0, rf, tof, guess=None) -> Edge:
        """Solve (or fetch) one hop; cached by (r0, rf, tof) bit patterns."""
        k = (_key(r0), _key(rf), float(tof))
        e = self._cache.get(k)
        if e is not None:
            self.cache_hits += 1
            return e
        e = solve_edge(self.body, r0, rf, tof, guess, **self.options)
        self._store(k, e)
        return e

    def _store(self, k, e: Edge) -> None:
        self._cache[k] = e
        self.hops_solved += 1
        self.gravity_evaluations += e.gravity_evaluations
        self.solve_time += e.wall_time

    def solve_many(self, tasks) -> list[Edge]:
        """Solve a list of ``(r0, rf, tof, guess)`` (in a process pool when one is set); same results either way."""
        tasks = list(tasks)
        keys = [(_key(a), _key(b), float(t)) for a, b, t, _ in tasks]
        todo, seen = [], set()
        for k, t in zip(keys, tasks, strict=True):
            if k not in self._cache and k not in seen:
                seen.add(k)
                todo.append((k, t))
        if todo:
            if self.executor is None or len(todo) == 1:
                for k, (a, b, t, g) in todo:
                    self._store(k, solve_edge(self.body, a, b, t, g, **self.options))
            else:
                from ..parallel import body_spec

                # the body goes to workers by content (hashed per call: a body changed in place gets a new
                # token), never by id: a persistent worker must not reuse a stale body
                spec = body_spec(self.body)
                chunk = max(1, math.ceil(len(todo) / (4 * getattr(self.executor, "_max_workers", 2))))
                futs = [self.executor.submit(_solve_batch, spec, [t for _, t in todo[i:i + chunk]], self.options)
                        for i in range(0, len(todo), chunk)]
                out = [e for f in futs for e in f.result()]
                for (k, _), e in zip(todo, out, strict=True):
                    self._store(k, e)
        self.cache_hits += len(tasks) - len(todo)
        return [self._cache[k] for k in keys]

    def connect(self, rng, r0, rf) -> tuple[Edge | None, Edge | None]:
        """Try ``tof_tries`` draws of tau for r0 -> rf; (first admissible edge or None, last attempt)."""
        last = None
        guess = None
        tof = self.sample_tof(rng, r0, rf)
        for _ in range(self.tof_tries):
            e = self.solve(r0, rf, tof, guess)
            last = e
            if e.admissible:
                return e, e
            if e.v0 is not None and e.success:
                guess = e.v0
                worst = max(e.launch_angle, e.landing_angle)
                if worst > e.limits.max_cone and e.delta_v < e.escape_speed:
                    # too flat: a longer flight is steeper. Flat ground: tof^2 ~ tan(elevation) = 1/tan(angle
                    # from the normal), so aim at RETRY_TARGET_MARGIN_DEG inside the cone.
                    target = max(e.limits.max_cone - math.radians(RETRY_TARGET_MARGIN_DEG), math.radians(10.0))
                    f = math.sqrt(math.tan(min(worst, math.radians(89.0))) / math.tan(target))
                    tof = tof * min(max(f, RETRY_TOF_FACTOR), 2.5)
                    continue
            tof = self.sample_tof(rng, r0, rf)
        return None, last


# ------------------------------------------------------------------ geometry
def steer(body, r_near: np.ndarray, r_rand: np.ndarray, delta: float, *, min_step: float = 0.0):
    """A surface point from ``r_near`` toward ``r_rand`` with chord <= ``delta`` [m] (None if too short).

    The point ``r_near + min(|d|, delta) d/|d|`` is put back on the mesh
    (closest point); if the projection lengthened the chord beyond ``delta``
    the step is shortened and projected again.
    """
    d = r_rand - r_near
    L = float(np.linalg.norm(d))
    if L < 1e-9:
        return None
    step = min(L, delta)
    q = None
    for _ in range(4):
        p = r_near + d * (step / L)
        q = body.closest_point(p)[0]
        c = float(np.linalg.norm(q - r_near))
        if c <= delta:
            break
        step *= 0.97 * delta / c
    else:
        return None
    if float(np.linalg.norm(q - r_near)) < min_step:
        return None
    return q


class _Nearest:
    """Nearest-vertex queries: a cKDTree over most vertices plus a linear scan of the newest ones."""

    def __init__(self, first: np.ndarray, rebuild: int = 32):
        self.pts = [np.asarray(first, float)]
        self.rebuild = rebuild
        self.tree = None
        self.n_tree = 0

    def add(self, p):
        self.pts.append(np.asarray(p, float))
        if len(self.pts) - self.n_tree > self.rebuild:
            self.tree = cKDTree(np.asarray(self.pts))
            self.n_tree = len(self.pts)

    def query(self, p) -> int:
        best_i, best_d = -1, np.inf
        if self.tree is not None:
            best_d, best_i = self.tree.query(p)
        if self.n_tree < len(self.pts):
            tail = np.asarray(self.pts[self.n_tree:])
            dd = np.linalg.norm(tail - p, axis=1)
            j = int(np.argmin(dd))
            if dd[j] < best_d:
                best_d, best_i = dd[j], self.n_tree + j
        return int(best_i)

    def within(self, p, radius) -> list[int]:
        P = np.asarray(self.pts)
        return np.nonzero(np.linalg.norm(P - p, axis=1) <= radius)[0].tolist()


# ------------------------------------------------------------------ RRT
@dataclass
class RRTResult:
    """A surface RRT and the shortest admissible path it holds.

    Attributes
    ----------
    nodes : (m, 3) float [m]
        Tree vertices (index 0: start; the goal is appended when reached).
    parent : (m,) int
        Tree parent of each vertex (-1 for the root).
    path : (n+1, 3) float [m] or None
        Start, intermediate vertices, goal.
    edges : list of Edge
        The path's hops.
    success : bool
    message : str
    iterations : int
        RRT iterations run.
    edges_tried : int
        Edge admissibility checks (each up to ``tof_tries`` hop solves).
    weight : str
    cost : float
        Path weight: total Delta-v [m/s] or length [m].
    wall_time : float [s]
    """

    nodes: np.ndarray
    parent: np.ndarray
    path: np.ndarray | None
    edges: list
    success: bool
    message: str
    iterations: int
    edges_tried: int
    weight: str
    cost: float
    wall_time: float
    delta: float = float("nan")
    tree_edges: list = field(default_factory=list)

    @property
    def tofs(self) -> np.ndarray:
        """(n,) float [s] transfer times of the path's hops."""
        return np.array([e.tof for e in self.edges])

    @property
    def total_dv(self) -> float:
        """Sum of launch speeds [m/s]."""
        return float(sum(e.delta_v for e in self.edges))

    @property
    def total_delta_v(self) -> float:
        """Deprecated spelling of :attr:`total_dv`."""
        _deprecated("RRTResult.total_delta_v", "RRTResult.total_dv")
        return self.total_dv


def _edge_weight(e: Edge, weight: str) -> float:
    return e.delta_v if weight == "delta_v" else e.chord


def _shortest(n: int, wts: dict, src: int, dst: int):
    if not wts:
        return None
    ij = np.array(list(wts.keys()), dtype=np.int64)
    w = np.array(list(wts.values()), dtype=float)
    G = csr_matrix((np.maximum(w, 1e-12), (ij[:, 0], ij[:, 1])), shape=(n, n))
    dist, pred = dijkstra(G, directed=True, indices=src, return_predecessors=True)
    if not np.isfinite(dist[dst]):
        return None
    path = [dst]
    while path[-1] != src:
        path.append(int(pred[path[-1]]))
    return path[::-1], float(dist[dst])


@dataclass(frozen=True)
class LazyChecks:
    """Lazy mode of :func:`surface_rrt` with a budget of edge checks (``lazy=True`` is ``LazyChecks()``).

    Attributes
    ----------
    max_edge_checks : int, optional
        Budget of edge checks (default 60).
    """

    max_edge_checks: int | None = None

    def __post_init__(self):
        object.__setattr__(self, "max_edge_checks",
                           V.optional(V.positive_int, self.max_edge_checks, "max_edge_checks"))


class _Tree:
    """State of one surface RRT run: vertices, parents, costs, the proven edges and the lazy checks' memory."""

    def __init__(self, oracle, start, goal, delta, rng, iterations, goal_bias, weight, verify, budget):
        self.oracle, self.start, self.goal, self.delta, self.rng = oracle, start, goal, delta, rng
        self.iterations, self.weight, self.verify = iterations, weight, verify
        self.t0 = time.perf_counter()
        self.body = oracle.body
        self.nodes = [start]
        self.parent = [-1]
        self.nn = _Nearest(start)
        self.rand = self.body.sample_surface(int(iterations), seed=int(rng.integers(2**63)))[0]
        self.bias = rng.random(int(iterations)) < goal_bias
        self.wts: dict = {}
        self.edges: dict = {}
        self.tried = 0
        self.goal_links: dict = {}
        self.cost = [0.0]
        # a step shorter than this fraction of Delta (or of the body's size when Delta exceeds it) adds little;
        # Delta alone would reject every step on a body smaller than Delta / MIN_STEP_FRACTION
        self.min_step = MIN_STEP_FRACTION * min(delta, float(self.body.radius))
        self.lazy_state = {"proven": {}, "bad": set(), "tried": 0, "exhausted": False, "last": None,
                           "budget": int(budget) if budget is not None else 60}
        self.k_done = 0
        self.last_check = 0
        self.reached = False
        self.goal_in_tree = False

    def lazy_check(self):
        """Shortest admissible path of the candidate graph now; None when growth should go on."""
        self.last_check = len(self.nodes)
        out = _lazy_path(self.oracle, self.nodes, self.parent, self.goal, self.delta, self.rng, self.weight,
                         self.lazy_state, self.verify, self.k_done, self.t0)
        return out if out.success or self.lazy_state["exhausted"] else None

    def add(self, r, parent):
        self.nodes.append(r)
        self.parent.append(parent)
        self.nn.add(r)

    def new_state(self, k):
        """(nearest vertex, new state) of iteration ``k``, or None when STEER rejects it or it repeats the goal."""
        goal = self.goal
        r_rand = goal if self.bias[k] else self.rand[k]
        i_near = self.nn.query(r_rand)
        r_near = self.nodes[i_near]
        if self.bias[k] and float(np.linalg.norm(goal - r_near)) <= self.delta:
            r_new = goal  # the goal itself, however close (steer's min_step would reject it)
        else:
            r_new = steer(self.body, r_near, r_rand, self.delta, min_step=self.min_step)
        if r_new is None:
            return None
        if float(np.linalg.norm(r_new - goal)) < self.min_step:
            r_new = goal if float(np.linalg.norm(goal - r_near)) <= self.delta else r_new
        if self.goal_in_tree and np.array_equal(r_new, goal):
            return None
        return i_near, r_new

    def grow_lazy(self, k, i_near, r_new, stop_at_goal):
        """Add the vertex unchecked; check the candidate routes when due. A finished result or None."""
        self.add(r_new, i_near)
        self.goal_in_tree |= bool(np.array_equal(r_new, self.goal))
        near_goal = float(np.linalg.norm(r_new - self.goal)) <= self.delta
        self.reached |= near_goal
        last = k == self.iterations - 1
        due = near_goal or len(self.nodes) - self.last_check >= LAZY_RECHECK or last
        if self.reached and due and (stop_at_goal or last):
            # lazy check; on failure keep growing the tree (proven/bad edges are remembered)
            return self.lazy_check()
        return None

    def connect(self, a, b):
        self.tried += 1
        e, _ = self.oracle.connect(self.rng, a, b)
        return e

    def grow_eager(self, i_near, r_new, star):
        """The hop must be admissible before the vertex exists; RRT* parent choice and rewiring."""
        e = self.connect(self.nodes[i_near], r_new)
        if e is None:
            return
        w, cost = self.weight, self.cost
        best_parent, best_edge, best_cost = i_near, e, cost[i_near] + _edge_weight(e, w)
        near = []
        if star:
            near = [i for i in self.nn.within(r_new, self.delta) if i != i_near]
            near = sorted(near, key=lambda i: cost[i])[:6]
            for i in near:
                if cost[i] >= best_cost:
                    continue
                ei = self.connect(self.nodes[i], r_new)
                if ei is not None and cost[i] + _edge_weight(ei, w) < best_cost:
                    best_parent, best_edge, best_cost = i, ei, cost[i] + _edge_weight(ei, w)
        j = len(self.nodes)
        self.add(r_new, best_parent)
        cost.append(best_cost)
        self.wts[(best_parent, j)] = _edge_weight(best_edge, w)
        self.edges[(best_parent, j)] = best_edge
        for i in near if star else ():   # rewire: route neighbours through the new vertex when cheaper
            if i == best_parent:
                continue
            ei = self.connect(r_new, self.nodes[i])
            if ei is not None:
                self.wts[(j, i)] = _edge_weight(ei, w)
                self.edges[(j, i)] = ei
                if best_cost + self.wts[(j, i)] < cost[i]:
                    self.parent[i] = j
                    cost[i] = best_cost + self.wts[(j, i)]
        if np.array_equal(r_new, self.goal):
            self.goal_links[j] = None
            self.reached = self.goal_in_tree = True
        elif float(np.linalg.norm(r_new - self.goal)) <= self.delta:
            eg = self.connect(r_new, self.goal)
            if eg is not None:
                self.goal_links[j] = eg
                self.reached = True

    def result(self, path, edges, ok, msg, cost, nodes=None, parent=None, tree_edges=None):
        nodes = np.asarray(self.nodes) if nodes is None else nodes
        parent = np.asarray(self.parent) if parent is None else parent
        if tree_edges is None:
            tree_edges = [(int(p), i) for i, p in enumerate(self.parent) if p >= 0]
        return RRTResult(nodes, parent, path, edges, ok, msg, self.k_done, self.tried, self.weight, cost,
                         time.perf_counter() - self.t0, float(self.delta), tree_edges)

    def lazy_result(self):
        if self.lazy_state["last"] is not None:
            out = self.lazy_state["last"]
            out.message += f"; iteration budget of {self.k_done} RRT iterations used"
            return out
        return self.result(None, [], False, f"the goal is not within Delta = {self.delta:g} m of the tree after "
                                            f"{self.k_done} RRT iterations ({len(self.nodes)} vertices)", float("inf"))

    def eager_result(self):
        """Shortest path in the graph of every admissible edge found, plus the goal links."""
        nodes_ext = self.nodes + [self.goal]
        g_idx = len(self.nodes)
        wts, edges = self.wts, self.edges
        for j, eg in self.goal_links.items():
            if eg is None:        # the vertex is the goal itself
                wts[(j, g_idx)] = 1e-12
            else:
                wts[(j, g_idx)] = _edge_weight(eg, self.weight)
                edges[(j, g_idx)] = eg
        sp = _shortest(len(nodes_ext), wts, 0, g_idx)
        if sp is None:
            return self.result(None, [], False, f"no admissible path to the goal within {self.k_done} RRT iterations "
                                                f"({len(self.nodes)} vertices, {self.tried} edge checks, Delta "
                                                f"{self.delta:g} m)", float("inf"))
        path_idx, c = sp
        if len(path_idx) >= 2 and np.array_equal(nodes_ext[path_idx[-2]], self.goal):
            path_idx = path_idx[:-1]
        path_edges = [edges[(a, b)] for a, b in zip(path_idx[:-1], path_idx[1:], strict=True)]
        return self.result(np.asarray([nodes_ext[i] for i in path_idx]), path_edges, True,
                           f"path of {len(path_edges)} hops after {self.k_done} iterations", c)


def surface_rrt(oracle: HopOracle, start, goal, *, delta: float, rng, iterations: int = 300, goal_bias: float = 0.1,
                lazy: bool | LazyChecks = True, star: bool = False, weight: str = "delta_v", stop_at_goal: bool = True,
                verify: bool = True, **deprecated) -> RRTResult:
    """Grow a surface RRT from ``start`` and return the shortest admissible path to ``goal``.

    Parameters
    ----------
    oracle : HopOracle
        Hop solver and cache on the search body.
    start, goal : (3,) float [m]
        Surface points of the search body.
    delta : float [m]
        Hop range Delta (largest chord).
    rng : numpy.random.Generator
    iterations : int
        RRT iterations K (random states drawn).
    goal_bias : float
        Probability that the random state is the goal.
    lazy : bool or LazyChecks
        Geometric growth with lazy edge checks on the shortest path (see module docstring);
        ``LazyChecks(max_edge_checks=...)`` sets the budget of edge checks (default 60).
    star : bool
        RRT* parent choice and rewiring among vertices within Delta (eager mode only).
    weight : {"delta_v", "chord"}
        Edge weight of SHORTEST_PATH: hop launch speed [m/s] or chord [m]; in lazy mode
        unverified edges carry the flat-ground lower bound sqrt(g_n d) of the launch speed.
    stop_at_goal : bool
        Stop growing when the goal is connected (eager) or within Delta (lazy).
    verify : bool
        Lazy mode: check the path's edges (False returns the geometric path with
        sampled transfer times, unsolved, for the EA to evaluate).
    **deprecated
        ``max_edge_checks`` (now ``lazy=LazyChecks(max_edge_checks=...)``), with a ``DeprecationWarning``.
    """
    if not isinstance(oracle, HopOracle):
        raise ValueError(f"oracle must be a HopOracle (HopOracle(body)), got {type(oracle).__name__}")
    weight = V.choice(weight, "weight", ("delta_v", "chord"))
    delta = V.positive(delta, "delta", "m")
    iterations = V.positive_int(iterations, "iterations")
    goal_bias = V.probability(goal_bias, "goal_bias")
    budget = _lazy_budget(lazy, deprecated)
    lazy, star = (True if isinstance(lazy, LazyChecks) else V.boolean(lazy, "lazy")), V.boolean(star, "star")
    stop_at_goal, verify = V.boolean(stop_at_goal, "stop_at_goal"), V.boolean(verify, "verify")
    if not isinstance(rng, np.random.Generator):
        raise ValueError(f"rng must be a numpy.random.Generator (np.random.default_rng(seed)), got "
                         f"{type(rng).__name__}")
    start = V.vector3(start, "start")
    goal = V.vector3(goal, "goal")
    if float(np.linalg.norm(goal - start)) < 1e-6:
        raise ValueError(f"start and goal coincide ({np.round(start, 6).tolist()}): nothing to plan")
    tr = _Tree(oracle, start, goal, delta, rng, iterations, goal_bias, weight, verify, budget)
    direct = float(np.linalg.norm(goal - start)) <= delta
    if direct and lazy:
        # the goal is within Delta of the start: the direct hop is the first candidate route
        tr.add(goal, 0)
        tr.reached = tr.goal_in_tree = True
        out = tr.lazy_check() if stop_at_goal else None
        if out is not None:
            return out
    elif direct and stop_at_goal:
        e = tr.connect(start, goal)
        if e is not None:
            return tr.result(np.asarray([start, goal]), [e], True, "direct hop: the goal is within Delta of the start",
                             _edge_weight(e, weight), nodes=np.asarray([start, goal]), parent=np.array([-1, 0]),
                             tree_edges=[(0, 1)])
    for k in range(int(iterations)):
        tr.k_done = k + 1
        step = tr.new_state(k)
        if step is None:
            continue
        if lazy:
            out = tr.grow_lazy(k, *step, stop_at_goal)
            if out is not None:
                return out
            continue
        tr.grow_eager(*step, star)
        if tr.reached and stop_at_goal:
            break
    return tr.lazy_result() if lazy else tr.eager_result()


def _lazy_budget(lazy, deprecated: dict):
    """The lazy mode's edge-check budget from ``lazy`` or the deprecated ``max_edge_checks``."""
    unknown = set(deprecated) - {"max_edge_checks"}
    if unknown:
        raise TypeError(f"surface_rrt() got unexpected keyword argument(s) {sorted(unknown)}")
    if "max_edge_checks" in deprecated:
        _deprecated("surface_rrt(max_edge_checks=...)", "surface_rrt(..., lazy=LazyChecks(max_edge_checks=...))", 4)
        return V.optional(V.positive_int, deprecated["max_edge_checks"], "max_edge_checks")
    return lazy.max_edge_checks if isinstance(lazy, LazyChecks) else None


def _lazy_path(oracle, nodes, parent, goal, delta, rng, weight, state, verify, k_done, t0):
    """Shortest admissible path in the candidate graph, checking edges lazily (state persists across calls)."""
    pts = list(nodes)
    if not any(np.array_equal(p, goal) for p in pts):
        pts.append(goal)
    P = np.asarray(pts)
    keys = [_key(p) for p in P]
    n = len(P)
    g_idx = next(i for i, p in enumerate(pts) if np.array_equal(p, goal))
    pairs = cKDTree(P).query_pairs(delta, output_type="ndarray")
    gn = np.array([oracle.normal_gravity(p) for p in P]) if weight == "delta_v" else None
    proven, bad = state["proven"], state["bad"]
    wts: dict = {}
    for a, b in pairs:
        d = float(np.linalg.norm(P[a] - P[b]))
        for i, j in ((int(a), int(b)), (int(b), int(a))):
            kk = (keys[i], keys[j])
            if kk in bad:
                continue
            e = proven.get(kk)
            wts[(i, j)] = _edge_weight(e, weight) if e is not None else (math.sqrt(gn[i] * d) if gn is not None
                                                                          else d)
    tree_edges = [(int(p), i) for i, p in enumerate(parent) if p >= 0]

    def res(path_idx, ok, msg):
        path = None if path_idx is None else P[path_idx]
        ed = [] if path_idx is None else [proven.get((keys[a], keys[b]))
                                          for a, b in zip(path_idx[:-1], path_idx[1:], strict=True)]
        c = float(sum(_edge_weight(e, weight) for e in ed)) if ok and verify else float("nan")
        out = RRTResult(np.asarray(nodes), np.asarray(parent), path, ed if verify else [], ok, msg, k_done,
                        state["tried"], weight, c, time.perf_counter() - t0, float(delta), tree_edges)
        state["last"] = out
        return out

    sp = _shortest(n, wts, 0, g_idx)
    if sp is None:
        return res(None, False, f"no candidate route to the goal ({len(nodes)} vertices, Delta {delta:g} m)")
    if not verify:
        return res(sp[0], True, f"geometric path of {len(sp[0]) - 1} hops (unverified)")
    while True:
        path_idx, _ = sp
        failed = None
        for a, b in zip(path_idx[:-1], path_idx[1:], strict=True):
            kk = (keys[a], keys[b])
            if kk in proven:
                continue
            if state["tried"] >= state["budget"]:
                state["exhausted"] = True
                return res(None, False, f"edge-check budget of {state['budget']} exhausted before an admissible "
                                        f"path was proven ({len(nodes)} vertices, Delta {delta:g} m)")
            state["tried"] += 1
            e, _ = oracle.connect(rng, P[a], P[b])
            if e is None:
                failed = (a, b)
                bad.add(kk)
                break
            proven[kk] = e
            wts[(a, b)] = _edge_weight(e, weight)
        if failed is None:
            return res(path_idx, True, f"path of {len(path_idx) - 1} hops ({state['tried']} edge checks, "
                                       f"{k_done} iterations)")
        del wts[failed]
        sp = _shortest(n, wts, 0, g_idx)
        if sp is None:
            return res(None, False, f"no admissible path: every candidate route has an inadmissible hop "
                                    f"({state['tried']} edge checks, {len(nodes)} vertices, Delta {delta:g} m)")
