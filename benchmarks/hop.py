"""Benchmark: Figure 2 hops (wall time, Newton iterations, gravity evaluations per hop).

hopopt's solver (Lambert guess + STM Newton with coarse-then-fine tolerances) next to a
SciPy reference in the same run: ``scipy.optimize.root`` (MINPACK hybrd, finite-difference
Jacobian) on the arrival miss, propagating with ``solve_ivp`` DOP853 at rtol 1e-10 from the same
Lambert guess. Models: full (49k) and 4k Gaskell Itokawa, a rotating point mass, and the
planning-speed fast field with an exact polish when ``hopopt.gravity.fast`` is available.

    OPENBLAS_NUM_THREADS=1 python benchmarks/hop.py [--quick]
"""

from __future__ import annotations

import argparse
import os
import time

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402
from scipy.integrate import solve_ivp  # noqa: E402
from scipy.optimize import root  # noqa: E402

from hopopt import bodies  # noqa: E402
from hopopt.dynamics import _rhs_factory  # noqa: E402
from hopopt.hop import solve_hop  # noqa: E402
from hopopt.lambert import hop_guess  # noqa: E402

R0 = np.array([-183.3, 45.81, 70.15])
RF = np.array([85.58, -86.16, 84.15])
TOF_H = (0.5, 0.75, 1.0, 1.25, 1.5)


def scipy_reference(body, r0, rf, tof):
    model = body.gravity
    n0 = model.evaluations
    rhs = _rhs_factory(model, body.spin_rate, False, None)
    R, vc = body.radius, np.sqrt(body.gm / body.radius)
    atol = 1e-10 * np.array([R, R, R, vc, vc, vc])

    def miss(v):
        sol = solve_ivp(rhs, (0, tof), np.concatenate([r0, v]), method="DOP853", rtol=1e-10, atol=atol)
        return sol.y[:3, -1] - rf

    v_guess, _ = hop_guess(body.gm, body.omega, r0, rf, tof, center=body.center_of_mass)
    t0 = time.perf_counter()
    sol = root(miss, v_guess, method="hybr", options={"xtol": 1e-12})
    wall = time.perf_counter() - t0
    return wall, model.evaluations - n0, float(np.linalg.norm(miss(sol.x))), sol.nfev


def run(body, r0, rf, label, rows, reference=True, polish_with=None):
    for tof_h in TOF_H:
        tof = tof_h * 3600
        model = body.gravity
        t0 = time.perf_counter()
        h = solve_hop(body, r0, rf, tof, on_failure="return", polish_with=polish_with)
        wall = time.perf_counter() - t0
        row = dict(model=label, tof_h=tof_h, ok=h.success, it=h.iterations, evals=h.gravity_evaluations,
                   wall=wall, miss=h.miss, ref_wall=np.nan, ref_evals=np.nan, ref_miss=np.nan)
        if reference:
            rw, re, rm, _ = scipy_reference(body, r0, rf, tof)
            row.update(ref_wall=rw, ref_evals=re, ref_miss=rm)
        rows.append(row)
        del model


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true", help="skip the full model's SciPy reference")
    args = ap.parse_args()
    rows = []
    pm = bodies.sphere(160.0, 3, density=1950.0, rotation_period=12.132 * 3600).with_gravity("point_mass")
    v = pm.mesh.vertices
    run(pm, v[0], v[np.argmax(np.linalg.norm(v - v[0], axis=1) < 270)], "point mass", rows)
    for res in ("4k", "full"):
        try:
            b = bodies.itokawa(resolution=res)
        except FileNotFoundError as exc:
            print(f"skip {res}: {exc}")
            continue
        run(b, R0, RF, f"itokawa {res} exact", rows, reference=not (args.quick and res == "full"))
        try:
            fast = b.with_gravity("fast")
        except Exception as exc:  # noqa: BLE001 - report and continue
            print(f"no fast field: {exc}")
            continue
        run(fast, R0, RF, f"itokawa {res} fast", rows, reference=False)
        run(fast, R0, RF, f"itokawa {res} fast+exact polish", rows, reference=False, polish_with=b)
    print(f"load average: {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores")
    hdr = (f"{'model':28} {'tof[h]':>6} {'ok':>3} {'it':>3} {'evals':>7} {'wall[s]':>8} {'miss[m]':>9} | "
           f"{'scipy wall':>10} {'evals':>7} {'miss[m]':>9} {'ratio':>6}")
    print(hdr)
    print("-" * len(hdr))
    for r in rows:
        ratio = r["wall"] / r["ref_wall"] if np.isfinite(r["ref_wall"]) else np.nan
        print(f"{r['model']:28} {r['tof_h']:6.2f} {int(r['ok']):3d} {r['it']:3d} {r['evals']:7d} {r['wall']:8.3f} "
              f"{r['miss']:9.2e} | {r['ref_wall']:10.3f} {r['ref_evals']:7.0f} {r['ref_miss']:9.2e} {ratio:6.2f}")


if __name__ == "__main__":
    main()
