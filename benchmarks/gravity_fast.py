"""Fast (Barnes-Hut) vs exact polyhedral gravity: time per evaluation and error statistics.

Usage::

    OPENBLAS_NUM_THREADS=1 python benchmarks/gravity_fast.py [--models full,4k] [--n 2000] [--seed 0]
        [--theta 0.55 --order 3 --leaf-size 8 --eps 5e-3]

Timings are the median of interleaved blocks (exact and fast alternate, so machine load hits
both alike). The exact field is timed in its default configuration (all cores) and with one
thread; the speed-up is quoted against the faster of the two. Errors are relative to the exact
field on ``--n`` area-weighted shell points 0-100 m above the surface, and on points 1.3-30
radii away.
"""

from __future__ import annotations

import argparse
import os
import time

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402
from tqdm import tqdm  # noqa: E402

from hopopt import bodies  # noqa: E402
from hopopt.gravity import compare  # noqa: E402
from hopopt.gravity.fast import (  # noqa: E402
    DEFAULT_EPS,
    DEFAULT_LEAF_SIZE,
    DEFAULT_ORDER,
    DEFAULT_THETA,
    FastGravity,
)
from hopopt.gravity.polyhedral import PolyhedralGravity  # noqa: E402


def shell_points(body, n, seed, h_max=100.0):
    rng = np.random.default_rng(seed)
    p, f = body.sample_surface(n, seed=seed)
    return p + body.mesh.face_normals[f] * rng.uniform(0.0, h_max, n)[:, None]


def far_points(body, n, seed):
    rng = np.random.default_rng(seed + 1)
    d = rng.normal(size=(n, 3))
    d /= np.linalg.norm(d, axis=1)[:, None]
    return d * rng.uniform(1.3, 30.0, n)[:, None] * body.radius


def per_call(fn, args, reps, clock):
    """Seconds per call of fn(a) over reps calls cycling through args."""
    t = clock()
    for i in range(reps):
        fn(args[i % len(args)])
    return (clock() - t) / reps


def _call(model, tensor):
    return lambda p: model.evaluate(p, tensor)


def interleaved(fns: dict, args, reps: dict, blocks: int, clock=time.perf_counter):
    """Median over blocks of the time per call of each fn, blocks alternating between fns."""
    out = {k: [] for k in fns}
    for _ in range(blocks):
        for k, fn in fns.items():
            out[k].append(per_call(fn, args, reps[k], clock))
    return {k: float(np.median(v)) for k, v in out.items()}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--models", default="full,4k")
    ap.add_argument("--n", type=int, default=2000, help="shell points for the error statistics")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--theta", type=float, default=DEFAULT_THETA)
    ap.add_argument("--order", type=int, default=DEFAULT_ORDER)
    ap.add_argument("--leaf-size", type=int, default=DEFAULT_LEAF_SIZE)
    ap.add_argument("--eps", type=float, default=DEFAULT_EPS)
    ap.add_argument("--blocks", type=int, default=5, help="interleaved timing blocks")
    ap.add_argument("--hops", type=int, default=4, help="solve_hop problems (full model only; 0 to skip)")
    a = ap.parse_args(argv)

    speed_rows, err_rows = [], []
    for res in a.models.split(","):
        body = bodies.itokawa(resolution=res)
        nf = len(body.mesh.faces)
        t0 = time.perf_counter()
        fast = FastGravity(body, theta=a.theta, order=a.order, leaf_size=a.leaf_size, eps=a.eps)
        build = time.perf_counter() - t0
        exact = body.gravity
        exact1 = PolyhedralGravity(body.mesh.vertices, body.mesh.faces, body.density, threads=1)

        # ---------------- errors
        pts = shell_points(body, a.n, a.seed)
        ref_t = time.perf_counter()
        ref = []
        for chunk in tqdm(np.array_split(pts, max(1, a.n // 100)), desc=f"exact reference ({res})", leave=False):
            ref.append(exact.evaluate(np.ascontiguousarray(chunk), True))
        ref_t = time.perf_counter() - ref_t
        c = compare(fast, _Stack(ref), pts, tensor=True)
        cf = compare(fast, exact, far_points(body, 300, a.seed), tensor=True)
        err_rows.append((res, nf, "shell 0-100 m", c))
        err_rows.append((res, nf, "far 1.3-30 R", cf))

        # ---------------- speed
        singles = [np.ascontiguousarray(p[None]) for p in pts[:200]]
        batch = [np.ascontiguousarray(pts[:1000])]
        fast.evaluate(singles[0], True)
        n_ex = max(3, int(2e5 / nf))  # about 0.2-0.5 s per block for the exact field
        for label, args, tensor, per in (("single U+g", singles, False, 1), ("single U+g+T", singles, True, 1),
                                         ("batch 1000 U+g+T", batch, True, 1000)):
            reps = {"exact": n_ex if per == 1 else 1, "exact1": n_ex if per == 1 else 1,
                    "fast": 2000 if per == 1 else 20}
            t = interleaved({"exact": _call(exact, tensor),
                             "exact1": _call(exact1, tensor),
                             "fast": _call(fast, tensor)}, args, reps, a.blocks)
            te = min(t["exact"], t["exact1"])
            cpu = None
            if per == 1:  # both single-threaded here: CPU time of this thread is robust to machine load
                c = interleaved({"exact1": _call(exact1, tensor),
                                 "fast": _call(fast, tensor)}, args, reps, a.blocks,
                                clock=time.thread_time)
                cpu = (c["exact1"], c["fast"])
            speed_rows.append((res, nf, label, t["exact"] / per, t["exact1"] / per, t["fast"] / per, te / t["fast"],
                               cpu))
        speed_rows.append((res, nf, f"(build {build:.2f} s, {fast.n_nodes} nodes; exact reference "
                           f"{a.n} pts {ref_t:.1f} s)", None, None, None, None, None))

    hop_rows = hop_benchmark(a) if a.hops and "full" in a.models.split(",") else []

    print(f"\nfast gravity: theta={a.theta} order={a.order} leaf_size={a.leaf_size} eps={a.eps} "
          f"seed={a.seed} cores={os.cpu_count()}")
    print("\nErrors vs exact (relative; T: Frobenius)")
    print(f"{'model':>6} {'facets':>7} {'points':>14} {'n':>5} | {'g median':>9} {'g p99':>9} {'g max':>9} | "
          f"{'U median':>9} {'U max':>9} | {'T median':>9} {'T max':>9}")
    for res, nf, kind, c in err_rows:
        print(f"{res:>6} {nf:>7} {kind:>14} {c.n:>5} | {c.acc_rel_median:9.2e} {c.acc_rel_p99:9.2e} "
              f"{c.acc_rel_max:9.2e} | {c.pot_rel_median:9.2e} {c.pot_rel_max:9.2e} | "
              f"{c.tensor_rel_median:9.2e} {c.tensor_rel_max:9.2e}")
    print("\nTime per point evaluation [us]. Wall: exact with default threads / 1 thread, fast; speed-up vs the")
    print("faster exact. CPU: thread CPU time of single-point calls (exact 1 thread vs fast), robust to load.")
    print(f"{'model':>6} {'facets':>7} {'case':>18} | {'exact':>9} {'exact 1t':>9} {'fast':>8} | {'speed-up':>8} |"
          f" {'CPU exact':>9} {'CPU fast':>8} {'speed-up':>8}")
    for res, nf, label, te, te1, tf, sp, cpu in speed_rows:
        if te is None:
            print(f"{res:>6} {nf:>7} {label}")
            continue
        tail = f" {cpu[0] * 1e6:9.1f} {cpu[1] * 1e6:8.2f} {cpu[0] / cpu[1]:7.1f}x" if cpu else ""
        print(f"{res:>6} {nf:>7} {label:>18} | {te * 1e6:9.1f} {te1 * 1e6:9.1f} {tf * 1e6:8.2f} | {sp:7.1f}x |"
              + tail)
    if hop_rows:
        print(f"\nTrajectories on the full model ({a.hops} arcs of 30 min from 1 cm up, DOP853 rtol 1e-10; "
              f"{a.hops} hops of 1 h by solve_hop). CPU time [s] of this thread.")
        print(f"{'field':>20} | {'arc CPU':>8} {'nfev':>6} {'end vs exact [m]':>16} | {'hop CPU':>8} {'ok':>3} "
              f"{'Newton it':>9} {'miss on exact [m]':>17}")
        ex = hop_rows[0][1]
        for k, r in hop_rows:
            hop = (f"{r['hop_cpu']:8.2f} {r['ok']:>3} {r['it']:>9} {r['hop_miss']:17.2e}" if k != "fast blend=0"
                   else f"{'-':>8} {'-':>3} {'-':>9} {'-':>17}")
            print(f"{k:>20} | {r['arc_cpu']:8.2f} {r['nfev']:>6} {r['miss']:16.2e} | {hop}   "
                  f"(arcs {ex['arc_cpu'] / r['arc_cpu']:.1f}x" + (f", hops {ex['hop_cpu'] / r['hop_cpu']:.1f}x)"
                                                             if r["hop_cpu"] else ")"))


def hop_benchmark(a):
    """30 min arcs (propagate) and 1 h hops (solve_hop, Newton with STM) on the full model: CPU time and steps."""
    from hopopt.dynamics import propagate
    from hopopt.hop import solve_hop

    body = bodies.itokawa(resolution="full")
    kw = dict(theta=a.theta, order=a.order, leaf_size=a.leaf_size, eps=a.eps)
    fields = {"exact": body, "fast": body.with_gravity("fast", **kw),
              "fast on_inside=fast": body.with_gravity("fast", on_inside="fast", **kw),
              "fast blend=0": body.with_gravity("fast", blend=0.0, **kw)}
    p, f = body.sample_surface(4 * a.hops, seed=a.seed + 21)
    n = body.mesh.face_normals[f]
    rows = {k: {"arc_cpu": 0.0, "nfev": 0, "miss": 0.0, "hop_cpu": 0.0, "it": 0, "ok": 0, "hop_miss": 0.0}
            for k in fields}
    ref_end = []
    for i in tqdm(range(a.hops), desc="arcs", leave=False):
        r0, v0 = p[i] + n[i] * 0.01, n[i] * 0.05 + np.cross([0.0, 0.0, 1.0], n[i]) * 0.02
        for k, b in fields.items():
            t = time.thread_time()
            tr = propagate(b, r0, v0, 1800.0)
            rows[k]["arc_cpu"] += time.thread_time() - t
            rows[k]["nfev"] += tr.nfev
            if k == "exact":
                ref_end.append(tr.states[-1, :3])
            rows[k]["miss"] = max(rows[k]["miss"], float(np.linalg.norm(tr.states[-1, :3] - ref_end[-1])))
    pairs = [(2 * a.hops + 2 * i, 2 * a.hops + 2 * i + 1) for i in range(a.hops)]
    for i, j in tqdm(pairs, desc="hops", leave=False):
        for k, b in fields.items():
            if k == "fast blend=0":
                continue
            t = time.thread_time()
            h = solve_hop(b, p[i], p[j], 3600.0, on_failure="return")
            rows[k]["hop_cpu"] += time.thread_time() - t
            rows[k]["it"] += h.iterations
            rows[k]["ok"] += bool(h.success)
            if h.success:
                # the fast solution's launch velocity flown on the exact field
                tr = propagate(body, p[i], h.v0, 3600.0)
                rows[k]["hop_miss"] = max(rows[k]["hop_miss"], float(np.linalg.norm(tr.states[-1, :3] - p[j])))
    return [(k, r) for k, r in rows.items()]


class _Stack:
    """A reference 'model' replaying precomputed chunks (so compare() needs no second exact run)."""

    name = "exact (precomputed)"

    def __init__(self, evs):
        self.U = np.concatenate([e.potential for e in evs])
        self.g = np.concatenate([e.acceleration for e in evs])
        self.T = np.concatenate([e.gradient for e in evs])

    @property
    def gravity(self):
        from hopopt.gravity.model import GravityEval, GravityModel

        outer = self

        class _M(GravityModel):
            name = outer.name

            def _evaluate(self, points, tensor):
                return GravityEval(outer.U, outer.g, outer.T if tensor else None, np.zeros(len(outer.U)))

        return _M()


if __name__ == "__main__":
    main()
