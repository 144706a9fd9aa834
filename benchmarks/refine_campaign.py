"""Refinement campaign: seeded random start/goal pairs on three bodies, Ipopt refinement of each EA seed.

For each body (``itokawa_like``, the full Gaskell Itokawa model, Ryugu's 49k SfM model) ``--pairs``
start/goal pairs at least ``--min-distance`` apart are drawn from a seeded generator; the EA
(``plan_path(method="ea")``, small budget, search on the body's fast field) gives the seed path,
and :func:`hopopt.planning.refine.refine_ipopt` refines it on the fast field with every check
(arrival within 0.5 m, cones, escape, chord, clearance) repeated on the exact field at the returned
nodes (``verify="exact"``). A pair whose EA finds no path is replaced by the next draw (counted).

Exit status 1 when a body has fewer than ``--need`` successes or any refinement returns a path
with a larger total Delta-v than its seed.

Usage::

    OPENBLAS_NUM_THREADS=1 python benchmarks/refine_campaign.py                     # 20 pairs per body
    python benchmarks/refine_campaign.py --bodies itokawa_like --pairs 3 --need 3
    # one body's 20 pairs over two processes: the same 40 draws (--max-draws), the second from draw 10
    python benchmarks/refine_campaign.py --bodies ryugu --pairs 10 --max-draws 40
    python benchmarks/refine_campaign.py --bodies ryugu --pairs 10 --max-draws 40 --first-draw 10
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
from hopopt.data import data_dir  # noqa: E402
from hopopt.planning.refine import refine_ipopt, refine_keywords  # noqa: E402

BODIES = ("itokawa_like", "itokawa", "ryugu")
RYUGU_FILE = "ryugu/SHAPE_SFM_49k_v20180804.obj"
RYUGU_DENSITY = 1190.0  # kg/m^3 (shared/data/README.md)
RYUGU_PERIOD = 7.63262 * 3600.0  # s


def load_body(name: str):
    """The campaign body ``name``, or None when its shape model is absent."""
    if name == "itokawa_like":
        return bodies.itokawa_like()
    if name == "itokawa":
        try:
            return bodies.itokawa()
        except FileNotFoundError:
            return None
    if name == "ryugu":
        path = data_dir() / RYUGU_FILE
        if not path.exists():
            return None
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            return hopopt.Body.from_file(path, density=RYUGU_DENSITY, rotation_period=RYUGU_PERIOD, units="km",
                                         name="ryugu")
    raise ValueError(f"unknown body {name!r}: use one of {BODIES}")


def pairs(body, n: int, min_distance: float, rng) -> np.ndarray:
    """(n, 2, 3) start/goal surface points at least ``min_distance`` apart [m]."""
    pts, _ = body.sample_surface(max(64, 8 * n), seed=int(rng.integers(2**31)))
    out = []
    while len(out) < n:
        i, j = rng.integers(len(pts), size=2)
        if np.linalg.norm(pts[i] - pts[j]) >= min_distance:
            out.append((pts[i], pts[j]))
    return np.asarray(out)


def run_case(body, a, b, *, seed: int, max_hop: float, population: int, generations: int, refine_options=None):
    """(seed plan, RefineResult or None, seconds of the EA, seconds of the refinement)."""
    t0 = time.perf_counter()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        plan = hopopt.plan_path(body, a, b, max_hop=max_hop, method="ea", seed=seed,
                                ea={"population": population, "generations": generations, "inject": 1})
    t_ea = time.perf_counter() - t0
    ers = plan.stage_results.get("ea") or []
    if not ers or not ers[0].success:
        return plan, None, t_ea, 0.0
    best = ers[0].best
    nodes, tofs = np.asarray(best.nodes), np.asarray(best.tofs)
    v0 = np.array([e.v0 for e in best.edges])
    mask = np.zeros(len(nodes), bool)
    mask[[0, -1]] = True
    t1 = time.perf_counter()
    opts = dict(v0=v0, waypoint_mask=mask, max_hop=max_hop, polish=False, verify="exact")
    opts.update(refine_options or {})
    rr = refine_ipopt(body.fast, nodes, tofs, **refine_keywords(opts))
    return plan, rr, t_ea, time.perf_counter() - t1


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--bodies", nargs="+", default=list(BODIES), choices=list(BODIES))
    ap.add_argument("--pairs", type=int, default=20)
    ap.add_argument("--need", type=int, default=18, help="successes required per body")
    ap.add_argument("--min-distance", type=float, default=150.0)
    ap.add_argument("--max-hop", type=float, default=50.0)
    ap.add_argument("--population", type=int, default=2)
    ap.add_argument("--generations", type=int, default=0)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--max-draws", type=int, default=None, help="pairs drawn at most per body (default 2 x pairs)")
    ap.add_argument("--first-draw", type=int, default=0,
                    help="start at this draw (one body's campaign over processes: pass the same --max-draws)")
    args = ap.parse_args(argv)
    from tqdm.auto import tqdm

    load0 = os.getloadavg()
    print(f"hopopt {hopopt.__version__} from {os.path.dirname(hopopt.__file__)}; load {load0[0]:.1f}", flush=True)
    rows, failed = [], False
    for name in args.bodies:
        body = load_body(name)
        if body is None:
            print(f"{name}: shape model absent under {data_dir()}; skipped", file=sys.stderr)
            continue
        rng = np.random.default_rng([args.seed, BODIES.index(name)])
        cand = pairs(body, args.max_draws or 2 * args.pairs, args.min_distance, rng)
        ok = worse = done = no_seed = 0
        dv_seed, dv_ref, t_ref, t_ea = [], [], [], []
        reasons = []
        bar = tqdm(total=args.pairs, desc=name, unit="pair")
        for k, (a, b) in enumerate(cand):
            if done == args.pairs:
                break
            if k < args.first_draw:
                continue
            plan, rr, te, tr = run_case(body, a, b, seed=args.seed * 1000 + k, max_hop=args.max_hop,
                                        population=args.population, generations=args.generations)
            if rr is None:
                no_seed += 1
                continue
            done += 1
            bar.update(1)
            ok += bool(rr.success)
            seed_dv = rr.stats["seed_dv"]
            if rr.total_dv > seed_dv * (1 + 1e-6):
                worse += 1
            if not rr.success:
                reasons.append(f"pair {k}: {rr.message[:160]}")
            tqdm.write(f"{name} pair {k}: {'ok' if rr.success else 'FAILED'}, {len(rr.tofs)} hops, "
                       f"dv {rr.total_dv:.5f} "
                       f"(seed {seed_dv:.5f}), EA {te:.1f} s, refine {tr:.1f} s", file=sys.stdout)
            sys.stdout.flush()
            dv_seed.append(seed_dv)
            dv_ref.append(rr.total_dv)
            t_ref.append(tr)
            t_ea.append(te)
            bar.set_postfix(ok=f"{ok}/{done}")
        bar.close()
        gain = 1 - np.array(dv_ref) / np.array(dv_seed) if dv_seed else np.array([np.nan])
        rows.append((name, len(body.mesh.faces), done, ok, worse, no_seed, float(np.mean(gain)),
                     float(np.min(gain)), float(np.median(t_ref)) if t_ref else np.nan,
                     float(np.max(t_ref)) if t_ref else np.nan, float(np.median(t_ea)) if t_ea else np.nan))
        failed |= ok < min(args.need, args.pairs) or worse > 0 or done < args.pairs
        for r in reasons:
            print(f"  {name} {r}")
    load1 = os.getloadavg()
    print(f"\nrefinement campaign: pairs >= {args.min_distance:g} m apart, max_hop {args.max_hop:g} m, EA N="
          f"{args.population} G={args.generations}, seed {args.seed}; load {load0[0]:.1f} -> {load1[0]:.1f} "
          f"on {os.cpu_count()} cores")
    hdr = (f"{'body':13s} {'facets':>6s} {'pairs':>5s} {'success':>7s} {'worse':>5s} {'no seed':>7s} "
           f"{'mean gain':>9s} {'min gain':>8s} {'refine med[s]':>13s} {'max[s]':>7s} {'EA med[s]':>9s}")
    print(hdr)
    print("-" * len(hdr))
    for r in rows:
        print(f"{r[0]:13s} {r[1]:6d} {r[2]:5d} {r[3]:7d} {r[4]:5d} {r[5]:7d} {100 * r[6]:8.2f}% {100 * r[7]:7.2f}% "
              f"{r[8]:13.1f} {r[9]:7.1f} {r[10]:9.1f}")
    print(f"(gain = 1 - refined / seed total Delta-v; need >= {args.need}/{args.pairs} successes and no path worse "
          "than its seed)")
    return 1 if failed or not rows else 0


if __name__ == "__main__":
    raise SystemExit(main())
