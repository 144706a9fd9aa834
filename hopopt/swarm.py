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
    ``keep_connected=True`` (the default) a move must also leave every rover it
    unlinks connected to it through the network, so the number of components
    never grows: the degree rule alone does not keep the network whole (the
    Figure 8 swarm on the full model split into 3 networks from iteration 10).
    Consequently, once a rover has ``D`` links it keeps them at every later
    iteration, and a connected swarm stays connected.
Links
    Pairs closer than ``comm_range`` (Euclidean). With ``line_of_sight=True``
    a pair is linked only when the segment between the two antennas (surface
    points lifted ``antenna_height`` along their facet normals) does not cross
    the mesh (ray test). Pairs come from a KD-tree (``scipy.spatial.cKDTree``);
    during an iteration the links are updated incrementally: a trial move of
    rover ``i`` queries only ``i``'s new neighbours (ball of ``comm_range +
    max_hop`` in a tree of the positions at the start of the iteration), so the
    work per trial is O(log N + neighbours) and memory O(N + links), never N x N.
Coverage
    Surface area [m^2] within ``sensing_range`` (Euclidean) of at least one
    rover. Facets near a sensing sphere are subdivided adaptively until no edge
    is longer than ``coverage_resolution`` (default ``sensing_range / 10``):
    (sub-)facets inside one sphere count whole, those outside all are dropped,
    and the smallest boundary sub-facets count when their centroid is within
    range, so the error is confined to a band about half a sub-facet wide along
    the coverage boundary. Memory follows the boundary length, not the body
    area (``max_coverage_cells`` bounds it with a clear error).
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
Hops (``hops=SwarmHops(...)``)
    Every accepted move is solved as a ballistic hop with
    :func:`hopopt.solve_hop` (launch from rest). A hop is admissible under
    :class:`hopopt.constraints.HopLimits` (``SwarmHops.limits()``, the one
    admissibility rule): the solver succeeded, the launch speed is below the
    local escape speed, the launch and landing directions lie within 45 deg
    (``max_cone_deg``) of the surface normal, and the arc stays above the mesh
    (clearance > 0; a clearance that was not computed, e.g. with
    ``solver_options={"clearance": False}``, is a violation: an unchecked arc
    is not admitted). Otherwise the next transfer time is tried; when none works
    the rover does not move and the reason is recorded. The Delta-v of a hop is
    its launch speed ``|v0|`` (the rover starts from rest; the paper's cost);
    the landing speed ``|vf|`` is recorded too.
"""

from __future__ import annotations

import logging
import math
import time
import warnings
from collections.abc import Sequence
from dataclasses import dataclass, field, fields, replace

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

from ._validate import as_points, positive
from ._validate import seed as _seed
from .constraints import HopLimits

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
        Connected components of the link graph after each iteration (1: every rover can relay
        to every other, e.g. to the lander).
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
        Every rover has ``min_degree`` links at the end and the link graph is one
        component. Skipped hops do not make it False; they are counted in
        ``message`` and explained in ``hops``.
    message : str
    n_iterations : int
    wall_time : float [s]
    body_area : float [m^2]
    params : dict
        The parameters used (after defaults were filled in).
    timings : dict
        Wall time [s] of the phases: ``forces``, ``moves`` (trial steps, link queries, hops),
        ``links`` (history and components), ``coverage``.
    stats : dict
        ``trial_moves`` (candidate positions tested), ``links_final``, ``coverage_cells_max``.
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
    timings: dict = field(default_factory=dict)
    stats: dict = field(default_factory=dict)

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
    def total_dv(self) -> float:
        """Sum of the launch speeds of all flown hops [m/s] (0 without hops); the name plans use too."""
        return float(self.delta_v.sum()) if self.delta_v is not None else 0.0

    @property
    def total_delta_v(self) -> float:
        """Deprecated spelling of :attr:`total_dv` [m/s]."""
        warnings.warn("SwarmResult.total_delta_v is deprecated, use SwarmResult.total_dv", DeprecationWarning,
                      stacklevel=2)
        return self.total_dv


# ---------------------------------------------------------------------- geometry helpers
def _pair_distances(p: np.ndarray, i: np.ndarray, j: np.ndarray) -> np.ndarray:
    """|p_j - p_i| [m] for index arrays (one expression everywhere, so batch and incremental links agree)."""
    d = p[j] - p[i]
    return np.sqrt(np.einsum("ij,ij->i", d, d))


def _line_of_sight(body, a_from: np.ndarray, a_to: np.ndarray) -> np.ndarray:
    """(k,) bool: the segments between antenna points (k, 3) [m] do not cross the mesh."""
    seg = a_to - a_from
    length = np.linalg.norm(seg, axis=1)
    dirs = seg / np.maximum(length, 1e-12)[:, None]
    blocked = np.zeros(len(seg), dtype=bool)
    if len(seg) == 0:
        return ~blocked
    locs, ray_idx, _ = body.mesh.ray.intersects_location(a_from, dirs, multiple_hits=False)
    if len(ray_idx):
        hit_d = np.linalg.norm(locs - a_from[ray_idx], axis=1)
        blocked[ray_idx[hit_d < length[ray_idx] - 1e-6]] = True
    return ~blocked


def link_graph(positions, comm_range: float, *, body=None, line_of_sight: bool = False,
               antenna_height: float = 1.0, max_links: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Communication links and degrees (pairs found with a KD-tree: memory O(N + links)).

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
    max_links : int, optional
        Budget: more pairs within ``comm_range`` raise ValueError (counted by the tree before any
        pair is stored).

    Returns
    -------
    links : (k, 2) int, ``i < j``, sorted
    degree : (N,) int
    """
    p = np.asarray(positions, dtype=float)
    n = len(p)
    if line_of_sight and body is None:
        raise ValueError("line_of_sight=True needs body=<Body>")
    if n < 2:
        return np.zeros((0, 2), dtype=int), np.zeros(n, dtype=int)
    tree = cKDTree(p)
    if max_links is not None:
        n_pairs = (int(tree.count_neighbors(tree, comm_range)) - n) // 2
        if n_pairs > max_links:
            raise ValueError(f"{n_pairs:,} rover pairs are within comm_range={comm_range:g} m, more than "
                             f"max_links={max_links:,} (~100 bytes each in the link sets): spread the initial "
                             "layout (patch_radius, e.g. comm_range * sqrt(n_rovers / 1000)), lower comm_range "
                             "or raise max_links")
    pairs = tree.query_pairs(comm_range, output_type="ndarray")
    if len(pairs):
        pairs = np.sort(pairs, axis=1)
        pairs = pairs[_pair_distances(p, pairs[:, 0], pairs[:, 1]) < comm_range]
    if line_of_sight and len(pairs):
        a = p + antenna_height * body.surface_normal(p)
        pairs = pairs[_line_of_sight(body, a[pairs[:, 0]], a[pairs[:, 1]])]
    if len(pairs):
        pairs = pairs[np.lexsort((pairs[:, 1], pairs[:, 0]))].astype(int)
    links = pairs if len(pairs) else np.zeros((0, 2), dtype=int)
    degree = np.bincount(links.ravel(), minlength=n).astype(int)
    return links, degree


def _n_components(links: np.ndarray, n: int) -> int:
    if n == 0:
        return 0
    m = coo_matrix((np.ones(len(links)), (links[:, 0], links[:, 1])), shape=(n, n)) if len(links) else \
        coo_matrix((n, n))
    return int(connected_components(m, directed=False)[0])


class _LinkState:
    """Incremental link graph of a swarm whose rovers move one at a time.

    Neighbour sets per rover; a move of rover ``i`` changes only ``i``'s links, found by a ball
    query in a KD-tree of the positions at the start of the iteration with radius
    ``comm_range + max_hop`` (no rover has moved farther since), then filtered with the current
    positions. Memory O(N + links), work per trial move O(log N + neighbours).
    """

    def __init__(self, p: np.ndarray, comm_range: float, max_hop: float, body=None, line_of_sight: bool = False,
                 antenna_height: float = 1.0, max_links: int | None = None):
        self.p, self.r, self.slack = p, comm_range, max_hop
        self.body, self.los, self.h = body, line_of_sight, antenna_height
        links, deg = link_graph(p, comm_range, body=body, line_of_sight=line_of_sight, antenna_height=antenna_height,
                                max_links=max_links)
        both = np.concatenate([links, links[:, ::-1]]) if len(links) else np.zeros((0, 2), dtype=int)
        both = both[np.argsort(both[:, 0], kind="stable")]
        cuts = np.searchsorted(both[:, 0], np.arange(len(p) + 1))
        col = both[:, 1]
        self.nbrs = [set(col[cuts[i]:cuts[i + 1]].tolist()) for i in range(len(p))]
        self.deg = deg.copy()
        self.antenna = p + antenna_height * body.surface_normal(p) if line_of_sight else None
        self.start_iteration()

    def start_iteration(self) -> None:
        self.tree = cKDTree(self.p.copy())

    def neighbours_at(self, i: int, x: np.ndarray) -> set:
        """Rovers that would be linked to rover ``i`` if it stood at ``x`` (others at their current places)."""
        idx = np.asarray(self.tree.query_ball_point(x, self.r + self.slack), dtype=int)
        idx = idx[idx != i]
        if len(idx) == 0:
            return set()
        p2 = np.vstack([self.p, x[None]])
        idx = idx[_pair_distances(p2, np.full(len(idx), len(self.p)), idx) < self.r]
        if self.los and len(idx):
            a = x + self.h * self.body.surface_normal(x)
            ok = _line_of_sight(self.body, np.broadcast_to(a, (len(idx), 3)).copy(), self.antenna[idx])
            idx = idx[ok]
        return set(idx.tolist())

    def admissible(self, i: int, new: set, min_degree, keep_connected: bool) -> bool:
        """The degree rule (and connectivity) after moving ``i`` to a place with neighbours ``new``.

        ``min_degree`` is ``D`` (int) or a per-rover floor array; every rover ``k`` must keep
        ``min(D, degree_k now)`` links.
        """
        old = self.nbrs[i]
        floor = (lambda k: min(int(self.deg[k]), min_degree)) if np.isscalar(min_degree) else \
            (lambda k: int(min_degree[k]))
        if len(new) < floor(i):
            return False
        lost = old - new
        for j in lost:
            if self.deg[j] - 1 < floor(j):
                return False
        return not (keep_connected and lost and not self._reconnected(i, lost, new))

    def _reconnected(self, i: int, lost: set, new: set) -> bool:
        """Every rover that loses its link to ``i`` still reaches ``i`` through the network after the move."""
        targets = set(new)
        if not targets:
            return False
        pending = set(lost)
        for j in list(lost):
            if j not in pending:
                continue
            seen, frontier = {j}, [j]
            found = False
            while frontier and not found:
                nxt = []
                for u in frontier:
                    for v in self.nbrs[u]:
                        if v == i or v in seen:
                            continue
                        if v in targets:
                            found = True
                            break
                        seen.add(v)
                        nxt.append(v)
                    if found:
                        break
                frontier = nxt
            if j in targets:
                found = True
            if not found:
                return False
            pending -= seen  # everything seen from j reaches i too
            targets |= seen
        return True

    def move(self, i: int, x: np.ndarray, new: set) -> None:
        old = self.nbrs[i]
        for j in old - new:
            self.nbrs[j].discard(i)
            self.deg[j] -= 1
        for j in new - old:
            self.nbrs[j].add(i)
            self.deg[j] += 1
        self.nbrs[i] = set(new)
        self.deg[i] = len(new)
        self.p[i] = x
        if self.los:
            self.antenna[i] = x + self.h * self.body.surface_normal(x)

    def links(self) -> np.ndarray:
        """(k, 2) int links ``i < j``, sorted."""
        lens = np.fromiter((len(s) for s in self.nbrs), dtype=np.int64, count=len(self.nbrs))
        if lens.sum() == 0:
            return np.zeros((0, 2), dtype=int)
        jj = np.concatenate([np.fromiter(s, dtype=np.int64, count=len(s)) for s in self.nbrs])
        ii = np.repeat(np.arange(len(self.nbrs)), lens)
        keep = ii < jj
        a = np.stack([ii[keep], jj[keep]], axis=1).astype(int)
        return a[np.lexsort((a[:, 1], a[:, 0]))]


class CoverageGrid:
    """Surface coverage by adaptive subdivision near the sensing spheres (memory independent of the ranges).

    Only facets that can touch a sensing sphere are looked at; a (sub-)facet whose vertices are all
    within ``sensing_range`` of one rover counts whole, one that is farther than ``sensing_range``
    from every rover is dropped, and the rest are split into four (edge midpoints) until no edge is
    longer than ``resolution``; those smallest sub-facets count when their centroid is within range.
    The work and memory therefore scale with the length of the coverage boundary over
    ``resolution`` (about ``N * 2 pi r_s / resolution`` sub-facets), not with the body's area over
    ``resolution^2`` (a 0.05 m grid of Itokawa would be 3e8 triangles).

    Parameters
    ----------
    body : Body
    resolution : float [m]
        Longest edge of the smallest sub-facets.
    max_cells : int
        Budget of sub-facets alive at one subdivision level (72 bytes each, plus temporaries);
        exceeding it raises ValueError naming ``coverage_resolution`` (default 2,000,000: ~0.5 GB peak).
    """

    def __init__(self, body, resolution: float, *, max_cells: int = 2_000_000):
        self.resolution = positive(resolution, "coverage_resolution", "m")
        self.max_cells = int(max_cells)
        mesh = body.mesh
        self.triangles = np.asarray(mesh.triangles, dtype=float)
        self.centroids = self.triangles.mean(axis=1)
        self.areas = np.asarray(mesh.area_faces, dtype=float)
        self.total_area = float(self.areas.sum())
        self._radius = np.linalg.norm(self.triangles - self.centroids[:, None, :], axis=2).max(axis=1)
        self._rmax = float(self._radius.max())
        self.last_cells = 0

    def covered_area(self, positions, sensing_range: float) -> float:
        """Area [m^2] within ``sensing_range`` [m] of at least one of ``positions`` (N, 3) [m]."""
        P = np.asarray(positions, dtype=float).reshape(-1, 3)
        r = float(sensing_range)
        if len(P) == 0:
            return 0.0
        ptree = cKDTree(P)
        # facets whose centroid is within r + circumradius of some rover (the others cannot be touched)
        d0, _ = ptree.query(self.centroids, distance_upper_bound=r + self._rmax)
        tri = self.triangles[d0 - self._radius <= r]
        area = 0.0
        res = self.resolution
        cells = len(tri)
        for _level in range(64):
            if len(tri) == 0:
                break
            c = tri.mean(axis=1)
            rad = np.linalg.norm(tri - c[:, None, :], axis=2).max(axis=1)
            d, k = ptree.query(c)
            keep = d - rad <= r  # else every rover is farther than r from the whole triangle
            tri, c, d, k, rad = tri[keep], c[keep], d[keep], k[keep], rad[keep]
            a = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
            inside = np.linalg.norm(tri - P[k][:, None, :], axis=2).max(axis=1) <= r  # a ball is convex
            area += float(a[inside].sum())
            rest = ~inside
            edge = np.max(np.linalg.norm(tri - np.roll(tri, 1, axis=1), axis=2), axis=1)
            fine = rest & (edge <= res)
            area += float(a[fine & (d <= r)].sum())
            tri = tri[rest & ~fine]
            if len(tri) == 0:
                break
            if 4 * len(tri) > self.max_cells:
                raise ValueError(
                    f"coverage_resolution={res:g} m needs more than max_cells={self.max_cells} sub-facets along the "
                    f"coverage boundary of {len(P)} rover(s) with sensing_range={r:g} m; raise coverage_resolution "
                    f"(e.g. to {res * 2:g} m) or the budget")
            m01, m12, m20 = (tri[:, 0] + tri[:, 1]) / 2, (tri[:, 1] + tri[:, 2]) / 2, (tri[:, 2] + tri[:, 0]) / 2
            tri = np.concatenate([np.stack([tri[:, 0], m01, m20], 1), np.stack([m01, tri[:, 1], m12], 1),
                                  np.stack([m20, m12, tri[:, 2]], 1), np.stack([m01, m12, m20], 1)])
            cells = max(cells, len(tri))
        self.last_cells = cells
        return area


def coverage_area(body, positions, sensing_range: float, resolution: float | None = None) -> float:
    """Surface area [m^2] within ``sensing_range`` [m] (Euclidean) of at least one of ``positions`` (N, 3) [m].

    ``resolution`` [m] is the longest sub-facet edge (default ``sensing_range / 10``); see :class:`CoverageGrid`.
    """
    sensing_range = positive(sensing_range, "sensing_range", "m")
    grid = CoverageGrid(body, resolution if resolution is not None else sensing_range / 10.0)
    return grid.covered_area(positions, sensing_range)


def virtual_forces(positions, degree, min_degree: int, *, block: int = 256) -> np.ndarray:
    """Net virtual force of Eq. 13 on every rover (not yet projected on the surface).

    Parameters
    ----------
    positions : (N, 3) float [m]
    degree : (N,) int
        Current number of links per rover.
    min_degree : int
        ``D``: rovers with fewer links are attracted toward their ``D`` nearest rovers.
    block : int
        Rows of the pairwise repulsion evaluated at once (memory ~``block * N * 40`` bytes; the
        global repulsion is O(N^2) work, 1e8 pair terms at N = 10,000).

    Returns
    -------
    (N, 3) float
        ``sum_j (r_i - r_j)/|r_ij|^2`` [1/m] plus, for rovers below ``D``,
        ``sum_{j in D nearest} (r_j - r_i)`` [m] (see the module notes on the sign).
    """
    p = np.asarray(positions, dtype=float)
    n = len(p)
    f = np.zeros((n, 3))
    x, y, z = p.T
    for a in range(0, n, block):                        # Eq. 11 summed over j != i, in row blocks
        b = min(n, a + block)
        dx, dy, dz = x[a:b, None] - x, y[a:b, None] - y, z[a:b, None] - z   # r_i - r_j
        d2 = dx * dx + dy * dy + dz * dz
        d2[np.arange(b - a), np.arange(a, b)] = np.inf
        inv = 1.0 / np.maximum(d2, MIN_SEPARATION**2)
        f[a:b, 0], f[a:b, 1], f[a:b, 2] = (dx * inv).sum(1), (dy * inv).sum(1), (dz * inv).sum(1)
    low = np.flatnonzero(np.asarray(degree) < min_degree)
    if len(low) and n > 1:                              # Eq. 12, toward the D nearest rovers
        k = min(min_degree, n - 1)
        _, nearest = cKDTree(p).query(p[low], k=k + 1)
        nearest = np.asarray(nearest).reshape(len(low), k + 1)
        for row, i in enumerate(low):
            js = [j for j in nearest[row] if j != i][:k]
            f[i] += (p[js] - p[i]).sum(axis=0)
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


def _verdict(res, body, limits: HopLimits) -> tuple[bool, str]:
    """(admissible, reason) of a solved move under ``limits`` (the one rule: :class:`hopopt.constraints.HopLimits`;
    a clearance that was not computed is a violation)."""
    bad = limits.violations(res, body)
    if not bad:
        return True, ""
    return False, "; ".join(f"solver failed: {res.message}" if v.name == "hop_solve" else v.message for v in bad)


def _solve_move(body, solver, r_from, r_to, tofs, limits, iteration, rover, hop_options) -> SwarmHop:
    """Try the transfer times in order; the first admissible hop (``limits``: a HopLimits, or the cone
    half-angle [rad] for the paper's other limits)."""
    if not isinstance(limits, HopLimits):
        limits = HopLimits(max_cone_deg=math.degrees(limits))
    dist = float(np.linalg.norm(r_to - r_from))
    rec = SwarmHop(iteration, rover, r_from.copy(), r_to.copy(), dist, False, None, float("nan"), 0.0, 0.0)
    candidates = tofs if tofs is not None else _auto_tofs(body, r_from, r_to)
    from .hop import hop_keywords

    hop_options = hop_keywords(hop_options)  # solve_hop's current spelling (options=HopOptions(...))
    for tof in candidates:
        try:
            res = solver(body, r_from, r_to, float(tof), on_failure="return", **hop_options)
        except (ValueError, RuntimeError, ArithmeticError) as exc:
            rec.attempts.append(f"tof {tof:.1f} s: {type(exc).__name__}: {exc}")
            continue
        ok, why = _verdict(res, body, limits)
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
                  seed=None, line_of_sight: bool = False, antenna_height: float = 1.0,
                  connected: bool = False, max_links: int | None = None) -> np.ndarray:
    """Random surface positions in a compact patch where every rover has ``min_degree`` links.

    A landing site is drawn uniformly (by area) on the surface and ``n_rovers``
    area-weighted random surface points within ``patch_radius`` [m] (default
    ``comm_range``) of it are taken; the draw is repeated up to
    MAX_LAYOUT_DRAWS times until every rover has ``min_degree`` links (and, with
    ``connected=True``, the link graph is one component).

    Returns
    -------
    (n_rovers, 3) float [m]

    Raises
    ------
    ValueError
        When no such layout was found.
    """
    rng = _seed(seed)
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
        links, deg = link_graph(pts, comm_range, body=body, line_of_sight=line_of_sight,
                                antenna_height=antenna_height, max_links=max_links)
        if deg.min() >= min_degree and (not connected or _n_components(links, n_rovers) == 1):
            return pts
    raise ValueError(f"no random layout of {n_rovers} rovers within patch_radius={radius:g} m gave every rover "
                     f"min_degree={min_degree} links (comm_range={comm_range:g} m)"
                     + (" in one connected network" if connected else "") + f" in {MAX_LAYOUT_DRAWS} draws; "
                     "reduce patch_radius, raise comm_range or pass initial="
                     + (f" (line_of_sight=True with antenna_height={antenna_height:g} m: rough terrain blocks "
                        "many links; raise antenna_height)" if line_of_sight else ""))


def _check_reachable(p: np.ndarray, comm_range: float, min_degree: int, iterations: int, max_hop: float) -> None:
    d, _ = cKDTree(p).query(p, k=min_degree + 1)
    kth = np.asarray(d).reshape(len(p), -1)[:, min_degree]  # column 0 is the rover itself
    reach = comm_range + 2.0 * iterations * max_hop
    bad = np.flatnonzero(kth >= reach)
    if len(bad):
        i = int(bad[0])
        raise ValueError(
            f"initial layout cannot meet min_degree={min_degree}: rover {i}'s {min_degree}-th nearest rover is "
            f"{kth[i]:.1f} m away, beyond comm_range + 2*iterations*max_hop = {reach:.1f} m (rovers "
            f"{bad.tolist()[:10]}); place the rovers closer, or raise comm_range, max_hop or iterations")


# ---------------------------------------------------------------------- options
@dataclass(frozen=True)
class SwarmOptions:
    """The swarm's rules for :func:`deploy` (checked on construction: a bad value names itself).

    Parameters
    ----------
    comm_range : float [m]
        Communication range ``r_c``.
    sensing_range : float [m], optional
        Sensing range ``r_s`` for coverage; default ``comm_range / 2``.
    max_hop : float [m]
        Longest move (chord) per iteration.
    min_degree : int
        ``D``, links each rover must keep (>= 1).
    alpha : float [m^2], optional
        Step gain, ``s = alpha f_t``; default ``max_hop * comm_range / 2`` (a rover with one
        neighbour at ``comm_range / 2`` steps a full hop).
    iterations : int
        Force/move iterations.
    keep_connected : bool
        Also reject moves that would split the link graph (default True: a swarm that cannot relay
        to its lander is not deployed; the degree rule alone let the Figure 8 swarm split into 3
        networks). The random initial layout is then drawn connected too. ``success`` requires one
        component at the end either way.
    max_backtracks : int
        Step halvings tried before a rover is left in place.
    patch_radius : float [m], optional
        Radius of the random initial patch (default ``comm_range``).
    line_of_sight : bool
        Links also need an unobstructed line of sight (ray test through the mesh).
    antenna_height : float [m]
        Antenna height above the surface for the line-of-sight test.
    coverage_resolution : float [m], optional
        Longest sub-facet edge of the coverage sample (default ``sensing_range / 10``).
    max_coverage_cells : int
        Memory budget of the coverage computation (sub-facets alive at once, see
        :class:`CoverageGrid`); exceeding it raises ValueError naming ``coverage_resolution``.
    max_links : int
        Memory budget of the link graph (pairs within ``comm_range`` at the start; ~100 bytes
        each): a denser layout raises ValueError naming ``patch_radius``. The default 2,000,000
        allows 1,000 rovers in one ``comm_range`` patch (136,000 links measured) but not 10,000.
    """

    comm_range: float = 100.0
    sensing_range: float | None = None
    max_hop: float = 30.0
    min_degree: int = 2
    alpha: float | None = None
    iterations: int = 15
    keep_connected: bool = True
    max_backtracks: int = 6
    patch_radius: float | None = None
    line_of_sight: bool = False
    antenna_height: float = 1.0
    coverage_resolution: float | None = None
    max_coverage_cells: int = 2_000_000
    max_links: int = 2_000_000

    def __post_init__(self):
        put = lambda k, v: object.__setattr__(self, k, v)  # noqa: E731
        put("min_degree", _check_int(self.min_degree, "min_degree", 1))
        put("iterations", _check_int(self.iterations, "iterations", 0))
        put("max_backtracks", _check_int(self.max_backtracks, "max_backtracks", 0))
        put("max_links", _check_int(self.max_links, "max_links", 1))
        put("max_coverage_cells", _check_int(self.max_coverage_cells, "max_coverage_cells", 1))
        put("comm_range", positive(self.comm_range, "comm_range", "m"))
        put("max_hop", positive(self.max_hop, "max_hop", "m"))
        for k, unit in (("sensing_range", "m"), ("alpha", "m^2"), ("coverage_resolution", "m"),
                        ("patch_radius", "m")):
            if getattr(self, k) is not None:
                put(k, positive(getattr(self, k), k, unit))
        put("antenna_height", positive(self.antenna_height, "antenna_height", "m"))

    def resolved(self) -> SwarmOptions:
        """A copy with the defaults that depend on other fields filled in (sensing range, alpha, resolution)."""
        r_s = self.comm_range / 2.0 if self.sensing_range is None else self.sensing_range
        return replace(self, sensing_range=r_s,
                       alpha=self.max_hop * self.comm_range / 2.0 if self.alpha is None else self.alpha,
                       coverage_resolution=r_s / 10.0 if self.coverage_resolution is None else
                       self.coverage_resolution)


@dataclass(frozen=True)
class SwarmHops:
    """Solve every accepted move of :func:`deploy` as a ballistic hop (``deploy(..., hops=SwarmHops())``).

    Parameters
    ----------
    tof : float or sequence of float [s], optional
        Transfer times tried, in order, for each hop; default: flat-ground estimates for launch
        elevations AUTO_TOF_ELEVATIONS_DEG over the chord.
    max_cone_deg : float [deg]
        Launch and landing cone half-angle about the surface normal.
    solver_options : dict, optional
        Extra keyword arguments for :func:`hopopt.solve_hop` (e.g. ``tol``).
    escape : {"paper", "rotating"}
        Launch-speed criterion of :func:`hopopt.escape.launch_speed_limit` (``HopLimits.escape``).
    """

    tof: float | Sequence[float] | None = None
    max_cone_deg: float = 45.0
    solver_options: dict | None = None
    escape: str = "paper"

    def __post_init__(self):
        object.__setattr__(self, "max_cone_deg", self.limits().max_cone_deg)  # checked by HopLimits, in (0, 90]
        if self.tof is not None:
            object.__setattr__(self, "tof", tuple(positive(t, "hop_tof", "s") for t in
                                                  np.atleast_1d(np.asarray(self.tof, dtype=float)).tolist()))
        if self.solver_options is not None and not isinstance(self.solver_options, dict):
            raise ValueError(f"solver_options must be a dict of solve_hop keyword arguments or None, got "
                             f"{type(self.solver_options).__name__}")


    def limits(self) -> HopLimits:
        """The admissibility limits of the hops (:class:`hopopt.constraints.HopLimits`: cones, escape, clearance)."""
        return HopLimits(max_cone_deg=self.max_cone_deg, escape=self.escape)


_SWARM_FIELDS = tuple(f.name for f in fields(SwarmOptions))
#: old deploy keywords of the hop execution -> SwarmHops fields
_HOP_KEYWORDS = {"hop_tof": "tof", "cone_deg": "max_cone_deg", "hop_options": "solver_options"}


def _deploy_options(options, hops, legacy: dict) -> tuple[SwarmOptions, SwarmHops | None]:
    """(options, hops) with the old per-keyword arguments (deprecated) folded in."""
    if options is not None and not isinstance(options, SwarmOptions):
        raise ValueError(f"options must be a SwarmOptions or None, got {type(options).__name__}")
    if hops is not None and not isinstance(hops, (bool, SwarmHops)):
        raise ValueError(f"hops must be a SwarmHops, True/False or None, got {type(hops).__name__}")
    unknown = sorted(set(legacy) - set(_SWARM_FIELDS) - set(_HOP_KEYWORDS) - {"execute_hops"})
    if unknown:
        raise TypeError(f"deploy() got unexpected keyword argument(s) {unknown}; SwarmOptions fields: "
                        f"{', '.join(_SWARM_FIELDS)}; SwarmHops fields: tof, max_cone_deg, solver_options")
    if legacy:
        warnings.warn(f"deploy({', '.join(f'{k}=...' for k in legacy)}) is deprecated: pass options=SwarmOptions(...) "
                      "and hops=SwarmHops(tof=..., max_cone_deg=..., solver_options=...)", DeprecationWarning,
                      stacklevel=3)
    o = options or SwarmOptions()
    rules = {k: v for k, v in legacy.items() if k in _SWARM_FIELDS}
    if rules:
        o = replace(o, **rules)
    hop_kw = {_HOP_KEYWORDS[k]: v for k, v in legacy.items() if k in _HOP_KEYWORDS}
    execute = legacy.get("execute_hops", None)
    if hops is True or (hops is None and execute):
        hops = SwarmHops(**hop_kw)
    elif isinstance(hops, SwarmHops):
        hops = replace(hops, **hop_kw) if hop_kw else hops
    else:
        SwarmHops(**hop_kw)  # validated even when not executed (as before)
        hops = None
    return o, hops


def _hop_solver():
    import hopopt
    solver = getattr(hopopt, "solve_hop", None)
    if solver is None:
        try:
            from .hop import solve_hop as solver
        except ImportError as exc:
            raise RuntimeError("execute_hops=True needs hopopt.solve_hop, which is not available in this "
                               f"installation ({exc})") from exc
    return solver


def _initial_layout(body, n_rovers: int, o: SwarmOptions, initial, rng) -> np.ndarray:
    if initial is None:
        return np.array(random_layout(body, n_rovers, o.comm_range, o.min_degree, patch_radius=o.patch_radius,
                                      seed=rng, line_of_sight=o.line_of_sight, antenna_height=o.antenna_height,
                                      connected=o.keep_connected, max_links=o.max_links), dtype=float)
    p0, _ = as_points(initial, "initial")
    if p0.shape[0] != n_rovers:
        raise ValueError(f"initial has {p0.shape[0]} rows but n_rovers={n_rovers}; pass an (n_rovers, 3) array")
    p, dist, _ = body.closest_point(p0)
    far = np.flatnonzero(dist > o.max_hop)
    if len(far):
        raise ValueError(f"initial rover {int(far[0])} is {dist[far[0]]:.1f} m from the surface (> max_hop="
                         f"{o.max_hop:g} m); pass surface points (e.g. body.sample_surface or body.closest_point)")
    if dist.max() > 0:
        log.debug("initial layout projected onto the surface (largest shift %.3g m)", dist.max())
    _check_reachable(p, o.comm_range, o.min_degree, o.iterations, o.max_hop)
    return np.array(p, dtype=float)


class _Deployment:
    """The iterations of one deployment: positions, links, coverage and the per-iteration records."""

    def __init__(self, body, p: np.ndarray, o: SwarmOptions, hops: SwarmHops | None):
        T, N = o.iterations, len(p)
        self.body, self.p, self.o, self.hops = body, p, o, hops
        self.solver = _hop_solver() if hops is not None else None
        self.limits = hops.limits() if hops is not None else None
        self.state = _LinkState(p, o.comm_range, o.max_hop, body=body, line_of_sight=o.line_of_sight,
                                antenna_height=o.antenna_height, max_links=o.max_links)
        self.grid = CoverageGrid(body, o.coverage_resolution, max_cells=o.max_coverage_cells)
        self.positions = np.zeros((T + 1, N, 3))
        self.degree = np.zeros((T + 1, N), dtype=int)
        self.components = np.zeros(T + 1, dtype=int)
        self.coverage = np.zeros(T + 1)
        self.moves, self.forces = np.zeros((T, N)), np.zeros((T, N, 3))
        self.backtracks = np.zeros((T, N), dtype=int)
        self.hop_records: list | None = [] if hops is not None else None
        self.delta_v = np.zeros((T, N)) if hops is not None else None
        self.links_hist: list = []
        self.t_phase = {"forces": 0.0, "moves": 0.0, "links": 0.0, "coverage": 0.0}
        self.n_trials = 0

    def record(self, it):
        t0 = time.perf_counter()
        links = self.state.links()
        self.positions[it], self.degree[it] = self.p, self.state.deg
        self.components[it] = _n_components(links, len(self.p))
        self.links_hist.append(links)
        t1 = time.perf_counter()
        self.coverage[it] = self.grid.covered_area(self.p, self.o.sensing_range)
        self.t_phase["links"] += t1 - t0
        self.t_phase["coverage"] += time.perf_counter() - t1

    def _try_move(self, i, step, first_i):
        """(backtracks, new position, new neighbours) of the first admissible shortening, or None."""
        o, state = self.o, self.state
        for k in range(o.max_backtracks + 1):
            cand = first_i if k == 0 else _surface_step(self.body, self.p[i], step * 0.5**k, o.max_hop)
            if cand is None:
                continue
            self.n_trials += 1
            new = state.neighbours_at(i, cand)
            if state.admissible(i, new, o.min_degree, o.keep_connected):
                return k, cand, new
        return None

    def iterate(self, it):
        o, p, body = self.o, self.p, self.body
        t0 = time.perf_counter()
        deg = self.state.deg.copy()
        f = virtual_forces(p, deg, o.min_degree)
        normals = body.surface_normal(p)
        f_t = f - (f * normals).sum(1, keepdims=True) * normals          # tangent-plane projection
        self.forces[it - 1] = f_t
        self.t_phase["forces"] += time.perf_counter() - t0
        t0 = time.perf_counter()
        self.state.start_iteration()
        order = sorted(range(len(p)), key=lambda k: (deg[k] >= o.min_degree, k))
        it_hops = []
        # full steps of every rover in one batch (a rover's start point is fixed until it moves itself)
        steps = o.alpha * f_t
        ns_all = np.linalg.norm(steps, axis=1)
        big = ns_all > o.max_hop
        steps[big] *= (o.max_hop / ns_all[big])[:, None]
        first = _surface_steps(body, p.copy(), steps, o.max_hop)
        for i in order:
            step = o.alpha * f_t[i]
            ns = float(np.linalg.norm(step))
            if ns == 0.0:
                continue
            if ns > o.max_hop:
                step *= o.max_hop / ns
            accepted = self._try_move(i, step, first[i])
            if accepted is None:
                self.backtracks[it - 1, i] = -1
                continue
            k, cand, new = accepted
            if self.hops is not None:
                h = self.hops
                rec = _solve_move(body, self.solver, p[i].copy(), cand, None if h.tof is None else list(h.tof),
                                  self.limits, it, i, dict(h.solver_options or {}))
                it_hops.append(rec)
                if not rec.admissible:
                    log.info("iteration %d rover %d: move of %.1f m skipped (%s)", it, i, rec.distance, rec.reason)
                    self.backtracks[it - 1, i] = -1
                    continue
                self.delta_v[it - 1, i] = rec.delta_v
            self.moves[it - 1, i] = float(np.linalg.norm(cand - p[i]))
            self.backtracks[it - 1, i] = k
            self.state.move(i, cand, new)  # updates p[i] in place
        self.t_phase["moves"] += time.perf_counter() - t0
        if self.hops is not None:
            self.hop_records.append(it_hops)
        self.record(it)
        log.debug("iteration %d: coverage %.4g m^2, min degree %d, %d component(s), moved %d", it,
                  self.coverage[it], self.degree[it].min(), self.components[it], int((self.moves[it - 1] > 0).sum()))

    def message(self) -> tuple[bool, str]:
        o, degree, components, coverage = self.o, self.degree, self.components, self.coverage
        short = np.flatnonzero(degree[-1] < o.min_degree)
        connected = components[-1] == 1
        if len(short) == 0:
            message = (f"every rover has >= {o.min_degree} links after {o.iterations} iterations; coverage "
                       f"{coverage[0]:.4g} -> {coverage[-1]:.4g} m^2")
        else:
            message = (f"rovers {short.tolist()[:20]} have fewer than min_degree={o.min_degree} links after "
                       f"{o.iterations} iterations (degrees {degree[-1][short].tolist()[:20]}); raise iterations or "
                       "comm_range, or place the rovers closer")
        if connected:
            message += "; the link graph is connected at every iteration" if np.all(components == 1) else \
                f"; the link graph is connected at the end (components per iteration {components.tolist()})"
        else:
            split = int(np.flatnonzero(components > 1)[0])
            message += (f"; NOT DEPLOYED: the link graph has {int(components[-1])} components at the end (first "
                        f"split at iteration {split}), so some rovers cannot relay to the others"
                        + ("" if o.keep_connected else "; keep_connected=True prevents moves that split it"))
        if self.hops is not None:
            skipped = sum(1 for h in self.hop_records for r in h if not r.admissible)
            if skipped:
                message += f"; {skipped} move(s) skipped for want of an admissible hop (see hops[...].reason)"
        return len(short) == 0 and bool(connected), message


# ---------------------------------------------------------------------- main
def deploy(body, n_rovers: int = 15, options: SwarmOptions | None = None, *, hops: SwarmHops | bool | None = None,
           initial=None, seed=None, progress: bool = False, **legacy) -> SwarmResult:
    """Spread ``n_rovers`` over the surface with virtual forces while keeping ``min_degree`` links each.

    The rules (force signs, step, degree constraint, links, coverage, hops)
    are documented in the module docstring of :mod:`hopopt.swarm`.

    Parameters
    ----------
    body : Body
    n_rovers : int
        ``N`` > ``options.min_degree``.
    options : SwarmOptions, optional
        Ranges, degree, iterations, step gain, connectivity, memory budgets (default ``SwarmOptions()``).
    hops : SwarmHops or bool, optional
        Solve every move as a ballistic hop (:func:`hopopt.solve_hop`); ``True`` is ``SwarmHops()``.
    initial : (N, 3) float [m], optional
        Initial positions (projected onto the surface); default a random
        compact layout (:func:`random_layout`) drawn with ``seed``.
    seed : int or numpy Generator, optional
        Seed of the random initial layout; the iterations themselves are deterministic.
    progress : bool
        Show a tqdm progress bar over the iterations.
    **legacy
        Deprecated, one release: the :class:`SwarmOptions` fields as keywords, and ``execute_hops``,
        ``hop_tof``, ``cone_deg``, ``hop_options`` (now ``hops=SwarmHops(tof, max_cone_deg, solver_options)``).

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
    o, hop_opts = _deploy_options(options, hops, legacy)
    n_rovers = _check_int(n_rovers, "n_rovers", 2)
    if n_rovers <= o.min_degree:
        raise ValueError(f"n_rovers={n_rovers} must exceed min_degree={o.min_degree} (a rover cannot have "
                         f"{o.min_degree} links among {n_rovers - 1} others); add rovers or lower min_degree")
    rng = _seed(seed)  # validated before any work; the layout draws from it
    o = o.resolved()
    d = _Deployment(body, _initial_layout(body, n_rovers, o, initial, rng), o, hop_opts)
    d.record(0)
    iterator = range(1, o.iterations + 1)
    if progress:
        from tqdm import tqdm
        iterator = tqdm(iterator, desc="swarm", unit="it")
    for it in iterator:
        d.iterate(it)
    reached = np.flatnonzero(d.degree.min(axis=1) >= o.min_degree)
    success, message = d.message()
    params = dict(n_rovers=n_rovers, comm_range=o.comm_range, sensing_range=o.sensing_range, max_hop=o.max_hop,
                  min_degree=o.min_degree, alpha=o.alpha, iterations=o.iterations, seed=seed,
                  execute_hops=hop_opts is not None, hop_tof=None if hop_opts is None or hop_opts.tof is None
                  else list(hop_opts.tof), line_of_sight=o.line_of_sight, antenna_height=o.antenna_height,
                  keep_connected=o.keep_connected, max_backtracks=o.max_backtracks, patch_radius=o.patch_radius,
                  coverage_resolution=o.coverage_resolution,
                  max_cone_deg=45.0 if hop_opts is None else hop_opts.max_cone_deg,
                  max_coverage_cells=o.max_coverage_cells, max_links=o.max_links)
    return SwarmResult(positions=d.positions, links=d.links_hist, degree=d.degree, components=d.components,
                       coverage=d.coverage, coverage_fraction=d.coverage / d.grid.total_area, moves=d.moves,
                       forces=d.forces, backtracks=d.backtracks, hops=d.hop_records, delta_v=d.delta_v,
                       degree_reached=int(reached[0]) if len(reached) else None, success=success, message=message,
                       n_iterations=o.iterations, wall_time=time.perf_counter() - t_start,
                       body_area=d.grid.total_area, params=params, timings=d.t_phase,
                       stats={"trial_moves": d.n_trials, "links_final": len(d.links_hist[-1]),
                              "coverage_cells_max": d.grid.last_cells})


def _surface_steps(body, R: np.ndarray, S: np.ndarray, max_hop: float) -> list:
    """:func:`_surface_step` of many rovers at once (one batched closest-point query per shrink)."""
    out: list = [None] * len(R)
    S = S.copy()
    todo = np.flatnonzero(np.linalg.norm(S, axis=1) > 0)
    for _ in range(8):
        if len(todo) == 0:
            break
        cand, _, _ = body.closest_point(R[todo] + S[todo])
        cand = np.asarray(cand, dtype=float).reshape(-1, 3)
        chord = np.linalg.norm(cand - R[todo], axis=1)
        ok = chord <= max_hop
        for row in np.flatnonzero(ok & (chord > 0)):
            out[todo[row]] = cand[row]
        S[todo[~ok]] *= (0.98 * max_hop / chord[~ok])[:, None]
        todo = todo[~ok]
    return out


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
