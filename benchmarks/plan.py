"""Benchmark of the multi-hop planner on the paper's Figure 6 and Figure 7 scenarios, methods side by side.

Per scenario and method (default ``ea``, ``ea+scp`` and ``ea+refine``, same seed, one run): wall time
per stage (RRT, EA, refinement, final solve + exact verification), NLP iterations of the refinement,
gravity evaluations, hop solves and the total Delta-v. The machine's load average is printed with
the table because the absolute numbers scale with it; compare ratios measured in the same run. The
search runs on the planning model's own fast field (``plan_path``'s default; ``--search 4k``: the 4k
Gaskell decimation), the final hops on the full 49k-facet model (exact field).

Targets (issue 13): Figure 6 ``ea+refine`` <= 60 s end to end and <= 1.5 x ``ea+scp`` in the same
run, with a total Delta-v <= SCP's (0.5 %); every scenario's ``ea+refine`` returns its refined path (not the EA
fallback) at most 0.5 % above SCP's. Each scenario's line ends "targets MET" or "targets MISSED: ...", and the
exit status is 1 when a target is missed or a plan fails.

Usage::

    OPENBLAS_NUM_THREADS=1 python benchmarks/plan.py                      # Fig 6 + Fig 7 right, 3 methods
    python benchmarks/plan.py --scenarios fig6 --methods ea+scp ea+refine
    python benchmarks/plan.py --search 4k                                 # search on the 4k decimation
    python benchmarks/plan.py --fast                                      # 4k model, search on its fast field
"""

from __future__ import annotations

import argparse
import os
import sys
import time
import warnings

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402

import hopopt  # noqa: E402
from hopopt import bodies  # noqa: E402

SCENARIOS = {
    "fig6": dict(start=[-144.0, 53.21, 84.67], goal=[222.5, -49.89, 49.26], waypoints=()),
    "fig7-left": dict(start=[-144.0, 53.21, 84.67], goal=[222.5, -49.89, 49.26], waypoints=()),
    "fig7-right": dict(start=[-239.4, 88.88, 17.58], goal=[281.4, -10.15, 15.31],
                       waypoints=([-64.27, -122.3, 40.22], [135.9, -40.59, 107.9])),
}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenarios", nargs="+", default=["fig6", "fig7-right"], choices=list(SCENARIOS))
    ap.add_argument("--methods", nargs="+", default=["ea", "ea+scp", "ea+refine"],
                    choices=["rrt", "ea", "ea+refine", "ea+scp"])
    ap.add_argument("--population", type=int, default=3)
    ap.add_argument("--generations", type=int, default=2)
    ap.add_argument("--inject", type=int, default=1)
    ap.add_argument("--delta", type=float, default=50.0)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--workers", type=int, default=0)
    ap.add_argument("--fast", action="store_true", help="plan on the 4k model, search on its fast field")
    ap.add_argument("--search", choices=["4k", "fast"], default="fast",
                    help="search on the planning model's own fast field (default) or on the 4k decimation")
    args = ap.parse_args(argv)
    try:
        body = bodies.itokawa(resolution="4k" if args.fast else "full")
        search = body.fast if (args.fast or args.search == "fast") else bodies.itokawa(resolution="4k")
    except FileNotFoundError as exc:
        print(f"Gaskell Itokawa model absent ({exc}); nothing to benchmark", file=sys.stderr)
        return 1
    ex = None
    if args.workers:
        from concurrent.futures import ProcessPoolExecutor
        ex = ProcessPoolExecutor(args.workers)
    load0 = os.getloadavg()
    rows = []
    for name in args.scenarios:
        sc = SCENARIOS[name]
        for method in args.methods:
            t0 = time.perf_counter()
            with warnings.catch_warnings(record=True) as rec:
                warnings.simplefilter("always")
                p = hopopt.plan_path(body, sc["start"], sc["goal"], waypoints=sc["waypoints"], max_hop=args.delta,
                                     method=method, seed=args.seed, search={"body": search, "executor": ex},
                                     ea={"population": args.population, "generations": args.generations,
                                         "inject": args.inject})
            wall = time.perf_counter() - t0
            rows.append((name, method, p, wall, len(rec)))
            print(f"{name} {method}: {p.message}", flush=True)
    if ex is not None:
        ex.shutdown()
    load1 = os.getloadavg()
    print()
    print(f"body {body.name} ({len(body.mesh.faces)} facets), search {search.name} "
          f"({len(search.mesh.faces)} facets, {search.gravity.name} field); N={args.population}, "
          f"G={args.generations}, inject={args.inject}, Delta={args.delta:g} m, seed={args.seed}, "
          f"workers={args.workers}")
    print(f"load average before {load0[0]:.1f} / after {load1[0]:.1f} (1 min) on {os.cpu_count()} cores")
    hdr = (f"{'scenario':11s} {'method':9s} {'ok':3s} {'hops':>4s} {'sum|v0|':>8s} {'search':>8s} {'refined':>8s} "
           f"{'RRT[s]':>7s} {'EA[s]':>6s} {'refine[s]':>9s} {'verify[s]':>9s} {'total[s]':>8s} {'NLP it':>6s} "
           f"{'ref.grav':>9s} {'solves':>6s} {'grav.evals':>10s} {'max miss[m]':>11s} {'fallback':>8s}")
    print(hdr)
    print("-" * len(hdr))
    for name, method, p, wall, _ in rows:
        T = p.timings
        miss = float(np.max(p.margins["verify_miss"])) if p.hops else float("nan")
        ref = f"{p.refined_dv:.5f}" if p.refined_dv is not None else "-"
        rr = p.stage_results.get("refine")
        it = f"{rr.iterations:d}" if rr is not None else "-"
        rg = f"{rr.stats['gravity_evaluations']:d}" if rr is not None and "gravity_evaluations" in rr.stats else "-"
        fb = "-" if rr is None else ("yes" if p.stage_results.get("refine_rejected") or p.refined_dv is None
                                     else "no")
        print(f"{name:11s} {method:9s} {'yes' if p.success else 'NO':3s} {p.n_hops:4d} {p.total_dv:8.5f} "
              f"{p.search_dv:8.5f} {ref:>8s} {T['rrt']:7.1f} {T['ea']:6.1f} {T['refine']:9.1f} {T['verify']:9.1f} "
              f"{wall:8.1f} {it:>6s} {rg:>9s} {p.hops_solved:6d} {p.gravity_evaluations:10d} {miss:11.2e} {fb:>8s}")
    ok = all(r[2].success for r in rows)
    by = {(r[0], r[1]): r for r in rows}
    missed = []
    for name in args.scenarios:
        ref, scp = by.get((name, "ea+refine")), by.get((name, "ea+scp"))
        if ref is None:
            continue
        # issue 13's targets: Figure 6 ea+refine <= 60 s and <= 1.5x ea+scp's time; every scenario refined (not
        # the EA fallback) with Delta-v <= 1.005x SCP's; Figure 7's time ratio is reported, not a target
        checks = [("refined, not the EA fallback", ref[2].refined_dv is not None
                   and not ref[2].stage_results.get("refine_rejected"))]
        line = f"\n{name}: ea+refine {ref[3]:.1f} s end to end"
        if name == "fig6":
            line += f" (target 60 s: ratio {ref[3] / 60:.2f})"
            checks.append(("<= 60 s", ref[3] <= 60.0))
        if scp is not None:
            tr, dr = ref[3] / scp[3], ref[2].total_dv / scp[2].total_dv
            line += (f"; ea+scp {scp[3]:.1f} s: time ratio {tr:.2f}{' (target <= 1.5)' if name == 'fig6' else ''}; "
                     f"Delta-v ratio {dr:.4f} (target <= 1.005)")
            checks.append(("Delta-v <= 1.005 x ea+scp", dr <= 1.005))
            if name == "fig6":
                checks.append(("time <= 1.5 x ea+scp", tr <= 1.5))
        bad = [c for c, good in checks if not good]
        missed += [f"{name}: {c}" for c in bad]
        print(line + ("; targets MET" if not bad else f"; targets MISSED: {', '.join(bad)}"))
    if missed:
        print(f"\nMISSED: {'; '.join(missed)}")
    return 0 if ok and not missed else 1


if __name__ == "__main__":
    raise SystemExit(main())
