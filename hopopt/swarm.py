"""Cooperative surface exploration by a swarm of hopping rovers (virtual forces).

Implements the "Exploration with multiple rovers" section of Kalita &
Thangavelautham (Eqs. 11-13, Figure 8): ``N`` rovers on the surface repel each
other globally and attract locally when a rover has fewer than ``D``
communication links; each iteration every rover hops a step ``alpha f(i)``
(at most the hop range) along the surface.

Rules (the paper leaves them open; these are the choices made here)
------------------------------------------------------------------
Forces (body frame, positions ``r`` [m])
    * Repulsion, Eq. 11, from *all* other rovers:
      ``f_r(i, j) = (r_i - r_j) / |r_ij|^2`` [1/m].
    * Attraction, Eq. 12, only when ``degree(i) < D``. The printed
      ``f_a = r_i - r_j`` points *away* from ``j`` and would push a rover that
      is losing its links further out; it is implemented physically,
      ``f_a(i, j) = r_j - r_i`` [m] (toward ``j``). "Local, limited" attraction:
      ``j`` runs over the ``D`` nearest rovers of ``i`` - its current
      neighbours (which are its nearest rovers) plus the nearest rovers it still
      needs for ``D`` links, so a rover with no link at all is pulled too.
    * Net force, Eq. 13, ``f(i) = sum_j f_r + f_a``, projected onto the local
      tangent plane (outward normal of the closest facet) so that moves follow
      the surface.
Step
    ``s = alpha f_t(i)`` (the paper's ``r_i(next) = alpha f(i)`` read as an
    increment), clamped to ``|s| <= max_hop``; the new position is the closest
    surface point to ``r_i + s`` (``body.closest_point``), so every position is
    on the mesh. The move length is the chord ``|r_new - r_i|``; if projection
    makes it longer than ``max_hop`` the step is shrunk until it is not.
Degree constraint
    Forces are computed from the positions at the start of the iteration; moves
    are then accepted one rover at a time (rovers below ``D`` links first, then
    ascending index) against the current positions of the others. A move is
    admissible when afterwards every rover ``k`` keeps
    ``degree_k >= min(D, degree_k before the move)``: no rover that has ``D``
    links drops below ``D`` and no rover below ``D`` loses a link. An
    inadmissible move is shortened by halving the step (up to
    ``max_backtracks`` times) and otherwise not made. With
    ``keep_connected=True`` a move must also not split the link graph into more
    components. Consequently, once a rover has ``D`` links it keeps them at
    every later iteration.
Links
    Pairs closer than ``comm_range`` (Euclidean). With ``line_of_sight=True``
    a pair is linked only when the segment between the two antennas (surface
    points lifted ``antenna_height`` along their facet normals) does not cross
    the mesh (ray test).
Coverage
    Surface area [m^2] within ``sensing_range`` (Euclidean) of at least one
    rover. The mesh is subdivided until no edge is longer than
    ``coverage_resolution`` (default ``sensing_range / 10``); a sub-facet counts
    as covered when its centroid is within range, so the error is confined to a
    band about half a sub-facet wide along the coverage boundary.
Initial layout (``initial=None``)
    A random surface point is drawn as the landing site; ``n_rovers``
    area-weighted random surface points within ``patch_radius`` (default
    ``comm_range``) of it are taken; the draw is repeated (at most 50 times)
    until every rover has ``D`` links, otherwise ``ValueError``. A given
    ``initial`` layout is projected onto the surface; if a rover's ``D``-th
    nearest rover is farther than ``comm_range + 2 * iterations * max_hop`` the
    degree cannot be reached and ``ValueError`` is raised; if the degree is
    simply not reached within ``iterations`` the result has ``success=False``
    and the message names the rovers short of links.
Hops (``execute_hops=True``)
    Every accepted move is solved as a ballistic hop with
    :func:`hopopt.solve_hop` (launch from rest). A hop is admissible when the
    solver succeeded, the launch speed is below the local escape speed and the
    launch and landing directions lie within 45 deg (``cone_deg``) of the
    surface normal, and (when the solver reports it) the arc stays above the
    mesh (clearance > 0). Otherwise the next transfer time is tried; when none works
    the rover does not move and the reason is recorded. The Delta-v of a hop is
    its launch speed ``|v0|`` (the rover starts from rest; the paper's cost);
    the landing speed ``|vf|`` is recorded too.
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

from ._validate import as_points, positive

log = logging.getLogger(__name__)

#: Launch elevations above the local horizon [deg] tried, in order, for the automatic transfer time.
#: Longer (steeper) hops bring both the launch and the landing direction closer to the normal on
#: sloping ground; the last, shallower one lowers the launch speed when a hop would escape.
AUTO_TOF_ELEVATIONS_DEG = (60.0, 68.0, 75.0, 80.0, 84.0, 52.0)
#: Number of random initial layouts drawn before giving up.
MAX_LAYOUT_DRAWS = 50
#: Shortest distance used in the repulsion (coincident rovers) [m].
MIN_SEPARATION = 1e-3


# ---------------------------------------------------------------------- results
@dataclass
class SwarmHop:
    """One move solved as a ballistic hop.

    Attributes
    ----------
    iteration, rover : int
        Iteration (1-based) and rover index.
    r_from, r_to : (3,) float [m]
        Launch and target surface points (body frame).
    distance : float [m]
        Chord length ``|r_to - r_from|``.
    admissible : bool
        The hop was flown (solver success, below escape speed, inside the cones).
    hop : HopResult or None
        The admissible hop, or the last attempt when none was admissible.
    tof : float [s]
        Transfer time of ``hop`` (NaN when no attempt produced a result).
    delta_v : float [m/s]
        Launch speed ``|v0|`` of the admissible hop (0 when not flown).
    landing_speed : float [m/s]
        ``|vf|`` of the admissible hop (0 when not flown).
    attempts : list of str
        One line per transfer time tried, with the reason it was rejected.
    reason : str
        Empty when admissible; otherwise why the move was skipped.
    """

    iteration: int
    rover: int
    r_from: np.ndarray
    r_to: np.ndarray
    distance: float
    admissible: bool
    hop: object | None
    tof: float
    delta_v: float
    landing_speed: float
    attempts: list[str] = field(default_factory=list)
    reason: str = ""


@dataclass
class SwarmResult:
    """Outcome of :func:`deploy` (``T = iterations``, ``N = n_rovers``).

    Attributes
    ----------
    positions : (T+1, N, 3) float [m]
        Surface positions; row 0 is the initial layout.
    links : list of (k, 2) int arrays, length T+1
        Active communication links ``(i, j)``, ``i < j``, after each iteration.
    degree : (T+1, N) int
        Number of links per rover.
    components : (T+1,) int
        Connected components of the link graph.
    coverage : (T+1,) float [m^2]
        Surface area within ``sensing_range`` of at least one rover.
    coverage_fraction : (T+1,) float
        ``coverage / body_area``.
    moves : (T, N) float [m]
        Chord length of each rover's move (0 when it did not move).
    forces : (T, N, 3) float
        Tangential net virtual force ``f_t(i)`` at the start of each iteration
        (repulsion [1/m] plus attraction [m], as in Eq. 13).
    backtracks : (T, N) int
        Step halvings needed by the degree rule (-1: the rover was not moved
        because every shortened step broke it, or its hop was inadmissible).
    hops : list of list of SwarmHop, length T, or None
        With ``execute_hops=True``: one entry per attempted move of each iteration.
    delta_v : (T, N) float [m/s] or None
        Launch speed of each flown hop (0 for no move); ``None`` without hops.
    degree_reached : int or None
        First iteration (0 = initial layout) at which every rover had
        ``min_degree`` links, ``None`` if never.
    success : bool
        Every rover has ``min_degree`` links at the end. Skipped hops do not
        make it False; they are counted in ``message`` and explained in ``hops``.
    message : str
    n_iterations : int
    wall_time : float [s]
    body_area : float [m^2]
    params : dict
        The parameters used (after defaults were filled in).
    """

    positions: np.ndarray
    links: list
    degree: np.ndarray
    components: np.ndarray
    coverage: np.ndarray
    coverage_fraction: np.ndarray
    moves: np.ndarray
    forces: np.ndarray
    backtracks: np.ndarray
    hops: list | None
    delta_v: np.ndarray | None
    degree_reached: int | None
    success: bool
    message: str
    n_iterations: int
    wall_time: float
    body_area: float
    params: dict

    @property
    def min_degree_history(self) -> np.ndarray:
        """(T+1,) int, the smallest rover degree after each iteration."""
        return self.degree.min(axis=1)

    @property
    def hop_results(self) -> list:
        """The flown hops (HopResult), in the order they were made (empty without hops)."""
        if self.hops is None:
            return []
        return [h.hop for it in self.hops for h in it if h.admissible]

    @property
    def total_delta_v(self) -> float:
        """Sum of the launch speeds of all flown hops [m/s] (0 without hops)."""
        return float(self.delta_v.sum()) if self.delta_v is not None else 0.0


# ---------------------------------------------------------------------- geometry helpers
def link_graph(positions, comm_range: float, *, body=None, line_of_sight: bool = False,
               antenna_height: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """Communication links and degrees.

    Parameters
    ----------
    positions : (N, 3) float [m]
    comm_range : float [m]
        Pairs closer than this are linked (Euclidean).
    body : Body, optional
        Needed for ``line_of_sight``.
    line_of_sight : bool
        Also require that the segment between the antennas does not cross the mesh.
    antenna_height : float [m]
        Antenna height above the surface along the facet normal (line of sight only).

    Returns
    -------
    links : (k, 2) int, ``i < j``
    degree : (N,) int
    """
    p = np.asarray(positions, dtype=float)
    n = len(p)
    d = np.sqrt(((p[:, None, :] - p[None, :, :]) ** 2).sum(-1))
    iu, ju = np.triu_indices(n, 1)
    ok = d[iu, ju] < comm_range
    iu, ju = iu[ok], ju[ok]
    if line_of_sight and len(iu):
        if body is None:
            raise ValueError("line_of_sight=True needs body=<Body>")
        a = p + antenna_height * body.surface_normal(p)
        seg = a[ju] - a[iu]
        length = np.linalg.norm(seg, axis=1)
        dirs = seg / np.maximum(length, 1e-12)[:, None]
        locs, ray_idx, _ = body.mesh.ray.intersects_location(a[iu], dirs, multiple_hits=False)
        blocked = np.zeros(len(iu), dtype=bool)
        if len(ray_idx):
            hit_d = np.linalg.norm(locs - a[iu][ray_idx], axis=1)
            blocked[ray_idx[hit_d < length[ray_idx] - 1e-6]] = True
        iu, ju = iu[~blocked], ju[~blocked]
    links = np.stack([iu, ju], axis=1).astype(int) if len(iu) else np.zeros((0, 2), dtype=int)
    degree = np.bincount(links.ravel(), minlength=n).astype(int)
    return links, degree


def _n_components(links: np.ndarray, n: int) -> int:
    if n == 0:
        return 0
    m = coo_matrix((np.ones(len(links)), (links[:, 0], links[:, 1])), shape=(n, n)) if len(links) else \
        coo_matrix((n, n))
    return int(connected_components(m, directed=False)[0])


class CoverageGrid:
    """Area-weighted sample of a body's surface for coverage queries.

    Parameters
    ----------
    body : Body
    resolution : float [m]
        Longest edge after subdivision of the mesh.
    """

    def __init__(self, body, resolution: float):
        import trimesh

        self.resolution = positive(resolution, "coverage_resolution", "m")
        mesh = body.mesh
        if float(mesh.edges_unique_length.max()) > self.resolution:
            v, f = trimesh.remesh.subdivide_to_size(mesh.vertices, mesh.faces, max_edge=self.resolution,
                                                    max_iter=30)
        else:
            v, f = mesh.vertices, mesh.faces
        tri = v[f]
        self.centroids = tri.mean(axis=1)
        self.areas = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
        self.total_area = float(self.areas.sum())
        self._tree = cKDTree(self.centroids)

    def covered_area(self, positions, sensing_range: float) -> float:
        """Area [m^2] of sub-facets whose centroid is within ``sensing_range`` of a position (N, 3) [m]."""
        idx = self._tree.query_ball_point(np.asarray(positions, dtype=float), r=sensing_range)
        hit = np.zeros(len(self.areas), dtype=bool)
        for row in idx:
            hit[row] = True
        return float(self.areas[hit].sum())


def coverage_area(body, positions, sensing_range: float, resolution: float | None = None) -> float:
    """Surface area [m^2] within ``sensing_range`` [m] (Euclidean) of at least one of ``positions`` (N, 3) [m].

    ``resolution`` [m] is the longest sub-facet edge (default ``sensing_range / 10``); see :class:`CoverageGrid`.
    """
    sensing_range = positive(sensing_range, "sensing_range", "m")
    grid = CoverageGrid(body, resolution if resolution is not None else sensing_range / 10.0)
    return grid.covered_area(positions, sensing_range)


def virtual_forces(positions, degree, min_degree: int) -> np.ndarray:
    """Net virtual force of Eq. 13 on every rover (not yet projected on the surface).

    Parameters
    ----------
    positions : (N, 3) float [m]
    degree : (N,) int
        Current number of links per rover.
    min_degree : int
        ``D``: rovers with fewer links are attracted toward their ``D`` nearest rovers.

    Returns
    -------
    (N, 3) float
        ``sum_j (r_i - r_j)/|r_ij|^2`` [1/m] plus, for rovers below ``D``,
        ``sum_{j in D nearest} (r_j - r_i)`` [m] (see the module notes on the sign).
    """
    p = np.asarray(positions, dtype=float)
    n = len(p)
    diff = p[:, None, :] - p[None, :, :]                # r_i - r_j
    d2 = (diff**2).sum(-1)
    np.fill_diagonal(d2, np.inf)
    d2 = np.maximum(d2, MIN_SEPARATION**2)
    f = (diff / d2[:, :, None]).sum(axis=1)             # Eq. 11 summed over j != i
    low = np.flatnonzero(np.asarray(degree) < min_degree)
    for i in low:                                       # Eq. 12, toward the D nearest rovers
        nearest = np.argsort(d2[i], kind="stable")[: min(min_degree, n - 1)]
        f[i] += (p[nearest] - p[i]).sum(axis=0)
    return f


# ---------------------------------------------------------------------- hops
def _auto_tofs(body, r_from, r_to) -> list[float]:
    """Transfer times [s] of flat-ground hops launched at AUTO_TOF_ELEVATIONS_DEG over the chord."""
    d = float(np.linalg.norm(np.asarray(r_to) - np.asarray(r_from)))
    n = body.surface_normal(r_from)
    w = body.omega
    g = body.acceleration(r_from) - np.cross(w, np.cross(w, r_from))   # gravity + centrifugal
    gn = abs(float(g @ n)) or float(np.linalg.norm(g))
    if gn <= 0:
        raise ValueError("cannot choose a hop time of flight: zero effective gravity at the launch point")
    return [math.sqrt(2.0 * d * math.tan(math.radians(e)) / gn) for e in AUTO_TOF_ELEVATIONS_DEG]


def _hop_admissible(res, body, r_from, cone_rad: float) -> tuple[bool, str]:
    if not getattr(res, "success", False):
        return False, f"solver failed: {getattr(res, 'message', '?')}"
    v0 = np.asarray(res.v0, dtype=float)
    speed = float(np.linalg.norm(v0))
    ve = getattr(res, "escape_speed", None)
    if ve is None or not np.isfinite(ve):
        ve = float(body.escape_speed(r_from))
    if not speed < ve:
        return False, f"launch speed {speed:.4g} m/s >= escape speed {ve:.4g} m/s"
    la, lda = float(res.launch_angle), float(res.landing_angle)
    if not (np.isfinite(la) and la <= cone_rad):
        return False, f"launch angle {math.degrees(la):.1f} deg > {math.degrees(cone_rad):.0f} deg cone"
    if not (np.isfinite(lda) and lda <= cone_rad):
        return False, f"landing angle {math.degrees(lda):.1f} deg > {math.degrees(cone_rad):.0f} deg cone"
    clr = getattr(res, "clearance", float("nan"))
    if clr is not None and np.isfinite(clr) and not clr > 0:
        return False, f"arc passes through the body (clearance {clr:.3g} m)"
    return True, ""


def _solve_move(body, solver, r_from, r_to, tofs, cone_rad, iteration, rover, hop_options) -> SwarmHop:
    dist = float(np.linalg.norm(r_to - r_from))
    rec = SwarmHop(iteration, rover, r_from.copy(), r_to.copy(), dist, False, None, float("nan"), 0.0, 0.0)
    candidates = tofs if tofs is not None else _auto_tofs(body, r_from, r_to)
    for tof in candidates:
        try:
            res = solver(body, r_from, r_to, float(tof), on_failure="return", **hop_options)
        except (ValueError, RuntimeError, ArithmeticError) as exc:
            rec.attempts.append(f"tof {tof:.1f} s: {type(exc).__name__}: {exc}")
            continue
        ok, why = _hop_admissible(res, body, r_from, cone_rad)
        rec.hop, rec.tof = res, float(tof)
        if ok:
            rec.admissible = True
            rec.delta_v = float(np.linalg.norm(res.v0))
            rec.landing_speed = float(np.linalg.norm(res.vf))
            rec.attempts.append(f"tof {tof:.1f} s: admissible, |v0| {rec.delta_v:.4g} m/s")
            return rec
        rec.attempts.append(f"tof {tof:.1f} s: {why}")
    rec.reason = "no admissible hop: " + "; ".join(rec.attempts) if rec.attempts else "no transfer time to try"
    return rec


# ---------------------------------------------------------------------- layouts
def _check_int(value, name: str, minimum: int) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        raise ValueError(f"{name} must be an integer >= {minimum}, got {value!r}")
    if value < minimum:
        raise ValueError(f"{name} must be >= {minimum}, got {value!r}")
    return int(value)


def random_layout(body, n_rovers: int, comm_range: float, min_degree: int, *, patch_radius: float | None = None,
                  seed=None, line_of_sight: bool = False, antenna_height: float = 1.0) -> np.ndarray:
    """Random surface positions in a compact patch where every rover has ``min_degree`` links.

    A landing site is drawn uniformly (by area) on the surface and ``n_rovers``
    area-weighted random surface points within ``patch_radius`` [m] (default
    ``comm_range``) of it are taken; the draw is repeated up to
    MAX_LAYOUT_DRAWS times until every rover has ``min_degree`` links.

    Returns
    -------
    (n_rovers, 3) float [m]

    Raises
    ------
    ValueError
        When no such layout was found.
    """
    rng = np.random.default_rng(seed)
    radius = comm_range if patch_radius is None else positive(patch_radius, "patch_radius", "m")
    area = float(body.mesh.area)
    for _ in range(MAX_LAYOUT_DRAWS):
        site, _f = body.sample_surface(1, seed=rng)
        pts = np.zeros((0, 3))
        # expected share of the surface inside the patch, with a floor
        chunk = int(min(200000, max(256, 4 * n_rovers * area / (math.pi * radius**2))))
        for _ in range(20):
            cand, _f = body.sample_surface(chunk, seed=rng)
            cand = cand[np.linalg.norm(cand - site[0], axis=1) <= radius]
            pts = np.concatenate([pts, cand])
            if len(pts) >= n_rovers:
                break
        if len(pts) < n_rovers:
            continue
        pts = pts[:n_rovers]
        _, deg = link_graph(pts, comm_range, body=body, line_of_sight=line_of_sight, antenna_height=antenna_height)
        if deg.min() >= min_degree:
            return pts
    raise ValueError(f"no random layout of {n_rovers} rovers within patch_radius={radius:g} m gave every rover "
                     f"min_degree={min_degree} links (comm_range={comm_range:g} m) in {MAX_LAYOUT_DRAWS} draws; "
                     "reduce patch_radius, raise comm_range or pass initial="
                     + (f" (line_of_sight=True with antenna_height={antenna_height:g} m: rough terrain blocks "
                        "many links; raise antenna_height)" if line_of_sight else ""))


def _check_reachable(p: np.ndarray, comm_range: float, min_degree: int, iterations: int, max_hop: float) -> None:
    d = np.sqrt(((p[:, None, :] - p[None, :, :]) ** 2).sum(-1))
    np.fill_diagonal(d, np.inf)
    kth = np.sort(d, axis=1)[:, min_degree - 1]
    reach = comm_range + 2.0 * iterations * max_hop
    bad = np.flatnonzero(kth >= reach)
    if len(bad):
        i = int(bad[0])
        raise ValueError(
            f"initial layout cannot meet min_degree={min_degree}: rover {i}'s {min_degree}-th nearest rover is "
            f"{kth[i]:.1f} m away, beyond comm_range + 2*iterations*max_hop = {reach:.1f} m (rovers "
            f"{bad.tolist()[:10]}); place the rovers closer, or raise comm_range, max_hop or iterations")


# ---------------------------------------------------------------------- main
def deploy(body, n_rovers: int = 15, *, comm_range: float = 100.0, sensing_range: float | None = None,
           max_hop: float = 30.0, min_degree: int = 2, alpha: float | None = None, iterations: int = 15,
           initial=None, seed=None, execute_hops: bool = False, hop_tof: float | Sequence[float] | None = None,
           progress: bool = False, line_of_sight: bool = False, antenna_height: float = 1.0,
           keep_connected: bool = False, max_backtracks: int = 6, patch_radius: float | None = None,
           coverage_resolution: float | None = None, cone_deg: float = 45.0,
           hop_options: dict | None = None) -> SwarmResult:
    """Spread ``n_rovers`` over the surface with virtual forces while keeping ``min_degree`` links each.

    The rules (force signs, step, degree constraint, links, coverage, hops)
    are documented in the module docstring of :mod:`hopopt.swarm`.

    Parameters
    ----------
    body : Body
    n_rovers : int
        ``N`` > ``min_degree``.
    comm_range : float [m]
        Communication range ``r_c``.
    sensing_range : float [m], optional
        Sensing range ``r_s`` for coverage; default ``comm_range / 2``.
    max_hop : float [m]
        Longest move (chord) per iteration.
    min_degree : int
        ``D``, links each rover must keep (>= 1).
    alpha : float [m^2], optional
        Step gain, ``s = alpha f_t``; default ``max_hop * comm_range / 2`` (a
        rover with one neighbour at ``comm_range / 2`` steps a full hop).
    iterations : int
        Force/move iterations.
    initial : (N, 3) float [m], optional
        Initial positions (projected onto the surface); default a random
        compact layout (:func:`random_layout`) drawn with ``seed``.
    seed : int or numpy Generator, optional
        Seed of the random initial layout; the iterations themselves are deterministic.
    execute_hops : bool
        Solve every move as a ballistic hop (:func:`hopopt.solve_hop`).
    hop_tof : float or sequence of float [s], optional
        Transfer times tried, in order, for each hop; default: flat-ground
        estimates for launch elevations AUTO_TOF_ELEVATIONS_DEG over the chord.
    progress : bool
        Show a tqdm progress bar over the iterations.
    line_of_sight : bool
        Links also need an unobstructed line of sight (ray test through the mesh).
    antenna_height : float [m]
        Antenna height above the surface for the line-of-sight test.
    keep_connected : bool
        Also reject moves that split the link graph.
    max_backtracks : int
        Step halvings tried before a rover is left in place.
    patch_radius : float [m], optional
        Radius of the random initial patch (default ``comm_range``).
    coverage_resolution : float [m], optional
        Longest sub-facet edge of the coverage sample (default ``sensing_range / 10``).
    cone_deg : float [deg]
        Launch and landing cone half-angle about the surface normal (hops).
    hop_options : dict, optional
        Extra keyword arguments for :func:`hopopt.solve_hop` (e.g. ``tol``).

    Returns
    -------
    SwarmResult

    Raises
    ------
    ValueError
        Bad arguments (naming the argument and value); ``initial`` of the wrong
        shape, far off the surface, or unable to reach ``min_degree``.
    """
    t_start = time.perf_counter()
    n_rovers = _check_int(n_rovers, "n_rovers", 2)
    min_degree = _check_int(min_degree, "min_degree", 1)
    if n_rovers <= min_degree:
        raise ValueError(f"n_rovers={n_rovers} must exceed min_degree={min_degree} (a rover cannot have "
                         f"{min_degree} links among {n_rovers - 1} others); add rovers or lower min_degree")
    iterations = _check_int(iterations, "iterations", 0)
    max_backtracks = _check_int(max_backtracks, "max_backtracks", 0)
    comm_range = positive(comm_range, "comm_range", "m")
    max_hop = positive(max_hop, "max_hop", "m")
    sensing_range = comm_range / 2.0 if sensing_range is None else positive(sensing_range, "sensing_range", "m")
    alpha = max_hop * comm_range / 2.0 if alpha is None else positive(alpha, "alpha", "m^2")
    antenna_height = positive(antenna_height, "antenna_height", "m")
    cone_rad = math.radians(positive(cone_deg, "cone_deg", "deg"))
    coverage_resolution = (sensing_range / 10.0 if coverage_resolution is None
                           else positive(coverage_resolution, "coverage_resolution", "m"))
    tofs = None
    if hop_tof is not None:
        tofs = [positive(t, "hop_tof", "s") for t in np.atleast_1d(np.asarray(hop_tof, dtype=float)).tolist()]
    hop_options = dict(hop_options or {})
    solver = None
    if execute_hops:
        import hopopt
        solver = getattr(hopopt, "solve_hop", None)
        if solver is None:
            try:
                from .hop import solve_hop as solver
            except ImportError as exc:
                raise RuntimeError("execute_hops=True needs hopopt.solve_hop, which is not available in this "
                                   f"installation ({exc})") from exc

    # ------------------------------------------------------------ initial layout
    if initial is None:
        p = random_layout(body, n_rovers, comm_range, min_degree, patch_radius=patch_radius, seed=seed,
                          line_of_sight=line_of_sight, antenna_height=antenna_height)
    else:
        p0, _ = as_points(initial, "initial")
        if p0.shape[0] != n_rovers:
            raise ValueError(f"initial has {p0.shape[0]} rows but n_rovers={n_rovers}; pass an (n_rovers, 3) array")
        p, dist, _ = body.closest_point(p0)
        far = np.flatnonzero(dist > max_hop)
        if len(far):
            raise ValueError(f"initial rover {int(far[0])} is {dist[far[0]]:.1f} m from the surface (> max_hop="
                             f"{max_hop:g} m); pass surface points (e.g. body.sample_surface or body.closest_point)")
        if dist.max() > 0:
            log.debug("initial layout projected onto the surface (largest shift %.3g m)", dist.max())
        _check_reachable(p, comm_range, min_degree, iterations, max_hop)
    p = np.array(p, dtype=float)

    def graph(pos):
        return link_graph(pos, comm_range, body=body, line_of_sight=line_of_sight, antenna_height=antenna_height)

    grid = CoverageGrid(body, coverage_resolution)
    positions = np.zeros((iterations + 1, n_rovers, 3))
    degree = np.zeros((iterations + 1, n_rovers), dtype=int)
    components = np.zeros(iterations + 1, dtype=int)
    coverage = np.zeros(iterations + 1)
    moves = np.zeros((iterations, n_rovers))
    forces = np.zeros((iterations, n_rovers, 3))
    backtracks = np.zeros((iterations, n_rovers), dtype=int)
    hops: list | None = [] if execute_hops else None
    delta_v = np.zeros((iterations, n_rovers)) if execute_hops else None
    links_hist = []

    links, deg = graph(p)
    positions[0], degree[0], components[0] = p, deg, _n_components(links, n_rovers)
    coverage[0] = grid.covered_area(p, sensing_range)
    links_hist.append(links)

    iterator = range(1, iterations + 1)
    if progress:
        from tqdm import tqdm
        iterator = tqdm(iterator, desc="swarm", unit="it")
    for it in iterator:
        links, deg = graph(p)
        f = virtual_forces(p, deg, min_degree)
        normals = body.surface_normal(p)
        f_t = f - (f * normals).sum(1, keepdims=True) * normals          # tangent-plane projection
        forces[it - 1] = f_t
        order = sorted(range(n_rovers), key=lambda k: (deg[k] >= min_degree, k))
        it_hops = []
        for i in order:
            step = alpha * f_t[i]
            ns = float(np.linalg.norm(step))
            if ns == 0.0:
                continue
            if ns > max_hop:
                step *= max_hop / ns
            links_before, deg_before = graph(p)
            floor = np.minimum(deg_before, min_degree)
            comps_before = _n_components(links_before, n_rovers) if keep_connected else 0
            accepted = None
            for k in range(max_backtracks + 1):
                cand = _surface_step(body, p[i], step * 0.5**k, max_hop)
                if cand is None:
                    continue
                trial = p.copy()
                trial[i] = cand
                t_links, t_deg = graph(trial)
                if np.any(t_deg < floor):
                    continue
                if keep_connected and _n_components(t_links, n_rovers) > comps_before:
                    continue
                accepted = (k, cand)
                break
            if accepted is None:
                backtracks[it - 1, i] = -1
                continue
            k, cand = accepted
            if execute_hops:
                rec = _solve_move(body, solver, p[i].copy(), cand, tofs, cone_rad, it, i, hop_options)
                it_hops.append(rec)
                if not rec.admissible:
                    log.info("iteration %d rover %d: move of %.1f m skipped (%s)", it, i, rec.distance, rec.reason)
                    backtracks[it - 1, i] = -1
                    continue
                delta_v[it - 1, i] = rec.delta_v
            moves[it - 1, i] = float(np.linalg.norm(cand - p[i]))
            backtracks[it - 1, i] = k
            p[i] = cand
        if execute_hops:
            hops.append(it_hops)
        links, deg = graph(p)
        positions[it], degree[it], components[it] = p, deg, _n_components(links, n_rovers)
        coverage[it] = grid.covered_area(p, sensing_range)
        links_hist.append(links)
        log.debug("iteration %d: coverage %.4g m^2, min degree %d, moved %d", it, coverage[it], deg.min(),
                  int((moves[it - 1] > 0).sum()))

    reached = np.flatnonzero(degree.min(axis=1) >= min_degree)
    degree_reached = int(reached[0]) if len(reached) else None
    short = np.flatnonzero(degree[-1] < min_degree)
    success = len(short) == 0
    if success:
        message = (f"every rover has >= {min_degree} links after {iterations} iterations; coverage "
                   f"{coverage[0]:.4g} -> {coverage[-1]:.4g} m^2")
    else:
        message = (f"rovers {short.tolist()} have fewer than min_degree={min_degree} links after {iterations} "
                   f"iterations (degrees {degree[-1][short].tolist()}); raise iterations or comm_range, or place "
                   "the rovers closer")
    if execute_hops:
        skipped = sum(1 for h in hops for r in h if not r.admissible)
        if skipped:
            message += f"; {skipped} move(s) skipped for want of an admissible hop (see hops[...].reason)"
    params = dict(n_rovers=n_rovers, comm_range=comm_range, sensing_range=sensing_range, max_hop=max_hop,
                  min_degree=min_degree, alpha=alpha, iterations=iterations, seed=seed, execute_hops=execute_hops,
                  hop_tof=tofs, line_of_sight=line_of_sight, antenna_height=antenna_height,
                  keep_connected=keep_connected, max_backtracks=max_backtracks, patch_radius=patch_radius,
                  coverage_resolution=coverage_resolution, cone_deg=math.degrees(cone_rad))
    return SwarmResult(positions=positions, links=links_hist, degree=degree, components=components,
                       coverage=coverage, coverage_fraction=coverage / grid.total_area, moves=moves, forces=forces,
                       backtracks=backtracks, hops=hops, delta_v=delta_v, degree_reached=degree_reached,
                       success=success, message=message, n_iterations=iterations,
                       wall_time=time.perf_counter() - t_start, body_area=grid.total_area, params=params)


def _surface_step(body, r: np.ndarray, step: np.ndarray, max_hop: float) -> np.ndarray | None:
    """Closest surface point to ``r + step``, shrinking ``step`` until the chord is <= ``max_hop``."""
    s = step.copy()
    for _ in range(8):
        cand, _, _ = body.closest_point(r + s)
        chord = float(np.linalg.norm(cand - r))
        if chord <= max_hop:
            return np.asarray(cand, dtype=float) if chord > 0 else None
        s *= 0.98 * max_hop / chord
    return None
