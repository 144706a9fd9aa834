"""Time per Lambert solve: hopopt.lambert vs lamberthub.izzo2015 on the same hop geometries.

Usage::

    OPENBLAS_NUM_THREADS=1 python benchmarks/lambert.py [--n 540] [--repeats 7] [--seed 0]

Geometries: GM 2.34 m^3/s^2 (Itokawa-like), radii 100-300 m, tof 0.3-2 h, both directions, one in
six with a transfer angle of 1e-7 to 1e-2 rad. Methods are interleaved on short chunks of
geometries; each chunk keeps its fastest repeat (robust to preemption on a shared machine). The
table gives time per solve and the ratio to lamberthub with all arguments passed (numba; the
anchors' 1.8 us figure).
"""

from __future__ import annotations

import argparse
import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import time  # noqa: E402

import numpy as np  # noqa: E402
from tqdm import tqdm  # noqa: E402

from hopopt.lambert import _ZHAT, _solve, hop_guess, lambert  # noqa: E402

GM = 2.34
W = 2.0 * np.pi / (12.132 * 3600.0)


def geometries(n: int, seed: int):
    rng = np.random.default_rng(seed)
    out = []
    for i in range(n):
        u = rng.normal(size=3)
        u /= np.linalg.norm(u)
        w = rng.normal(size=3)
        w /= np.linalg.norm(w)
        if i % 6 == 0:
            ang = 10.0 ** rng.uniform(-7, -2)
            p = np.cross(u, w)
            p /= np.linalg.norm(p)
            w = np.cos(ang) * u + np.sin(ang) * p
        r1 = u * rng.uniform(100.0, 300.0)
        r2 = w * rng.uniform(100.0, 300.0)
        out.append((r1, r2, float(rng.uniform(0.3, 2.0) * 3600.0), bool(rng.integers(2))))
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=540)
    ap.add_argument("--repeats", type=int, default=30)
    ap.add_argument("--chunk", type=int, default=20, help="geometries per timed chunk")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()

    from lamberthub import izzo2015

    geo = geometries(args.n, args.seed)
    tup = [(tuple(r1.tolist()), tuple(r2.tolist()), tof, pro) for r1, r2, tof, pro in geo]
    omega = np.array([0.0, 0.0, W])

    # warm up numba and check agreement
    dmax = 0.0
    for r1, r2, tof, pro in geo:
        a1, a2 = lambert(r1, r2, tof, GM, prograde=pro)
        b1, b2 = izzo2015(GM, r1, r2, tof, 0, pro, True, 35, 1e-13, 1e-13)
        dmax = max(dmax, np.linalg.norm(a1 - b1) / np.linalg.norm(b1), np.linalg.norm(a2 - b2) / np.linalg.norm(b2))

    def run_hopopt(chunk, tchunk):
        for r1, r2, tof, pro in chunk:
            lambert(r1, r2, tof, GM, prograde=pro)

    def run_core(chunk, tchunk):
        for r1, r2, tof, pro in tchunk:
            _solve(r1, r2, tof, GM, 0, True, 35, 1e-12, _ZHAT, 1 if pro else -1)

    def run_hop_guess(chunk, tchunk):
        for r1, r2, tof, _ in chunk:
            hop_guess(GM, omega, r1, r2, tof)

    def run_lh_tight(chunk, tchunk):
        for r1, r2, tof, pro in chunk:
            izzo2015(GM, r1, r2, tof, 0, pro, True, 35, 1e-13, 1e-13)

    def run_lh_all(chunk, tchunk):
        for r1, r2, tof, pro in chunk:
            izzo2015(GM, r1, r2, tof, 0, pro, True, 35, 1e-5, 1e-7)

    def run_lh_default(chunk, tchunk):
        for r1, r2, tof, pro in chunk[:2]:
            izzo2015(GM, r1, r2, tof, prograde=pro)

    methods = [
        ("lamberthub.izzo2015, all args (atol 1e-5, rtol 1e-7)", run_lh_all, 1.0),
        ("lamberthub.izzo2015, all args (atol=rtol=1e-13)", run_lh_tight, 1.0),
        ("lamberthub.izzo2015, defaults by keyword (2 per chunk)", run_lh_default, None),
        ("hopopt.lambert (arrays in/out, validated)", run_hopopt, 1.0),
        ("hopopt.lambert core (_solve on float tuples)", run_core, 1.0),
        ("hopopt.hop_guess (rotating frame)", run_hop_guess, 1.0),
    ]
    # The machine is shared: time short chunks (~0.1-0.5 ms) many times, keep each chunk's fastest
    # run (least preempted), and sum the per-chunk minima.
    size = args.chunk
    chunks = [(geo[i:i + size], tup[i:i + size]) for i in range(0, len(geo), size)]
    mins = {name: [np.inf] * len(chunks) for name, _, _ in methods}
    for _ in tqdm(range(args.repeats), desc="repeats", leave=False):
        for k, (chunk, tchunk) in enumerate(chunks):
            for name, fn, _ in methods:
                t0 = time.perf_counter()
                fn(chunk, tchunk)
                mins[name][k] = min(mins[name][k], time.perf_counter() - t0)
    best = {}
    for name, _, per in methods:
        count = len(geo) if per else sum(min(2, len(c)) for c, _ in chunks)
        best[name] = sum(mins[name]) / count

    ref = best[methods[0][0]]
    print(f"{len(geo)} geometries, seed {args.seed}, chunks of {size}, best of {args.repeats} repeats per chunk; "
          f"max |v - v_lamberthub| / |v_lamberthub| = {dmax:.2e}")
    print(f"{'method':56s} {'us/solve':>10s} {'ratio':>8s}")
    for name, _, _ in methods:
        print(f"{name:56s} {best[name] * 1e6:10.2f} {best[name] / ref:8.2f}")


if __name__ == "__main__":
    main()
