"""Reachability campaign scaling: 1 vs 2 workers, local process pool and Dask.

From the paper's Figure 2 start site over the 4k Itokawa model: the minimum
admissible launch speed to ``--targets`` random surface points within
``--range`` metres, over ``--tofs`` flight times. Each executor runs the same
campaign (same seed); the results are checked to be bit-for-bit identical.

    python benchmarks/campaigns.py [--targets 100] [--tofs 3] [--range 150] [--gravity fast] [--no-dask]

``task CPU`` is the CPU time of the task threads (``time.thread_time``) summed
over the tasks. Wall times include the pool's worker start-up and per-worker body rebuild
(they are part of a campaign's cost); the Dask cluster is started before the
timer (its start-up is printed separately). The machine is shared: the load
average is printed before and after.
"""

from __future__ import annotations

import argparse
import multiprocessing
import os
import time
from concurrent.futures import ProcessPoolExecutor

import numpy as np

from hopopt import bodies
from hopopt.campaigns import ReachabilityResult, reachability

SITE = np.array([-183.3, 45.81, 70.15])  # the paper's Figure 2 start [m]


def load() -> str:
    return "/".join(f"{x:.2f}" for x in os.getloadavg())


def run_local(body, n_workers, kw):
    ex = ProcessPoolExecutor(n_workers, mp_context=multiprocessing.get_context("forkserver"))
    t0 = time.perf_counter()
    try:
        res = reachability(body, SITE, executor=ex, **kw)
    finally:
        ex.shutdown()
    return time.perf_counter() - t0, res


def run_dask(body, n_workers, kw):
    from distributed import Client, LocalCluster

    t0 = time.perf_counter()
    with LocalCluster(n_workers=n_workers, threads_per_worker=1, processes=True, dashboard_address=None) as cl, \
            Client(cl) as client:
        t_start = time.perf_counter() - t0
        t1 = time.perf_counter()
        res = reachability(body, SITE, executor=client.get_executor(), **kw)
        wall = time.perf_counter() - t1
    return wall, res, t_start


def same(a: ReachabilityResult, b: ReachabilityResult) -> bool:
    return all(np.array_equal(getattr(a, k), getattr(b, k), equal_nan=True) for k in ReachabilityResult._ARRAYS) \
        and a.reasons == b.reasons


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--targets", type=int, default=100)
    ap.add_argument("--tofs", type=int, default=3)
    ap.add_argument("--range", type=float, default=150.0)
    ap.add_argument("--gravity", default="fast", choices=["fast", "exact"])
    ap.add_argument("--seed", type=int, default=2)
    ap.add_argument("--no-dask", action="store_true")
    args = ap.parse_args()
    body = bodies.itokawa(resolution="4k").with_gravity(args.gravity)
    tofs = np.linspace(1800.0, 3600.0, args.tofs)
    kw = dict(max_range=args.range, tof_grid=tofs, targets=args.targets, seed=args.seed)
    print(f"reachability from {SITE.tolist()} m on {body!r}")
    print(f"{args.targets} random targets within {args.range:g} m (seed {args.seed}), tofs {tofs.tolist()} s, "
          f"{args.targets * args.tofs} hops; os.cpu_count() = {os.cpu_count()}")
    print(f"load average (1/5/15 min) before: {load()}")
    rows, results = [], []
    for kind in ("local pool", "dask") if not args.no_dask else ("local pool",):
        for n in (1, 2):
            extra = ""
            if kind == "local pool":
                wall, res = run_local(body, n, kw)
            else:
                wall, res, t_start = run_dask(body, n, kw)
                extra = f"cluster start {t_start:.1f} s"
            results.append(res)
            rows.append((kind, n, wall, res, extra))
            print(f"  ... {kind} x{n}: {wall:.1f} s (load {load()})", flush=True)
    print()
    print(f"{'executor':<11} {'workers':>7} {'wall [s]':>9} {'hops/s':>7} {'speed-up':>9} {'task CPU [s]':>12} "
          f"{'CPU/hop [s]':>11} {'CPU/(wall*n)':>12} {'reachable':>10}  notes")
    base = {}
    for kind, n, wall, res, extra in rows:
        base.setdefault(kind, wall)
        print(f"{kind:<11} {n:>7d} {wall:>9.1f} {res.n_hops / wall:>7.2f} {base[kind] / wall:>8.2f}x "
              f"{res.task_cpu_time:>12.1f} {res.task_cpu_time / res.n_hops:>11.3f} "
              f"{res.task_cpu_time / (wall * n):>12.2f} "
              f"{res.n_reachable:>4d}/{len(res.reachable):<5d}  chunksize {res.chunksize}; {extra}")
    print("speed-up: 1-worker wall / this wall, same executor kind. CPU/(wall*n): share of the n cores the "
          "workers actually got (the machine is shared; a low value means other load, not poor scaling).")
    print(f"\nall runs bit-for-bit identical: {all(same(results[0], r) for r in results[1:])}")
    ok = results[0].reachable
    if ok.any():
        print(f"min speed over reachable targets: {np.nanmin(results[0].min_speed):.4f} .. "
              f"{np.nanmax(results[0].min_speed):.4f} m/s")
    print(f"load average (1/5/15 min) after: {load()}")


if __name__ == "__main__":
    main()
