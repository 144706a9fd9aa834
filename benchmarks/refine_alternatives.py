"""Design alternatives of the Ipopt refinement on the Figure 6 EA seed (full Gaskell Itokawa, fast field).

The EA seed is ``plan_path(method="ea")`` (N=3, G=2, inject 1) for each ``--seeds``; every variant
refines that same path with plan_path's options (cone 44.75 deg, max_hop 50 m (1 - 1e-5)) in one run,
so the times are comparable (the load is printed). Variants: SCP (cvxpy/Clarabel), Ipopt with the
STM shooting callback and the Gauss-Newton Hessian (default), L-BFGS, one interval per hop (no
clearance points), one chart pass, rtol 1e-7.

Usage::

    OPENBLAS_NUM_THREADS=1 python benchmarks/refine_alternatives.py --seeds 1
    python benchmarks/refine_alternatives.py --seeds 1 2 --variants default lbfgs scp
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
from hopopt.planning.refine import refine_ipopt, refine_keywords  # noqa: E402
from hopopt.planning.scp import refine_scp  # noqa: E402

VARIANTS = {
    "default": {},
    "lbfgs": {"hessian": "limited-memory"},
    "m1": {"n_intervals": 1},
    "one-pass": {"max_outer": 1},
    "rtol1e-7": {"rtol": 1e-7},
    "scp": None,
}
START, GOAL = [-144.0, 53.21, 84.67], [222.5, -49.89, 49.26]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, nargs="+", default=[1])
    ap.add_argument("--variants", nargs="+", default=list(VARIANTS), choices=list(VARIANTS))
    args = ap.parse_args(argv)
    try:
        body = bodies.itokawa()
    except FileNotFoundError as exc:
        print(f"Gaskell Itokawa model absent ({exc})", file=sys.stderr)
        return 1
    fast = body.fast
    rows = []
    load0 = os.getloadavg()[0]
    for seed in args.seeds:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            p = hopopt.plan_path(body, START, GOAL, max_hop=50.0, method="ea", seed=seed,
                                 ea={"population": 3, "generations": 2, "inject": 1})
        best = p.stage_results["ea"][0].best
        nodes, tofs = np.asarray(best.nodes), np.asarray(best.tofs)
        v0 = np.array([e.v0 for e in best.edges])
        mask = np.zeros(len(nodes), bool)
        mask[[0, -1]] = True
        common = dict(v0=v0, waypoint_mask=mask, max_hop=50.0 * (1 - 1e-5), max_cone_deg=44.75, polish=False)
        for name in args.variants:
            t0 = time.perf_counter()
            if VARIANTS[name] is None:
                r = refine_scp(fast, nodes, tofs, **refine_keywords(common, "scp"))
                it, props, ok = r.iterations, "-", r.stats["status"]
            else:
                r = refine_ipopt(fast, nodes, tofs, **refine_keywords({**common, "verify": None, **VARIANTS[name]}))
                it, props, ok = r.iterations, str(r.stats["propagations"]), ("refined" if r.success else "SEED")
            wall = time.perf_counter() - t0
            rows.append((seed, name, len(tofs), float(np.linalg.norm(v0, axis=1).sum()), r.total_dv, wall, it, props,
                         ok, os.getloadavg()[0]))
            print(f"seed {seed} {name}: {wall:.1f} s, dv {r.total_dv:.5f}: {r.message[:150]}", flush=True)
    print(f"\nFigure 6 EA seeds, full Gaskell Itokawa fast field; load at start {load0:.1f} on {os.cpu_count()} cores")
    hdr = (f"{'seed':>4s} {'variant':9s} {'hops':>4s} {'seed dv':>8s} {'dv':>8s} {'gain':>6s} {'time[s]':>7s} "
           f"{'iter':>5s} {'props':>6s} {'result':22s} {'load':>5s}")
    print(hdr)
    print("-" * len(hdr))
    for s, n, h, sd, dv, w, it, pr, ok, ld in rows:
        print(f"{s:4d} {n:9s} {h:4d} {sd:8.5f} {dv:8.5f} {100 * (1 - dv / sd):5.2f}% {w:7.1f} {it:5d} {pr:>6s} "
              f"{ok[:22]:22s} {ld:5.1f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
