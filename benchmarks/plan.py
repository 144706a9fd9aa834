"""Benchmark of the multi-hop planner on the paper's Figure 6 and Figure 7 scenarios.

Per scenario and stage (RRT, EA, refinement, final solve + exact verification):
wall time, hop solves and gravity evaluations; the machine's load average is
printed with the table because the numbers scale with it. The search runs on
the 4k Gaskell decimation, the final hops on the full 49k-facet model (exact
field, polished from the fast field), as in ``hopopt.plan_path``'s docs.

Usage::

    OPENBLAS_NUM_THREADS=1 python benchmarks/plan.py                      # Fig 6 (ea+scp) and Fig 7 (ea)
    python benchmarks/plan.py --method ea --population 4 --generations 3
    python benchmarks/plan.py --scenarios fig6 --method ea+refine
    python benchmarks/plan.py --fast                                      # 4k model, search on its fast field
    python benchmarks/plan.py --search fast                               # search on the full model's fast field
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
    ap.add_argument("--method", default="ea+scp", choices=["rrt", "ea", "ea+refine", "ea+scp"],
                    help="method of the fig6 scenario (the others use 'ea' unless --all-method)")
    ap.add_argument("--all-method", action="store_true", help="use --method for every scenario")
    ap.add_argument("--population", type=int, default=3)
    ap.add_argument("--generations", type=int, default=2)
    ap.add_argument("--inject", type=int, default=1)
    ap.add_argument("--delta", type=float, default=50.0)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--workers", type=int, default=0)
    ap.add_argument("--fast", action="store_true", help="plan on the 4k model, search on its fast field")
    ap.add_argument("--search", choices=["4k", "fast"], default="4k",
                    help="search on the 4k decimation (default) or on the planning model's own fast field")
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
        method = args.method if (name == "fig6" or args.all_method) else "ea"
        t0 = time.perf_counter()
        with warnings.catch_warnings(record=True) as rec:
            warnings.simplefilter("always")
            p = hopopt.plan_path(body, sc["start"], sc["goal"], waypoints=sc["waypoints"], max_hop=args.delta,
                                 method=method, seed=args.seed, search_body=search, population=args.population,
                                 generations=args.generations, inject=args.inject, executor=ex)
        wall = time.perf_counter() - t0
        final_solves = p.n_hops
        rows.append((name, method, p, wall, final_solves, len(rec)))
        print(f"{name}: {p.message}", flush=True)
    if ex is not None:
        ex.shutdown()
    load1 = os.getloadavg()
    print()
    print(f"body {body.name} ({len(body.mesh.faces)} facets), search {search.name} "
          f"({len(search.mesh.faces)} facets); N={args.population}, G={args.generations}, inject={args.inject}, "
          f"Delta={args.delta:g} m, seed={args.seed}, workers={args.workers}")
    print(f"load average before {load0[0]:.1f} / after {load1[0]:.1f} (1 min) on {os.cpu_count()} cores")
    hdr = (f"{'scenario':11s} {'method':9s} {'ok':3s} {'hops':>4s} {'sum|v0|':>8s} {'search':>8s} {'refined':>8s} "
           f"{'RRT[s]':>7s} {'EA[s]':>7s} {'refine[s]':>9s} {'verify[s]':>9s} {'total[s]':>8s} "
           f"{'solves':>6s} {'grav.evals':>10s} {'max miss[m]':>11s}")
    print(hdr)
    print("-" * len(hdr))
    for name, method, p, wall, _, _ in rows:
        T = p.timings
        miss = float(np.max(p.margins["verify_miss"])) if p.hops else float("nan")
        ref = f"{p.refined_dv:.5f}" if p.refined_dv is not None else "-"
        print(f"{name:11s} {method:9s} {'yes' if p.success else 'NO':3s} {p.n_hops:4d} {p.total_dv:8.5f} "
              f"{p.search_dv:8.5f} {ref:>8s} {T['rrt']:7.1f} {T['ea']:7.1f} {T['refine']:9.1f} {T['verify']:9.1f} "
              f"{wall:8.1f} {p.hops_solved:6d} {p.gravity_evaluations:10d} {miss:11.2e}")
    f6 = [r for r in rows if r[0] == "fig6"]
    if f6:
        w = f6[0][3]
        print(f"\nFigure 6 ({f6[0][1]}) total {w:.1f} s against the 60 s target: ratio {w / 60:.2f}")
    return 0 if all(r[2].success for r in rows) else 1


if __name__ == "__main__":
    raise SystemExit(main())
