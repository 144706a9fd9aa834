"""Convergence study of the evolutionary path optimiser (paper Figure 6, right).

Runs :func:`hopopt.planning.evolution.evolve` for several variants and seeds on the
Figure 6 scenario (start [-144, 53.21, 84.67] m, goal [222.5, -49.89, 49.26] m,
Delta = 50 m, Delta ~ U(25, 50) m for the RRT samples) and prints, per generation,
the mean and standard deviation over the seeds of the best cost J (Eq. 10), then
per variant the first generation from which that standard deviation stays below
``--target-std``, the hop solves per run, the final hop counts and the injected
samples that ever survived a selection. With ``--refine`` each run's best path is
refined (``--refiner scp``: ``ea+scp``'s SCP on the search body; ``--refiner ipopt``:
``ea+refine``'s Ipopt multiple shooting on the search body, checked on the exact
field) and per run the EA best, the refined cost, success, the excess over the best
refined run, the hop counts and the wall time are printed. ``--refine-starts K`` refines
up to K seeds per run as ``plan_path(..., ea=EAOptions(refine_starts=K))`` does (the EA
best and its corridor re-cut with the short remainder hop at the other / the same end)
and keeps the cheapest accepted one; every start's outcome is printed, then where each
kept path has its short hop and how far apart the runs' kept paths are.

Variants (keyword arguments of ``evolve``):

* ``paper``: the paper's algorithm as hopopt implements it (fixed sigma_Pi = 0.1 Delta,
  sigma_Gamma = 0.1, N/2 injected RRT samples, truncation to the fittest N);
* ``adapt``: + the 1/5 success rule on the mutation scales;
* ``pack``: + the pack mutation (a corridor re-cut into full-range hops), p = 0.1;
* ``pack+adapt``: both (hopopt's ``EvolveOptions(variant="converge")``);
* ``pack+adapt-noinject``: both, without the injected samples;
* ``pack+adapt+packinject``: both, and the injected samples re-cut by the pack operator
  (``EvolveOptions(variant="converge_inject")``).

Exit status 1 when the claim for the variant named by ``--claim`` fails: every one of
its runs ends at the smallest hop count of any run in the study, and (when ``paper`` is
in the study) its mean best cost at ``--target-gen`` is at least ``--min-gain`` below the
paper variant's, and (unless ``--no-require-std``) the paper's own claim, std(best) <=
``--target-std`` at ``--target-gen`` (met by ``pack+adapt+packinject``, not by ``paper`` or
``pack+adapt``: docs/ea_convergence.md); ``--refine`` adds that every run's refinement succeeded and lands
within ``--refine-spread`` of the best refined run (a failed refinement reports the seed's cost).

Usage::

    OPENBLAS_NUM_THREADS=1 python benchmarks/ea_convergence.py                      # 3 variants, 4 seeds x 30 gens
    python benchmarks/ea_convergence.py --seeds 10 --generations 50 --target-gen 30 --log out/ea.log
    python benchmarks/ea_convergence.py --body itokawa_like --population 6 --generations 12 --seeds 3
    python benchmarks/ea_convergence.py --variants pack+adapt+packinject --seeds 1 --first-seed 4 --refine \
        --refiner ipopt --save out/ea-4.npz                                          # one seed, Ipopt-refined
    python benchmarks/ea_convergence.py --variants pack+adapt+packinject --refine --refiner ipopt \
        --load out/ea-0.npz out/ea-4.npz out/ea-7.npz                                # one table of saved runs
    python benchmarks/ea_convergence.py --variants pack+adapt+packinject --refine --refiner ipopt \
        --refine-starts 3 --load out/ea-0.npz out/ea-4.npz out/ea-7.npz              # multi-start refinement
"""

from __future__ import annotations

import argparse
import ast
import os
import sys
import time
import warnings

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402
from tqdm.auto import tqdm  # noqa: E402

from hopopt import bodies  # noqa: E402
from hopopt.planning.evolution import VARIANTS, EvolveOptions, evolve  # noqa: E402
from hopopt.planning.rrt import HopOracle  # noqa: E402

START = [-144.0, 53.21, 84.67]
GOAL = [222.5, -49.89, 49.26]
STUDY = {
    "paper": dict(variant="paper"),
    "adapt": dict(variant="paper", adapt_sigma=True),
    "pack": dict(variant="paper", p_pack=VARIANTS["converge"]["p_pack"]),
    "pack+adapt": dict(variant="converge"),
    "pack+adapt-noinject": dict(variant="converge", inject=0),
    "pack+adapt+packinject": dict(variant="converge_inject"),
}


def load(name: str):
    if name == "fast":
        return bodies.itokawa(resolution="full").fast
    if name in ("4k", "1k"):
        return bodies.itokawa(resolution=name)
    if name == "itokawa_like":
        return bodies.itokawa_like(subdivisions=3)
    raise ValueError(name)


def run(body, variant: str, seed: int, args):
    o = HopOracle(body)
    s = body.closest_point(np.asarray(START))[0]
    g = body.closest_point(np.asarray(GOAL))[0]
    surv = [0]

    def cb(gen, pop, children, new):
        surv[0] += sum(1 for p in pop if p.born == gen and p.origin == "inject")

    t0 = time.perf_counter()
    r = evolve(o, s, g, max_hop=args.delta, rng=np.random.default_rng(seed), callback=cb,
               options=EvolveOptions(population=args.population, generations=args.generations,
                                     delta_range=(args.delta_min, args.delta), **STUDY[variant]))
    return r, o.hops_solved, time.perf_counter() - t0, surv[0]


def refine_run(body, b, args) -> dict:
    """Refine one run's best as ``plan_path`` does with ``EAOptions(refine_starts=args.refine_starts)``.

    The seeds are :func:`~hopopt.planning.evolution.refine_starts` of the run's best (the saved runs hold no
    final population, so: the best and its two re-cuts), each refined by :func:`refine_one`, and the kept one
    is chosen by plan_path's rule (``_pick_refined``: the cheapest accepted, successes first, never above the
    EA best). A dict of the kept outcome, with ``starts``: each seed's record.
    """
    if args.refine_starts == 1:
        return refine_one(body, b, args)
    from hopopt.planning.evolution import refine_starts
    from hopopt.planning.plan import _pick_refined

    seeds = refine_starts(HopOracle(body), b["nodes"], b["tofs"], b["v0"], max_hop=args.delta,
                          starts=args.refine_starts)
    outs, records = [], []
    for st in seeds:
        r = refine_one(body, dict(nodes=st.nodes, tofs=st.tofs, v0=st.v0), args)
        outs.append(r)
        records.append(dict(label=st.label, hops=len(st.tofs), seed_dv=st.search_dv, dv=r["dv"],
                            success=r["success"], worst_violation=r["worst_violation"], message=r["message"],
                            wall=r["wall"], chosen=False, iterate_dv=r["iterate_dv"],
                            short_hop=_short_hop(r["nodes"]), nodes=r["nodes"], chart_dv=r["chart_dv"]))
    k = _pick_refined(records, float(np.linalg.norm(b["v0"], axis=1).sum()))
    out = dict(outs[0 if k is None else k])
    if k is None:   # plan_path keeps the EA's path
        out.update(dv=float(np.linalg.norm(b["v0"], axis=1).sum()), success=False,
                   message="no start accepted: " + "; ".join(f"{r['label']}: {r['message'][:80]}" for r in records))
    out.update(starts=records, n_starts=args.refine_starts, wall=sum(r["wall"] for r in records))
    return out


def _short_hop(nodes) -> str:
    """Where the shortest hop of a path is: ``"<index>:<chord m>"``."""
    ch = np.linalg.norm(np.diff(np.asarray(nodes), axis=0), axis=1)
    i = int(np.argmin(ch))
    return f"{i}:{ch[i]:.1f}"


def refine_one(body, b, args) -> dict:
    """Refine one run's best path ``b`` (a ``res`` record) as ``args.refiner`` says; a dict of the outcome.

    ``"scp"``: :func:`~hopopt.planning.scp.refine_scp` on the search body (``polish=False``), the study's old
    refinement. ``"ipopt"``: :func:`~hopopt.planning.refine.refine_ipopt` as ``plan_path(method="ea+refine")``
    calls it (the search body's field, the end points fixed, ``max_hop`` a hair inside the EA's, the EA's launch
    velocities as the seed, ``polish=False``), but with every check of the returned path repeated on the exact
    field (``verify="exact"``, as benchmarks/refine_campaign.py does; plan_path leaves that to its final stage).
    The cone bound is the refiners' default in both cases (the EA here searches without plan_path's cone margin).
    """
    from hopopt.planning.refine import refine_keywords

    mask = np.zeros(len(b["nodes"]), bool)
    mask[[0, -1]] = True
    opts = dict(v0=b["v0"], waypoint_mask=mask, max_hop=args.delta * (1 - 1e-5), polish=False)
    for item in args.refine_set:
        key, _, value = item.partition("=")
        opts[key] = ast.literal_eval(value)
    t0 = time.perf_counter()
    if args.refiner == "ipopt":
        from hopopt.planning.refine import refine_ipopt

        rr = refine_ipopt(body, b["nodes"], b["tofs"], **refine_keywords({}, "ipopt", defaults={"verify": "exact",
                                                                                                 **opts}))
    else:
        from hopopt.planning.scp import refine_scp

        rr = refine_scp(body, b["nodes"], b["tofs"], **refine_keywords({}, "scp", defaults=opts))
    wall = time.perf_counter() - t0
    dv = float(rr.total_dv) if np.isfinite(rr.total_dv) else np.inf
    worst = max((abs(float(x.amount)) for x in rr.violations), default=0.0)
    # Ipopt: the lowest Delta-v of its chart passes (nodes on the local surface fits, off the mesh by up to the
    # pass's residual) against the final on-mesh passes: how much of a refined cost the last passes add
    chart = [p["dv"] for p in rr.stats.get("passes", []) if p.get("stage") == "chart" and "dv" in p]
    return dict(refiner=args.refiner, dv=dv, success=bool(rr.success), message=rr.message, hops=len(rr.tofs),
                chart_dv=min(chart) if chart else np.nan,
                wall=wall, nodes=np.asarray(rr.nodes), tofs=np.asarray(rr.tofs), iterations=rr.iterations,
                iterate_dv=rr.stats.get("refined_dv"), worst_violation=worst)


def refine_table(body, res, seeds, args) -> list[str]:
    """Refine (or, from ``--load``, reuse) each run's best; the table lines. Sets ``res[v, sd]["refined"]``."""
    head = (f"{'variant':>22} {'seed':>4} {'EA best':>8} {'refined':>8} {'success':>7} {'excess':>7} "
            f"{'hops':>9} {'wall[s]':>7}")
    out = [f"{args.refiner} refinement of each run's best ({args.refine_starts} start(s), {body.name}, "
           f"{body.gravity.name} field"
           f"{', ' + ' '.join(args.refine_set) if args.refine_set else ''}"
           f"{', checks repeated on the exact field' if args.refiner == 'ipopt' else ''}); excess over the best "
           "refined run of the variant", head, "-" * len(head)]
    for v in args.variants:
        for sd in tqdm(seeds, desc=f"{args.refiner} {v}", leave=False):
            b = res[v, sd]
            rec = b.get("refined")
            if (rec is None or rec.get("refiner") != args.refiner or rec.get("n_starts", 1) != args.refine_starts
                    or args.refine_again):
                b["refined"] = refine_run(body, b, args)
        dv = np.array([res[v, sd]["refined"]["dv"] for sd in seeds])
        best = dv.min()
        for sd, x in zip(seeds, dv, strict=True):
            r = res[v, sd]["refined"]
            r["excess"] = float(x / best - 1)
            out.append(f"{v:>22} {sd:4d} {res[v, sd]['hb'][-1]:8.4f} {x:8.4f} {str(r['success']):>7} "
                       f"{100 * r['excess']:6.2f}% {res[v, sd]['n_hops']:>4d}->{r['hops']:<4d} {r['wall']:7.1f}")
            for st in r.get("starts", []):
                out.append(f"{'':>27}start {st['label']:<16} seed {st['seed_dv']:.4f} -> {st['dv']:.4f} "
                           f"{'ok' if st['success'] else 'FAILED'} {st['wall']:6.1f} s (chart passes' best "
                           f"{st.get('chart_dv', np.nan):.4f}), short hop "
                           f"{st['short_hop']}{'  <- kept' if st['chosen'] else ''}"
                           + ("" if st["success"] else f"  ({st['message'][:90]})"))
            if not r["success"] and "starts" not in r:
                it = r.get("iterate_dv")
                out.append(f"{'':>27}{r['message'][:150]}")
                if it is not None:
                    out.append(f"{'':>27}(rejected iterate: {it:.4f} m/s, worst violation "
                               f"{r.get('worst_violation', np.nan):.3g})")
    if len(seeds) > 1:
        out += _agreement(res, seeds, args)
    return out


def _agreement(res, seeds, args) -> list[str]:
    """Why refined runs differ: where each kept path has its short hop, and the largest node distance [m]
    between the kept paths of two runs with the same hop count (a row per run)."""
    out = []
    for v in args.variants:
        rs = [res[v, sd]["refined"] for sd in seeds]
        out.append(f"{v}: kept paths, short hop (index:chord m), max node distance [m] to the other runs' kept paths")
        out.append(f"{'seed':>8} {'short':>9} " + " ".join(f"{sd:>6d}" for sd in seeds))
        for sd, a in zip(seeds, rs, strict=True):
            dist = [np.linalg.norm(a["nodes"] - b["nodes"], axis=1).max() if a["nodes"].shape == b["nodes"].shape
                    else np.nan for b in rs]
            out.append(f"{sd:>8d} {_short_hop(a['nodes']):>9} " + " ".join(f"{x:6.1f}" for x in dist))
        walls = [r["wall"] for r in rs]
        out.append(f"refinement wall time per run: mean {np.mean(walls):.1f} s, max {np.max(walls):.1f} s "
                   f"(load now {os.getloadavg()[0]:.1f})")
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--body", default="fast", choices=["fast", "4k", "1k", "itokawa_like"],
                    help="search body: the full Gaskell model's fast field (plan_path's default), a decimation, "
                         "or the generated itokawa_like")
    ap.add_argument("--variants", nargs="+", default=["paper", "pack+adapt", "pack+adapt+packinject"],
                    choices=list(STUDY))
    ap.add_argument("--seeds", type=int, default=4)
    ap.add_argument("--first-seed", type=int, default=0)
    ap.add_argument("--generations", type=int, default=30)
    ap.add_argument("--population", type=int, default=10)
    ap.add_argument("--delta", type=float, default=50.0, help="hop range [m]")
    ap.add_argument("--delta-min", type=float, default=25.0, help="RRT samples: Delta ~ U(delta_min, delta)")
    ap.add_argument("--claim", default="pack+adapt+packinject", help="variant whose target decides the exit status")
    ap.add_argument("--target-std", type=float, default=0.005, help="std of the best over seeds [m/s]")
    ap.add_argument("--require-std", action=argparse.BooleanOptionalAction, default=True,
                    help="the std target decides the exit status too (--no-require-std: reported only)")
    ap.add_argument("--min-gain", type=float, default=0.05,
                    help="claimed relative drop of the mean best cost against the paper variant")
    ap.add_argument("--target-gen", type=int, default=None, help="generation (default: generations)")
    ap.add_argument("--refine", action="store_true", help="refine each run's best and report the spread")
    ap.add_argument("--refiner", default="scp", choices=["scp", "ipopt"],
                    help="scp: refine_scp on the search body (ea+scp); ipopt: refine_ipopt as ea+refine does, with "
                         "the checks repeated on the exact field")
    ap.add_argument("--refine-set", nargs="+", default=[], metavar="KEY=VALUE",
                    help="refiner settings over the defaults, flat by field name of RefineOptions / IpoptOptions / "
                         "SCPOptions (e.g. hessian=\"'limited-memory'\" max_cone_deg=44.75); values are Python "
                         "literals")
    ap.add_argument("--refine-again", action="store_true",
                    help="with --load: refine again even when the file holds this refiner's result")
    ap.add_argument("--refine-starts", type=int, default=1,
                    help="seeds refined per run, the cheapest accepted kept (plan_path's EAOptions.refine_starts): "
                         "1 the EA best; 2 + its corridor re-cut with the short hop at the other end; 3 + at the "
                         "same end")
    ap.add_argument("--refine-spread", type=float, default=0.01, help="largest refined excess over the best")
    ap.add_argument("--log", default=None, help="also write the table to this file")
    ap.add_argument("--save", default=None, help="write the per-run histories to this .npz")
    ap.add_argument("--load", nargs="+", default=None,
                    help="no EA runs: print the table of runs saved by --save (e.g. seed ranges run in parallel); "
                         "with --refine, runs without a saved refinement of --refiner's kind are refined")
    args = ap.parse_args(argv)
    warnings.simplefilter("ignore")
    try:
        body = load(args.body)
    except FileNotFoundError as exc:
        print(f"shape model absent ({exc}); set HOPOPT_DATA", file=sys.stderr)
        return 2
    tg = args.generations if args.target_gen is None else args.target_gen
    load0 = os.getloadavg()
    if args.load:
        res, seeds = {}, set()
        for fn in args.load:
            z = np.load(fn, allow_pickle=True)
            for key, rec in z["runs"].item().items():
                res[key] = rec
                seeds.add(key[1])
        seeds = sorted(seeds)
        args.variants = [v for v in args.variants if all((v, sd) in res for sd in seeds)]
        args.generations = min(len(res[k]["hb"]) for k in res) - 1
        tg = args.generations if args.target_gen is None else min(args.target_gen, args.generations)
    else:
        seeds = list(range(args.first_seed, args.first_seed + args.seeds))
        res = {}
        bar = tqdm(total=len(args.variants) * len(seeds), desc="EA runs", unit="run")
        for v in args.variants:
            for sd in seeds:
                r, solves, wall, surv = run(body, v, sd, args)
                best = r.best
                res[v, sd] = dict(hb=r.history_best, hm=r.history_mean, step=r.history_step, solves=solves,
                                  wall=wall, surv=surv, n_hops=best.n_hops if best is not None else -1,
                                  nodes=None if best is None else best.nodes, tofs=None if best is None else best.tofs,
                                  v0=None if best is None else np.array([e.v0 for e in best.edges]))
                bar.set_postfix(variant=v, seed=sd, best=f"{r.history_best[-1]:.4f}")
                bar.update()
                if args.save:
                    np.savez(args.save, runs=np.array(res, dtype=object))
        bar.close()
    lines = [f"# EA convergence on {body.name} ({len(body.mesh.faces)} facets, {body.gravity.name} field): "
             f"N = {args.population}, {args.generations} generations, seeds {seeds}, Delta ~ U({args.delta_min:g}, "
             f"{args.delta:g}) m; load {load0[0]:.1f} -> {os.getloadavg()[0]:.1f}",
             "best cost J [m/s]: mean +- std over the seeds", ""]
    head = f"{'gen':>4} " + " ".join(f"{v:>24}" for v in args.variants)
    lines.append(head)
    B = {v: np.array([res[v, sd]["hb"][:args.generations + 1] for sd in seeds]) for v in args.variants}
    for k in range(args.generations + 1):
        if k <= 10 or k % 5 == 0 or k == args.generations:
            lines.append(f"{k:4d} " + " ".join(f"{B[v][:, k].mean():13.4f} +- {B[v][:, k].std():7.4f}"
                                              for v in args.variants))
    lines.append("")
    ok = True
    for v in args.variants:
        sd_g = B[v].std(axis=0)
        below = np.nonzero(sd_g > args.target_std)[0]
        first = 0 if len(below) == 0 else int(below[-1]) + 1
        first_s = f"{first}" if first <= args.generations else "never"
        solves = [res[v, sd]["solves"] for sd in seeds]
        wall = [res[v, sd]["wall"] for sd in seeds]
        hops = [res[v, sd]["n_hops"] for sd in seeds]
        surv = [res[v, sd]["surv"] for sd in seeds]
        lines.append(f"{v:>20}: std <= {args.target_std:g} m/s from generation {first_s}; final best "
                     f"{B[v][:, -1].min():.4f}..{B[v][:, -1].max():.4f} m/s; hops {hops}; hop solves/run "
                     f"{np.mean(solves):.0f}; wall/run {np.mean(wall):.0f} s; injected survivors {surv}")
        lines.append(f"{'':>20}  per seed: " + " ".join(f"{x:.4f}" for x in B[v][:, -1]))
        if v == args.claim:
            met = bool(sd_g[tg] <= args.target_std)
            ok &= met or not args.require_std
            lines.append(f"{'':>20}  paper's claim std(best) <= {args.target_std:g} m/s at generation {tg}: "
                         f"{sd_g[tg]:.4g} -> {'MET' if met else 'NOT MET'}"
                         f"{'' if args.require_std else ' (not required: --require-std)'}")
    fewest = min(res[v, sd]["n_hops"] for v in args.variants for sd in seeds)
    if args.claim in args.variants:
        hops = [res[args.claim, sd]["n_hops"] for sd in seeds]
        met = all(h == fewest for h in hops)
        ok &= met
        lines.append(f"CLAIM {args.claim}: every run ends at the fewest hops of the study ({fewest}): {hops} -> "
                     f"{'MET' if met else 'NOT MET'}")
        if "paper" in args.variants and args.claim != "paper":
            gain = 1 - B[args.claim][:, tg].mean() / B["paper"][:, tg].mean()
            met = bool(gain >= args.min_gain)
            ok &= met
            lines.append(f"CLAIM {args.claim}: mean best at generation {tg} {100 * gain:.1f} % below the paper "
                         f"variant's (claimed >= {100 * args.min_gain:g} %) -> {'MET' if met else 'NOT MET'}")
    if args.refine:
        lines.append("")
        lines += refine_table(body, res, seeds, args)
        if args.claim in args.variants:
            exc = [res[args.claim, sd]["refined"]["excess"] for sd in seeds]
            n_ok = sum(res[args.claim, sd]["refined"]["success"] for sd in seeds)
            met = bool(max(exc) <= args.refine_spread) and n_ok == len(seeds)
            ok &= met
            lines.append(f"CLAIM {args.claim}: every run refined ({args.refiner}: {n_ok}/{len(seeds)} succeeded) and "
                         f"within {100 * args.refine_spread:g} % of the best refined (worst {100 * max(exc):.2f} %) "
                         f"-> {'MET' if met else 'NOT MET'}")
        if args.save:
            np.savez(args.save, runs=np.array(res, dtype=object))
    text = "\n".join(lines)
    print(text)
    if args.log:
        os.makedirs(os.path.dirname(os.path.abspath(args.log)), exist_ok=True)
        with open(args.log, "w") as f:
            f.write(text + "\n")
    return 0 if ok else 1


if __name__ == "__main__":
    raise SystemExit(main())
