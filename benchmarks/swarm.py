"""Swarm deployment (paper Figure 8): wall time of the force/move iterations and of the hops.

Usage::

    OPENBLAS_NUM_THREADS=1 python benchmarks/swarm.py [--models 1k,4k,full] [--seed 3] [--hops 6]

Per model: the time of :func:`hopopt.swarm.deploy` for the Figure 8 scenario
(15 rovers, r_c = 100 m, hop <= 30 m, D = 2, 15 iterations) without hops,
split into set-up (coverage grid, layout) and per iteration, and the time per
hop for the first ``--hops`` moves solved with :func:`hopopt.solve_hop` on the
exact and the fast field (ratio = fast / exact). The load average is printed
because other jobs inflate the numbers.
"""

from __future__ import annotations

import argparse
import math
import os
import time

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from hopopt import bodies  # noqa: E402
from hopopt.swarm import CoverageGrid, _solve_move, deploy  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--models", default="1k,4k,full")
    ap.add_argument("--seed", type=int, default=3)
    ap.add_argument("--hops", type=int, default=6, help="moves solved as hops per model and field (0: none)")
    args = ap.parse_args()
    try:
        from hopopt import solve_hop
    except ImportError:
        from hopopt.hop import solve_hop
    print(f"load average {os.getloadavg()[0]:.2f}")
    print(f"{'model':>6} {'facets':>7} {'grid [s]':>9} {'deploy [s]':>11} {'per it [ms]':>12} "
          f"{'cov0 [m2]':>10} {'cov15 [m2]':>11} {'hop exact [s]':>14} {'hop fast [s]':>13} {'ratio':>6}")
    for name in args.models.split(","):
        body = bodies.itokawa(resolution=name)
        t = time.perf_counter()
        CoverageGrid(body, 5.0)
        t_grid = time.perf_counter() - t
        res = deploy(body, 15, seed=args.seed)
        per_it = (res.wall_time - t_grid) / res.n_iterations * 1e3
        moves = [(i, t_) for t_ in range(res.n_iterations) for i in range(15) if res.moves[t_, i] > 0][: args.hops]
        hop_t = {}
        for kind in ("exact", "fast"):
            if not moves:
                hop_t[kind] = float("nan")
                continue
            b = body.with_gravity(kind)
            t = time.perf_counter()
            for i, t_ in moves:
                _solve_move(b, solve_hop, res.positions[t_, i], res.positions[t_ + 1, i], None,
                            math.radians(45.0), t_ + 1, i, {})
            hop_t[kind] = (time.perf_counter() - t) / len(moves)
        ratio = hop_t["fast"] / hop_t["exact"] if np.isfinite(hop_t["exact"]) else float("nan")
        print(f"{name:>6} {len(body.mesh.faces):>7} {t_grid:>9.2f} {res.wall_time:>11.2f} {per_it:>12.1f} "
              f"{res.coverage[0]:>10.0f} {res.coverage[-1]:>11.0f} {hop_t['exact']:>14.2f} {hop_t['fast']:>13.2f} "
              f"{ratio:>6.2f}")


if __name__ == "__main__":
    main()
