"""Evolutionary optimisation of multi-hop paths (Kalita & Thangavelautham, Eqs. 9-10, Figure 5).

An individual is a path ``Pi = [r_1 ... r_{n+1}]`` (surface points, start and
goal fixed) with transfer times ``Gamma = [tau_1 ... tau_n]``; its hop count n
is its own. The launch velocities ``Lambda`` come from the hop solver. The cost
is the paper's penalty function (Eq. 10)

    J = sum_i |v0_i| + 100 sum_i [max(0, |v0_i| - v_e,i)^2
                                  + max(0, theta_1,i - 45 deg)^2 + max(0, theta_2,i - 45 deg)^2]

with speeds in m/s and **angles in radians** (1 deg over the cone costs
100 * 0.01745^2 = 0.030 m/s, comparable to one hop's launch speed; in degrees
the penalty would dwarf the objective by 1e4). hopopt adds what the paper's
constraints leave implicit:

* a hop that does not converge, or whose chord exceeds the hop range Delta_max,
  costs ``FAIL_COST`` (10 m/s, far above any feasible path) plus the relative
  excess of its chord (the hop is not even solved);
* a hop whose arc passes through the mesh costs ``CLEARANCE_COST`` (1 m/s)
  plus 100 (depth [m])^2.

Each generation: N children by tournament selection, crossover (two paths
spliced at their closest pair of interior vertices, met at the projected
midpoint) and Gaussian mutation (each interior vertex moves by N(0, sigma_Pi^2)
per axis with probability 1/n and is projected back onto the mesh; each tau is
multiplied by 1 + N(0, sigma_Gamma^2) with probability 1/n; with probability
``p_delete`` one interior vertex is removed when the merged chord fits Delta);
N/2 new RRT samples are injected; the fittest N of parents, children and
samples survive. Hop solutions are cached by (r0, rf, tau), so unchanged genes
are never re-solved; fitness evaluation batches the new hops of a generation
and may run them in a process pool, which does not change any result.

Two variants (``evolve(..., options=EvolveOptions(variant=...))``, measured in docs/ea_convergence.md):

* ``"paper"``: the operators above with fixed sigma_Pi, sigma_Gamma;
* ``"converge"``: adds two operators the paper does not describe. The *pack*
  mutation (probability ``p_pack`` per child) re-cuts the child's corridor
  into hops of the full range Delta from one end (random), the remainder being
  the last hop: a launch speed grows like sqrt(chord) (|v0| = sqrt(g d) for the
  45 deg hop on flat ground), so fewer, full-range hops are cheaper
  (sum ~ sqrt(n g L)), and the paper's operators lower the hop count only by a
  deletion that needs two adjacent hops to fit in one. The *1/5 success rule*
  (Rechenberg) scales sigma_Pi and sigma_Gamma by ``STEP_UP`` up or down per
  generation as more or fewer than 1/5 of the children beat their parent, so a
  run keeps converging once its population has collapsed onto one corridor.
* ``"converge_inject"``: ``"converge"`` with the injected RRT samples re-cut by
  the pack operator too, so that fresh corridors can compete with the
  population (unpacked, they never survive a selection).
"""

from __future__ import annotations

import logging
import math
import time
from dataclasses import dataclass, field

import numpy as np

from .. import _validate as V
from .._validate import options_object, options_with_deprecated
from .rrt import Edge, HopOracle, surface_rrt

log = logging.getLogger(__name__)

#: penalty weight of Eq. (10)
PENALTY_WEIGHT = 100.0
#: cost of a hop that cannot be solved or is longer than the hop range [m/s]
FAIL_COST = 10.0
#: cost of a hop whose arc passes through the body [m/s] (plus 100 depth^2)
CLEARANCE_COST = 1.0
#: pack mutation: chord of the re-cut hops as a fraction of the hop range
PACK_FILL = 0.999
#: pack mutation: give up when a re-cut hop would be shorter than this fraction of the range
MIN_PACK_STEP = 0.2
#: 1/5 success rule: factor per generation and bounds of the step factor on sigma_pi, sigma_gamma
STEP_UP = 1.22
STEP_MIN = 0.02
STEP_MAX = 2.0
#: named settings of :func:`evolve` (``variant=``): the paper's operators, or with the pack mutation and
#: the 1/5 success rule (docs/ea_convergence.md)
VARIANTS = {
    "paper": {"p_pack": 0.0, "adapt_sigma": False, "pack_inject": False},
    "converge": {"p_pack": 0.1, "adapt_sigma": True, "pack_inject": False},
    "converge_inject": {"p_pack": 0.1, "adapt_sigma": True, "pack_inject": True},
}


@dataclass
class Individual:
    """A candidate path.

    Attributes
    ----------
    nodes : (n+1, 3) float [m]
    tofs : (n,) float [s]
    cost : float
        J of Eq. (10) plus hopopt's failure penalties [m/s].
    edges : list of Edge or None
    feasible : bool
        Every hop admissible and within the hop range.
    origin : str
        "rrt", "child" or "inject".
    """

    nodes: np.ndarray
    tofs: np.ndarray
    cost: float = float("inf")
    edges: list | None = None
    feasible: bool = False
    origin: str = "rrt"
    delta: float = float("nan")
    guesses: list | None = field(default=None, repr=False)
    born: int = 0
    parent_cost: float = float("nan")

    @property
    def n_hops(self) -> int:
        return len(self.tofs)

    @property
    def total_delta_v(self) -> float:
        """Sum of launch speeds [m/s] (inf when a hop is unsolved)."""
        if self.edges is None:
            return float("inf")
        return float(sum(e.delta_v for e in self.edges))


def hop_cost(e: Edge | None, chord: float, max_hop: float, cone_max: float) -> tuple[float, bool]:
    """Cost contribution [m/s] of one hop and whether it is admissible."""
    if e is None or chord > max_hop * (1 + 1e-9):
        return FAIL_COST * (1.0 + max(0.0, chord - max_hop) / max_hop), False
    if not e.success or e.v0 is None:
        return FAIL_COST, False
    v = e.delta_v
    pen = (max(0.0, v - e.escape_speed) ** 2 + max(0.0, e.launch_angle - cone_max) ** 2
           + max(0.0, e.landing_angle - cone_max) ** 2)
    c = v + PENALTY_WEIGHT * pen
    if np.isfinite(e.clearance) and not e.clearance > e.limits.min_clearance:
        c += CLEARANCE_COST + PENALTY_WEIGHT * (e.limits.min_clearance - e.clearance) ** 2
    return c, e.admissible


@dataclass
class EAResult:
    """Outcome of :func:`evolve`.

    Attributes
    ----------
    best : Individual or None
        Lowest-cost feasible individual seen (None when none was feasible).
    best_any : Individual or None
        Lowest-cost individual of the last population (may be infeasible).
    history_best, history_mean : (G+1,) float [m/s]
        Best and mean cost J of the population after each generation (entry 0: initial population).
    history_feasible : (G+1,) int
        Feasible individuals in each population.
    population : list of Individual
    success : bool
    message : str
    generations : int
    rrt_samples : int
        RRT samples drawn (initial and injected).
    timings : dict [s]
        "rrt" (initial population), "ea" (generations, including injected samples).
    history_step : (G+1,) float
        Factor on sigma_Pi and sigma_Gamma used by each generation's mutations (1 without
        ``adapt_sigma``; entry 0: 1).
    """

    best: Individual | None
    best_any: Individual | None
    history_best: np.ndarray
    history_mean: np.ndarray
    history_feasible: np.ndarray
    population: list
    success: bool
    message: str
    generations: int
    rrt_samples: int
    timings: dict
    history_step: np.ndarray = field(default_factory=lambda: np.array([]))


@dataclass(frozen=True)
class EvolveOptions:
    """The settings of one evolutionary run (:func:`evolve`, :class:`Evolver`); the names match
    :class:`hopopt.planning.EAOptions` (population, generations, inject, delta_range) and
    :class:`hopopt.planning.SearchOptions` (goal_bias, weight; ``rrt_iterations`` is its ``iterations``).

    Attributes
    ----------
    population : int
        N, individuals kept per generation.
    generations : int
        Generations after the initial population.
    delta_range : (a, b) float [m], optional
        Delta ~ U(a, b) for each RRT sample (default fixed Delta = max_hop); b <= max_hop.
    inject : int, optional
        RRT samples added per generation (default N // 2).
    rrt_iterations : int
        RRT iteration budget per sample.
    goal_bias : float
        Probability that an RRT sample's random state is the goal.
    sigma_pi : float [m], optional
        Standard deviation of vertex mutation per axis (default 0.1 max_hop).
    sigma_gamma : float
        Relative standard deviation of tau mutation.
    crossover_rate, p_delete : float
        Probabilities of a crossover per child and of a vertex deletion per mutation.
    weight : {"delta_v", "chord"}
        The RRT samples' edge weight.
    max_sample_attempts : int, optional
        RRT samples tried for the initial population (default 3 N).
    variant : {"paper", "converge", "converge_inject"}
        Operator set (module docstring, :data:`VARIANTS`).
    p_pack, adapt_sigma, pack_inject : optional
        Override the variant's pack probability per child, its 1/5 success rule, and whether each injected RRT
        sample is re-cut by the pack operator before it is evaluated.
    """

    population: int = 10
    generations: int = 20
    delta_range: tuple | None = None
    inject: int | None = None
    rrt_iterations: int = 300
    goal_bias: float = 0.1
    sigma_pi: float | None = None
    sigma_gamma: float = 0.1
    crossover_rate: float = 0.5
    p_delete: float = 0.2
    weight: str = "delta_v"
    max_sample_attempts: int | None = None
    variant: str = "paper"
    p_pack: float | None = None
    adapt_sigma: bool | None = None
    pack_inject: bool | None = None

    def __post_init__(self):
        if self.variant not in VARIANTS:
            raise ValueError(f"variant={self.variant!r}: use one of {tuple(VARIANTS)}")
        for name, check in {
                "population": V.positive_int, "generations": V.nonnegative_int, "rrt_iterations": V.positive_int,
                "goal_bias": V.probability, "sigma_gamma": V.nonnegative, "crossover_rate": V.probability,
                "p_delete": V.probability}.items():
            check(getattr(self, name), f"EvolveOptions.{name}")
        for name, check in {  # None: the default (see the attributes)
                "inject": V.nonnegative_int, "sigma_pi": V.nonnegative, "max_sample_attempts": V.positive_int,
                "p_pack": V.probability, "adapt_sigma": V.boolean, "pack_inject": V.boolean}.items():
            V.optional(check, getattr(self, name), f"EvolveOptions.{name}")
        V.choice(self.weight, "EvolveOptions.weight", ("delta_v", "chord"))
        if self.delta_range is not None:
            a, b = (V.positive(x, f"EvolveOptions.delta_range[{i}]", "m") for i, x in enumerate(self.delta_range))
            if a > b:
                raise ValueError(f"EvolveOptions.delta_range={tuple(self.delta_range)!r}: need a <= b [m]")

    @classmethod
    def coerce(cls, value, name: str = "options"):
        return options_object(value, cls, name)

    def resolved(self, name: str) -> float | bool:
        """``p_pack``, ``adapt_sigma`` or ``pack_inject``: the field, or the variant's value when it is None."""
        v = getattr(self, name)
        if v is None:
            return VARIANTS[self.variant][name]
        return float(v) if name == "p_pack" else bool(v)


#: :func:`evolve`'s own keywords (never moved into EvolveOptions)
_DIRECT = ("progress", "callback", "hop_penalty")


def evolve_keywords(kwargs: dict, defaults: dict | None = None) -> dict:
    """Keyword arguments of :func:`evolve` in its current spelling, from a flat dict of settings
    (``plan_path``'s ``EAOptions.evolve``, e.g. ``{"variant": "converge", "hop_penalty": pen}``): the fields of
    :class:`EvolveOptions` go into ``options=`` (merged into an ``options`` entry: a flat key overrides its
    field), ``progress``, ``callback`` and ``hop_penalty`` stay. ``defaults`` (flat) apply where ``kwargs``
    sets nothing (neither the key nor an ``options`` object, which is the caller's whole choice)."""
    kw = dict(kwargs)
    for k, v in (defaults or {}).items():
        if k not in kw and (k in _DIRECT or kw.get("options") is None):
            kw[k] = v
    opts = kw.pop("options", None)
    direct = {k: kw.pop(k) for k in list(kw) if k in _DIRECT}
    return {**direct, **options_with_deprecated("evolve", {"options": (EvolveOptions, opts)}, kw, warn=False)}


class Evolver:
    """State of one evolutionary run (see :func:`evolve`)."""

    def __init__(self, oracle: HopOracle, start, goal, *, max_hop: float, rng,
                 options: EvolveOptions | dict | None = None, **deprecated):
        """``options``: :class:`EvolveOptions` (``p_pack``, ``adapt_sigma`` default to the variant's); the old
        keywords (``delta_range=``, ``sigma_pi=``, ...) still work for one release, with a DeprecationWarning."""
        o = options_with_deprecated("Evolver", {"options": (EvolveOptions, options)}, deprecated)["options"]
        self.options = o
        self.o = oracle
        self.body = oracle.body
        self.start = np.asarray(start, float)
        self.goal = np.asarray(goal, float)
        self.max_hop = float(max_hop)
        self.delta_range = (max_hop, max_hop) if o.delta_range is None else o.delta_range
        self.rng = rng
        self.rrt_iterations = int(o.rrt_iterations)
        self.goal_bias = o.goal_bias
        self.sigma_pi = 0.1 * self.max_hop if o.sigma_pi is None else float(o.sigma_pi)
        self.sigma_gamma = float(o.sigma_gamma)
        self.crossover_rate = float(o.crossover_rate)
        self.p_delete = float(o.p_delete)
        self.p_pack = o.resolved("p_pack")
        self.adapt_sigma = o.resolved("adapt_sigma")
        #: factor on sigma_pi and sigma_gamma (1/5 success rule when adapt_sigma)
        self.step = 1.0
        self.weight = o.weight
        self.cone_max = oracle.limits.max_cone
        self.samples = 0
        self.last_message = ""
        #: optional extra cost [m/s] of a solved hop, ``hop_penalty(edge)`` (e.g. hopopt.touchdown.LandingPenalty)
        self.hop_penalty = None

    # -------------------------------------------------------------- samples
    def draw_delta(self) -> float:
        a, b = self.delta_range
        return float(a) if a == b else float(self.rng.uniform(a, b))

    def rrt_sample(self, verify: bool, origin: str) -> Individual | None:
        delta = self.draw_delta()
        self.samples += 1
        r = surface_rrt(self.o, self.start, self.goal, delta=delta, rng=self.rng, iterations=self.rrt_iterations,
                        goal_bias=self.goal_bias, lazy=True, weight=self.weight, verify=verify)
        self.last_message = r.message
        if not r.success:
            log.debug("RRT sample failed: %s", r.message)
            return None
        if verify:
            tofs = r.tofs
            guesses = [e.v0 for e in r.edges]
        else:
            tofs = np.array([self.o.sample_tof(self.rng, a, b) for a, b in zip(r.path[:-1], r.path[1:], strict=True)])
            guesses = None
        return Individual(r.path.copy(), np.asarray(tofs, float), origin=origin, delta=delta, guesses=guesses)

    # -------------------------------------------------------------- fitness
    def evaluate(self, inds: list[Individual]) -> None:
        tasks, where = [], []
        for k, ind in enumerate(inds):
            if ind.edges is not None:
                continue
            for i in range(ind.n_hops):
                a, b = ind.nodes[i], ind.nodes[i + 1]
                if np.linalg.norm(b - a) > self.max_hop * (1 + 1e-9):
                    continue
                g = ind.guesses[i] if ind.guesses is not None and i < len(ind.guesses) else None
                tasks.append((a, b, float(ind.tofs[i]), g))
                where.append((k, i))
        res = self.o.solve_many(tasks)
        got = {kw: e for kw, e in zip(where, res, strict=True)}
        for k, ind in enumerate(inds):
            if ind.edges is not None:
                continue
            edges, total, ok = [], 0.0, True
            for i in range(ind.n_hops):
                e = got.get((k, i))
                chord = float(np.linalg.norm(ind.nodes[i + 1] - ind.nodes[i]))
                c, adm = hop_cost(e, chord, self.max_hop, self.cone_max)
                if self.hop_penalty is not None and e is not None and e.success and e.vf is not None:
                    c += float(self.hop_penalty(e))
                edges.append(e)
                total += c
                ok &= adm
            ind.edges, ind.cost, ind.feasible = edges, float(total), bool(ok)
            ind.guesses = None

    # -------------------------------------------------------------- variation
    def _project(self, p: np.ndarray) -> np.ndarray:
        return self.body.closest_point(p)[0]

    def crossover(self, a: Individual, b: Individual) -> Individual:
        ia, ib = a.nodes[1:-1], b.nodes[1:-1]
        if len(ia) == 0 or len(ib) == 0:
            return self.copy(a)
        d = np.linalg.norm(ia[:, None, :] - ib[None, :, :], axis=2)
        i, j = np.unravel_index(int(np.argmin(d)), d.shape)
        if d[i, j] > 0.5 * self.max_hop:
            return self.copy(a)
        i, j = int(i) + 1, int(j) + 1          # indices into the full node arrays
        m = a.nodes[i] if d[i - 1, j - 1] == 0 else self._project(0.5 * (a.nodes[i] + b.nodes[j]))
        nodes = np.vstack([a.nodes[:i], m[None], b.nodes[j + 1:]])
        tofs = np.concatenate([a.tofs[:i], b.tofs[j:]])
        guesses = [e.v0 if e is not None else None for e in (a.edges or [None] * a.n_hops)][:i] + \
                  [e.v0 if e is not None else None for e in (b.edges or [None] * b.n_hops)][j:]
        return Individual(nodes, tofs, origin="child", delta=a.delta, guesses=guesses)

    def copy(self, a: Individual) -> Individual:
        g = [e.v0 if e is not None else None for e in a.edges] if a.edges is not None else None
        return Individual(a.nodes.copy(), a.tofs.copy(), origin="child", delta=a.delta, guesses=g)

    def mutate(self, c: Individual) -> Individual:
        rng = self.rng
        n = c.n_hops
        nodes, tofs = c.nodes.copy(), c.tofs.copy()
        guesses = list(c.guesses) if c.guesses is not None else [None] * n
        changed = False
        if n >= 2 and self.p_pack > 0.0 and rng.random() < self.p_pack:
            packed = self.pack(nodes, forward=bool(rng.random() < 0.5))
            if packed is not None:
                return packed
        if n >= 2 and rng.random() < self.p_delete:
            k = int(rng.integers(1, n))                  # interior vertex to remove
            if np.linalg.norm(nodes[k + 1] - nodes[k - 1]) <= self.max_hop:
                mu, _ = self.o.tof_params(nodes[k - 1], nodes[k + 1])
                nodes = np.delete(nodes, k, axis=0)
                tofs = np.concatenate([tofs[:k - 1], [mu], tofs[k + 1:]])
                guesses = guesses[:k - 1] + [None] + guesses[k + 1:]
                n -= 1
                changed = True
        p = 1.0 / max(n, 1)
        while not changed:
            for k in range(1, n):
                if rng.random() < p:
                    nodes[k] = self._project(nodes[k] + self.step * self.sigma_pi * rng.standard_normal(3))
                    changed = True
            for k in range(n):
                if rng.random() < p:
                    tofs[k] = max(tofs[k] * (1.0 + self.step * self.sigma_gamma * float(rng.standard_normal())),
                                  0.2 * tofs[k])
                    changed = True
        return Individual(nodes, tofs, origin=c.origin, delta=c.delta, guesses=guesses)

    def pack(self, nodes: np.ndarray, forward: bool = True) -> Individual | None:
        """The same corridor re-cut into hops of (almost) the full range (None if no hop is saved or moved).

        Walks the polyline ``nodes`` from one end and places each next node on it at chord
        ``PACK_FILL * max_hop`` from the previous one (projected onto the mesh, shortened until
        the chord fits); the remainder is the last hop. Transfer times are the oracle's mean ones.
        """
        P = nodes if forward else nodes[::-1]
        target = PACK_FILL * self.max_hop
        out = [P[0]]
        j = 0                                   # current point lies on segment j .. j+1 (or is P[j])
        cur = P[0]
        for _ in range(4 * len(P) + 10):
            if np.linalg.norm(P[-1] - cur) <= self.max_hop:
                break
            # first polyline vertex beyond j farther than target from cur
            k = j + 1
            while k < len(P) - 1 and np.linalg.norm(P[k] - cur) <= target:
                k += 1
            a, b = (cur if k == j + 1 else P[k - 1]), P[k]
            lo, hi = 0.0, 1.0                   # |a + t (b - a) - cur| crosses target on [0, 1]
            for _ in range(40):
                mid = 0.5 * (lo + hi)
                if np.linalg.norm(a + mid * (b - a) - cur) <= target:
                    lo = mid
                else:
                    hi = mid
            q = self._project(a + lo * (b - a))
            for _ in range(8):                  # projection lengthened the chord: pull the point back
                d = float(np.linalg.norm(q - cur))
                if d <= self.max_hop:
                    break
                q = self._project(cur + (target / d) * (q - cur))
            if np.linalg.norm(q - cur) > self.max_hop or np.linalg.norm(q - cur) < MIN_PACK_STEP * self.max_hop:
                return None
            out.append(q)
            cur, j = q, k - 1
        else:
            return None
        out.append(P[-1])
        new = np.asarray(out if forward else out[::-1])
        if len(new) > len(nodes):
            return None
        tofs = np.array([self.o.tof_params(a, b)[0] for a, b in zip(new[:-1], new[1:], strict=True)])
        return Individual(new, tofs, origin="child", delta=self.max_hop, guesses=None)

    def adapt(self, children: list[Individual]) -> None:
        """Rechenberg's 1/5 success rule on :attr:`step` (children better than their parent)."""
        if not self.adapt_sigma or not children:
            return
        ps = sum(c.cost < c.parent_cost for c in children) / len(children)
        self.step *= STEP_UP if ps > 0.2 else (1.0 if ps == 0.2 else 1.0 / STEP_UP)
        self.step = min(max(self.step, STEP_MIN), STEP_MAX)

    def tournament(self, pop: list[Individual]) -> Individual:
        i, j = self.rng.integers(len(pop), size=2)
        return pop[i] if (pop[i].cost, i) <= (pop[j].cost, j) else pop[j]


def evolve(oracle: HopOracle, start, goal, *, max_hop: float, rng, options: EvolveOptions | dict | None = None,
           progress: bool = False, callback=None, hop_penalty=None, **deprecated) -> EAResult:
    """Evolve multi-hop paths from ``start`` to ``goal`` (Figure 5).

    A pipeline of named stages: :func:`_initial_population` (RRT samples, evaluated and selected), then per
    generation :func:`_generation` (children by tournament, crossover and mutation; injected RRT samples; the
    fittest N survive).

    Parameters
    ----------
    oracle : HopOracle
        Hop solver on the search body.
    start, goal : (3,) float [m]
        Surface points of the search body.
    max_hop : float [m]
        Hop range: no hop chord may exceed it.
    rng : numpy.random.Generator
    options : EvolveOptions or dict, optional
        Population, generations, the RRT samples, the operators and the variant (:class:`EvolveOptions`).
    progress : bool
        tqdm bar over generations.
    callback : callable, optional
        ``callback(generation, population, children, injected)`` after each generation's selection
        (``Individual.born`` and ``Individual.parent_cost`` tell survivors and successes apart).
    hop_penalty : callable, optional
        ``hop_penalty(edge) -> float`` [m/s] added to the cost of every converged hop, e.g.
        :class:`hopopt.touchdown.LandingPenalty` (post-contact travel); None (default) leaves the cost as above.
    **deprecated
        The fields of :class:`EvolveOptions` as keywords still work for one release, with a
        ``DeprecationWarning`` naming the new spelling.
    """
    t0 = time.perf_counter()
    o = options_with_deprecated("evolve", {"options": (EvolveOptions, options)}, deprecated)["options"]
    ev = Evolver(oracle, start, goal, max_hop=max_hop, rng=rng, options=o)
    ev.hop_penalty = hop_penalty
    N = int(o.population)
    n_inject = N // 2 if o.inject is None else int(o.inject)
    attempts = o.max_sample_attempts if o.max_sample_attempts is not None else 3 * N
    pop = _initial_population(ev, N, attempts)
    t_rrt = time.perf_counter() - t0
    if not pop:
        return EAResult(None, None, np.array([]), np.array([]), np.array([], dtype=int), [], False,
                        f"no RRT sample reached the goal in {attempts} attempts (last: {ev.last_message})", 0,
                        ev.samples, {"rrt": t_rrt, "ea": 0.0})
    ev.evaluate(pop)
    pop = _select(pop, N)
    best = _best_feasible(pop, None)
    hb, hm, hf = [pop[0].cost], [float(np.mean([p.cost for p in pop]))], [sum(p.feasible for p in pop)]
    hs = [1.0]
    t1 = time.perf_counter()
    from tqdm.auto import tqdm
    generations = o.generations
    bar = tqdm(range(int(generations)), desc="EA", unit="gen", disable=not progress, leave=False)
    for _g in bar:
        hs.append(ev.step)
        pop, children, new = _generation(ev, pop, _g, N, n_inject, o.resolved("pack_inject"))
        best = _best_feasible(pop, best)
        hb.append(pop[0].cost)
        hm.append(float(np.mean([p.cost for p in pop])))
        hf.append(sum(p.feasible for p in pop))
        bar.set_postfix(best=f"{pop[0].cost:.4g}", hops=oracle.hops_solved)
        if callback is not None:
            callback(_g + 1, pop, children, new)
    bar.close()
    timings = {"rrt": t_rrt, "ea": time.perf_counter() - t1}
    ok = best is not None
    msg = (f"best feasible path: {best.n_hops} hops, total Delta-v {best.total_delta_v:.5g} m/s"
           if ok else f"no feasible individual after {generations} generations (best J {pop[0].cost:.4g})")
    return EAResult(best, pop[0], np.array(hb), np.array(hm), np.array(hf, dtype=int), pop, ok, msg,
                    int(generations), ev.samples, timings, np.array(hs))


def _initial_population(ev: Evolver, N: int, attempts: int) -> list[Individual]:
    """Up to N verified RRT samples, from at most ``attempts`` tries."""
    pop: list[Individual] = []
    for _ in range(attempts):
        if len(pop) >= N:
            break
        ind = ev.rrt_sample(verify=True, origin="rrt")
        if ind is not None:
            pop.append(ind)
    return pop


def _generation(ev: Evolver, pop: list[Individual], g: int, N: int, n_inject: int, pack_inject: bool):
    """One generation: N children, ``n_inject`` new RRT samples, evaluation, step adaptation and selection;
    (survivors, children, injected)."""
    children = []
    for _ in range(N):
        a = ev.tournament(pop)
        if ev.rng.random() < ev.crossover_rate and len(pop) > 1:
            b = ev.tournament(pop)
            c = ev.crossover(a, b) if b is not a else ev.copy(a)
            pc = min(a.cost, b.cost)
        else:
            c = ev.copy(a)
            pc = a.cost
        c = ev.mutate(c)
        c.born, c.parent_cost = g + 1, pc
        children.append(c)
    new = []
    for _ in range(n_inject):
        ind = ev.rrt_sample(verify=False, origin="inject")
        if ind is not None and pack_inject:
            packed = ev.pack(ind.nodes, forward=bool(ev.rng.random() < 0.5))
            if packed is not None:
                packed.origin = "inject"
                ind = packed
        if ind is not None:
            ind.born = g + 1
            new.append(ind)
    ev.evaluate(children + new)
    ev.adapt(children)
    return _select(pop + children + new, N), children, new


def _select(pool: list[Individual], n: int) -> list[Individual]:
    order = np.argsort(np.array([p.cost for p in pool]), kind="stable")
    return [pool[i] for i in order[:n]]


def _best_feasible(pop, best):
    for p in pop:
        if p.feasible and (best is None or p.cost < best.cost):
            return p
    return best


def path_cost_terms(ind: Individual, max_hop: float, cone_max: float = math.radians(45.0)) -> list[float]:
    """Per-hop cost terms [m/s] of an evaluated individual (for tables and tests)."""
    return [hop_cost(e, float(np.linalg.norm(b - a)), max_hop, cone_max)[0]
            for e, a, b in zip(ind.edges, ind.nodes[:-1], ind.nodes[1:], strict=True)]


#: refinement starts closer than this fraction of the hop range at every node are one start
START_DUPLICATE = 0.02


@dataclass
class RefineStart:
    """One seed of a multi-start refinement (:func:`refine_starts`).

    Attributes
    ----------
    label : str
        ``"search"`` (the path as given), ``"repack-opposite"`` / ``"repack-same"`` (its corridor re-cut by
        :meth:`Evolver.pack` with the short remainder hop at the other / the same end of each leg as the
        path's shortest hop), ``"population-k"`` (the k-th cheapest distinct feasible individual of the EA's
        final population, k >= 1).
    nodes : (n+1, 3) float [m]
    tofs : (n,) float [s]
    v0 : (n, 3) float [m/s]
        Launch velocities of the hop solutions (the refiner's seed).
    search_dv : float [m/s]
        Sum of |v0|.
    """

    label: str
    nodes: np.ndarray
    tofs: np.ndarray
    v0: np.ndarray
    search_dv: float


def _same_start(a: np.ndarray, b: np.ndarray, tol: float) -> bool:
    return a.shape == b.shape and bool(np.all(np.linalg.norm(a - b, axis=1) <= tol))


def refine_starts(oracle: HopOracle, nodes, tofs, v0, *, max_hop: float, starts: int = 2, fixed=None,
                  population=()) -> list[RefineStart]:
    """Distinct seeds for a multi-start refinement of a search path, the path itself first.

    A local refinement keeps the arrangement of the hops it is given. Paths whose hops are all at the range but
    one short remainder hop are separate local optima by where that remainder sits (docs/ea_convergence.md), so
    after the path itself come its corridor re-cut by the pack operator with the remainder at the other end of
    each leg (between ``fixed`` nodes) than its shortest hop, then at the same end, then the cheapest feasible
    individuals of ``population`` (a one-leg path's final EA population). A re-cut is solved by ``oracle``
    (transfer times: its mean ones) and dropped when a hop does not converge or the re-cut is impossible; a seed
    within :data:`START_DUPLICATE` ``max_hop`` of an earlier one at every node is dropped.

    Parameters
    ----------
    oracle : HopOracle
        The search's hop oracle (body, limits, cache).
    nodes : (n+1, 3) float [m]
    tofs : (n,) float [s]
    v0 : (n, 3) float [m/s]
    max_hop : float [m]
        Hop range of the re-cuts.
    starts : int
        At most this many seeds (1: the path only).
    fixed : (n+1,) bool, optional
        Nodes that stay (waypoints); first and last always.
    population : sequence of Individual
        Evaluated individuals (``Individual.edges`` set); infeasible ones are skipped.

    Returns
    -------
    list of RefineStart
        Between 1 and ``starts`` seeds.
    """
    starts = V.positive_int(starts, "starts")
    nodes = np.asarray(nodes, float)
    tofs = np.asarray(tofs, float)
    v0 = np.asarray(v0, float)
    n = len(tofs)
    fixed = np.zeros(n + 1, bool) if fixed is None else np.array(fixed, bool)
    if fixed.shape != (n + 1,):
        raise ValueError(f"fixed must have one entry per node ({n + 1}), got shape {fixed.shape}")
    fixed[[0, -1]] = True
    tol = START_DUPLICATE * float(max_hop)
    out = [RefineStart("search", nodes, tofs, v0, float(np.linalg.norm(v0, axis=1).sum()))]

    def add(start: RefineStart) -> None:
        if len(out) < starts and not any(_same_start(start.nodes, s.nodes, tol) for s in out):
            out.append(start)

    cuts = np.flatnonzero(fixed)
    chords = np.linalg.norm(np.diff(nodes, axis=0), axis=1)
    for label, same in (("repack-opposite", False), ("repack-same", True)):
        if len(out) >= starts:
            break
        legs = []
        for a, b in zip(cuts[:-1], cuts[1:], strict=True):
            leg = nodes[a:b + 1]
            short_first = int(np.argmin(chords[a:b])) < 0.5 * (b - a)
            # pack(forward=True) leaves the remainder as the leg's last hop
            ev = Evolver(oracle, leg[0], leg[-1], max_hop=max_hop, rng=np.random.default_rng(0))
            ind = ev.pack(leg, forward=short_first != same) if b - a >= 2 else None
            legs.append((ev, leg if ind is None else ind.nodes, None if ind is None else ind.tofs,
                         tofs[a:b], v0[a:b]))
        if all(t is None for _, _, t, _, _ in legs):
            continue
        inds = [Individual(lg, t, origin="child", delta=max_hop) for _, lg, t, _, _ in legs if t is not None]
        legs[0][0].evaluate(inds)
        it = iter(inds)
        new_nodes, new_tofs, new_v0, ok = [nodes[:1]], [], [], True
        for _, lg, t, t_old, v_old in legs:
            if t is None:
                new_tofs.append(t_old)
                new_v0.append(v_old)
            else:
                ind = next(it)
                ok &= all(e is not None and e.success for e in ind.edges)
                if ok:
                    new_tofs.append(ind.tofs)
                    new_v0.append(np.array([e.v0 for e in ind.edges]))
            new_nodes.append(lg[1:])
        if not ok:
            log.debug("refine_starts: %s dropped (a re-cut hop did not converge)", label)
            continue
        v = np.vstack(new_v0)
        add(RefineStart(label, np.vstack(new_nodes), np.concatenate(new_tofs), v,
                        float(np.linalg.norm(v, axis=1).sum())))
    if len(cuts) == 2:
        pool = sorted((p for p in population if p.feasible and p.edges is not None), key=lambda p: p.cost)
        for k, p in enumerate(pool, 1):
            if len(out) >= starts:
                break
            v = np.array([e.v0 for e in p.edges])
            add(RefineStart(f"population-{k}", np.asarray(p.nodes, float), np.asarray(p.tofs, float), v,
                            float(np.linalg.norm(v, axis=1).sum())))
    return out
