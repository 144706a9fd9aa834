"""Exact polyhedral gravity: per-point cost next to polyhedral-gravity, in one run.

Usage::

    OPENBLAS_NUM_THREADS=1 python benchmarks/gravity.py [--models full,4k] [--batch 1000] [--single 30]

Prints, per model, the time per field point [ms] and per facet [ns] of

* ``polyhedral-gravity`` 3.x (``GravityEvaluable``, integrity check disabled:
  its orientation check misfires on metre meshes), serial and parallel; it
  always returns U, g and the tensor;
* hopopt's C kernel (U+g, and U+g+tensor) on 1 thread, on all cores, and
  with the default thread policy ("auto": serial below 1e7 point-facet pairs
  per call), for single points (one ``body.evaluate`` call each, Python
  overhead included) and batches;
* the CasADi Functions of :mod:`hopopt.gravity.symbolic` (callback and
  symbolic; value, and value + Jacobian = tensor), single points.

``ratio`` is the time over polyhedral-gravity's *serial* time for the same
case (single or batch); the targets are <= 0.25 for U+g and <= 0.4 with the
tensor. Cases run round-robin ``--repeat`` times and each keeps its best
round; the machine's load average is printed because other jobs inflate them.
"""

from __future__ import annotations

import argparse
import os
import time

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402
from tqdm import tqdm  # noqa: E402

from hopopt import bodies  # noqa: E402
from hopopt.gravity import symbolic  # noqa: E402


def points(body, n, seed):
    """Mixed field points: half exterior (1-3 radii), half inside the bounding box."""
    rng = np.random.default_rng(seed)
    d = rng.normal(size=(n, 3))
    d /= np.linalg.norm(d, axis=1)[:, None]
    ext = d * body.radius * rng.uniform(1.0, 3.0, (n, 1))
    box = rng.uniform(body.mesh.bounds[0], body.mesh.bounds[1], (n, 3))
    pts = np.where((np.arange(n) % 2 == 0)[:, None], ext, box)
    return np.ascontiguousarray(pts)


def bench_model(res, n_batch, n_single, repeat, casadi_points):
    import polyhedral_gravity as pg

    body = bodies.itokawa(resolution=res)
    nf = len(body.mesh.faces)
    model = body.gravity
    batch = points(body, n_batch, 1)
    single = batch[:n_single]
    poly = pg.Polyhedron((body.mesh.vertices, body.mesh.faces), body.density,
                         integrity_check=pg.PolyhedronIntegrity.DISABLE)
    ev = pg.GravityEvaluable(poly)
    ev(single[0], parallel=False)  # warm up its caches
    body.evaluate(single[0])  # build/load the kernel
    cases = []  # (case, implementation, callable, points per call)

    def add(case, impl, fn, n):
        cases.append((case, impl, fn, n))

    # --- polyhedral-gravity (always U, g and tensor)
    add("single", "polyhedral-gravity serial", lambda: [ev(p, parallel=False) for p in single], n_single)
    add("single", "polyhedral-gravity parallel", lambda: [ev(p, parallel=True) for p in single], n_single)
    add("batch", "polyhedral-gravity serial", lambda: ev(batch, parallel=False), n_batch)
    add("batch", "polyhedral-gravity parallel", lambda: ev(batch, parallel=True), n_batch)

    # --- hopopt C kernel
    ncpu = os.cpu_count() or 1

    def with_threads(threads, fn):
        def run():
            old = model.threads
            model.threads = threads
            try:
                fn()
            finally:
                model.threads = old
        return run

    for threads, label in ((1, "1 thread"), (ncpu, f"{ncpu} threads"), (0, "auto threads")):
        for tensor, what in ((False, "U+g"), (True, "U+g+T")):
            add("single", f"hopopt C {what}, {label}",
                with_threads(threads, lambda tensor=tensor: [body.evaluate(p, tensor) for p in single]), n_single)
            add("batch", f"hopopt C {what}, {label}",
                with_threads(threads, lambda tensor=tensor: body.evaluate(batch, tensor)), n_batch)

    # --- the planning-speed fast field (benchmarks/gravity_fast.py has its error statistics)
    fast = body.fast
    fast.evaluate(single[0])
    for tensor, what in ((False, "U+g"), (True, "U+g+T")):
        add("single", f"hopopt fast field {what}, 1 thread",
            lambda tensor=tensor: [fast.evaluate(p, tensor) for p in single], n_single)
        add("batch", f"hopopt fast field {what}, auto threads", lambda tensor=tensor: fast.evaluate(batch, tensor),
            n_batch)

    # --- CasADi forms (single points; default thread policy)
    import casadi as ca

    cpts = single[:casadi_points]
    for kind in symbolic.KINDS:
        symbolic.release(body)
        t0 = time.perf_counter()
        f = symbolic.gravity_function(body, kind)
        build = time.perf_counter() - t0
        r = ca.MX.sym("r", 3)
        U, g = f(r)
        t0 = time.perf_counter()
        jac = ca.Function("gravity_jac", [r], [U, g, ca.jacobian(g, r)])
        jac(cpts[0])
        build_jac = time.perf_counter() - t0
        tf = symbolic.tensor_function(body, kind)
        f(cpts[0])
        tf(cpts[0])
        add("single", f"CasADi {kind} U+g (build {build:.2f} s)", lambda f=f: [f(p) for p in cpts], len(cpts))
        add("single", f"CasADi {kind} U+g+jacobian(g) (build+1st call {build_jac:.2f} s)",
            lambda jac=jac: [jac(p) for p in cpts], len(cpts))
        add("single", f"CasADi {kind} tensor_function U+g+T", lambda tf=tf: [tf(p) for p in cpts], len(cpts))

    # Round-robin: every case once per round, keep each case's best round, so a burst of load
    # elsewhere on the machine hits one round of one case rather than a whole block of cases.
    best_t = [np.inf] * len(cases)
    for _ in tqdm(range(repeat), desc=f"itokawa {res} rounds", leave=False):
        for i, (case, _, fn, _) in enumerate(cases):
            # single-point cases run twice back to back: the second run sees its own data in cache,
            # not the previous case's (the fast field's 11 MB node table is evicted by the exact rows)
            for _ in range(2 if case == "single" else 1):
                t0 = time.perf_counter()
                fn()
                best_t[i] = min(best_t[i], time.perf_counter() - t0)
    per = [t / c[3] for t, c in zip(best_t, cases, strict=True)]
    ref = {"single": per[0], "batch": per[2]}
    rows = [(c[0], c[1], p, ref[c[0]]) for c, p in zip(cases, per, strict=True)]
    return body, nf, rows


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--models", default="full,4k", help="comma list of itokawa resolutions (full, 4k, 1k)")
    ap.add_argument("--batch", type=int, default=1000, help="points per batch")
    ap.add_argument("--single", type=int, default=30, help="single-point calls timed")
    ap.add_argument("--casadi-points", type=int, default=10, help="single points for the CasADi rows")
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    print(f"load average before: {os.getloadavg()[0]:.2f} (2 cores); OPENBLAS_NUM_THREADS="
          f"{os.environ.get('OPENBLAS_NUM_THREADS')}")
    for res in args.models.split(","):
        body, nf, rows = bench_model(res, args.batch, args.single, args.repeat, args.casadi_points)
        print(f"\n### Itokawa {res}: {nf} facets, {len(body.mesh.vertices)} vertices "
              f"(batch {args.batch}, single {args.single} points; C kernel SIMD width "
              f"{body.gravity.simd_width} doubles)")
        print("| case | implementation | ms / point | ns / facet | ratio vs p-g serial |")
        print("|---|---|---:|---:|---:|")
        for case, impl, per, ref in rows:
            ratio = per / ref if ref else float("nan")
            print(f"| {case} | {impl} | {per * 1e3:.4f} | {per / nf * 1e9:.1f} | {ratio:.3f} |")
        t = {(c, i): p for c, i, p, _ in rows}
        for what in ("U+g", "U+g+T"):
            ex = t[("single", f"hopopt C {what}, 1 thread")]
            fa = t[("single", f"hopopt fast field {what}, 1 thread")]
            exb = min(v for (c, i), v in t.items() if c == "batch" and i.startswith(f"hopopt C {what},"))
            fab = t[("batch", f"hopopt fast field {what}, auto threads")]
            verdict = "MET" if ex / fa >= 20 else "NOT MET"
            print(f"fast vs exact, {what}: single point {ex / fa:.1f}x, batch {exb / fab:.1f}x "
                  f"(target >= 20x per evaluation on the full model: {verdict if res == 'full' else 'n/a'})")
    print(f"\nload average after: {os.getloadavg()[0]:.2f}")


if __name__ == "__main__":
    main()
