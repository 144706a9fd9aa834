"""Refinement benchmark: interval integrators (batched RK4 callback vs per-point callback vs CVODES)
and refine_ipopt / refine_scp on a sphere closed form and a perturbed 3-hop path.

Run: OPENBLAS_NUM_THREADS=1 python benchmarks/refine.py
"""

from __future__ import annotations

import os
import time

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import casadi as ca  # noqa: E402
import numpy as np  # noqa: E402

from hopopt import bodies  # noqa: E402
from hopopt.planning.refine import (  # noqa: E402
    IpoptOptions,
    RefineOptions,
    _cvodes_function,
    _rk4_callback_function,
    _rk4_function,
    refine_ipopt,
)
from hopopt.planning.scp import refine_scp  # noqa: E402


def per_point_rk4(body, n, n_sub):
    """RK4 with body.gravity_function() per point, mapped over n intervals (the alternative design)."""
    grav = body.gravity_function("callback")
    x, dt = ca.MX.sym("x", 6), ca.MX.sym("dt")

    def f(y):
        return ca.vertcat(y[3:], grav(y[:3])[1])
    h, y = dt / n_sub, x
    for _ in range(n_sub):
        k1 = f(y)
        k2 = f(y + 0.5 * h * k1)
        k3 = f(y + 0.5 * h * k2)
        k4 = f(y + h * k3)
        y = y + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return ca.Function("one", [x, dt], [y]).map(n)


def timeit(fn, *args, reps=3):
    t0 = time.perf_counter()
    for _ in range(reps):
        out = fn(*args)
    return (time.perf_counter() - t0) / reps, out


def main():
    b = bodies.sphere(100.0, 4).with_gravity("point_mass")
    n = 36  # 3 hops x 12 intervals
    x0 = np.tile(np.array([100.0, 0, 0, 0.03, 0.03, 0.0])[:, None], (1, n))
    dt = np.full((1, n), 100.0)
    rows = []
    keep = [_rk4_callback_function(b, n, 4), _rk4_function(b, n, 4), _cvodes_function(b, n)]  # callbacks alive
    fns = {"rk4 NumPy callback + discrete STM (default)": keep[0][0],
           "rk4 CasADi graph, batched gravity callback": keep[1][0],
           "rk4 per-point callback": per_point_rk4(b, n, 4),
           "cvodes per interval": keep[2][0]}
    ref = None
    for name, F in fns.items():
        X, D = ca.MX.sym("X", 6, n), ca.MX.sym("D", 1, n)
        J = ca.Function("J", [X, D], [ca.jacobian(F(X, D), ca.vertcat(ca.vec(X), ca.vec(D)))])
        te, out = timeit(F, x0, dt)
        tj, _ = timeit(J, x0, dt, reps=1)
        out = np.asarray(out)
        ref = out if ref is None else ref
        rows.append((name, te, tj, float(np.abs(out - ref)[:3].max())))
    print(f"{'interval integrator (36 intervals, point mass)':48s} {'eval [ms]':>10s} {'jac [ms]':>10s} "
          f"{'ratio':>7s} {'|dr| vs rk4 [m]':>16s}")
    for name, te, tj, d in rows:
        print(f"{name:48s} {te * 1e3:10.2f} {tj * 1e3:10.1f} {tj / rows[0][2]:7.1f} {d:16.2e}")

    V = b.mesh.vertices
    u = V / np.linalg.norm(V, axis=1)[:, None]
    ang = np.degrees(np.arccos(np.clip(u @ u[0], -1, 1)))
    j = int(np.argmin(abs(ang - 40)))
    phi = np.radians(ang[j])
    t = np.tan(phi / 2)
    ref45 = np.sqrt(b.gm / 100.0 * 2 * t / (1 + t))
    print(f"\n1 hop, phi {np.degrees(phi):.2f} deg, 45-deg cone active, closed form {ref45:.6f} m/s")
    print(f"{'method':14s} {'rel. error':>11s} {'iters':>6s} {'wall [s]':>9s}")
    for name, f, kw in (("ipopt stm", refine_ipopt, {}),
                        ("ipopt rk4", refine_ipopt, {"ipopt": IpoptOptions(integrator="rk4")}),
                        ("ipopt rk4_graph", refine_ipopt, {"ipopt": IpoptOptions(integrator="rk4_graph")}),
                        ("ipopt cvodes", refine_ipopt, {"ipopt": IpoptOptions(integrator="cvodes")}),
                        ("scp", refine_scp, {})):
        r = f(b, V[[0, j]], [3000.0], normals=u[[0, j]], options=RefineOptions(polish=b), **kw)
        print(f"{name:14s} {(r.total_dv - ref45) / ref45:11.2e} {r.iterations:6d} {r.wall_time:9.2f}")

    try:
        ito = bodies.itokawa(resolution="1k")
    except FileNotFoundError:
        print("\nItokawa 1k model absent (HOPOPT_DATA): skipping the 3-hop case")
        return
    from hopopt.hop import solve_hop

    rng = np.random.default_rng(3)
    a = ito.closest_point(np.array([-150.0, 20, 60]))[0]
    c = ito.closest_point(np.array([30.0, -60, 60]))[0]
    pts = [a] + [ito.closest_point(a + (c - a) * k / 3 + rng.normal(0, 6, 3))[0] for k in (1, 2)] + [c]
    nodes, tofs = np.stack(pts), np.array([900.0, 1400.0, 1100.0])
    seed = [solve_hop(ito, nodes[i], nodes[i + 1], tofs[i]) for i in range(3)]
    v0 = np.stack([h.v0 for h in seed])
    print(f"\nItokawa 1k (exact field), perturbed 3-hop seed, max_hop 80 m: seed sum|v0| "
          f"{sum(h.delta_v for h in seed):.5f} m/s (cones up to "
          f"{max(np.degrees(max(h.launch_angle, h.landing_angle)) for h in seed):.0f} deg)")
    print(f"{'method':14s} {'sum|v0| [m/s]':>14s} {'success':>8s} {'iters':>6s} {'wall [s]':>9s}")
    for name, f, kw in (("ipopt stm", refine_ipopt, {}),
                        ("ipopt rk4", refine_ipopt, {"ipopt": IpoptOptions(integrator="rk4")}),
                        ("scp", refine_scp, {})):
        r = f(ito, nodes, tofs, v0=v0, max_hop=80.0, **kw)
        print(f"{name:14s} {r.total_dv:14.5f} {str(r.success):>8s} {r.iterations:6d} {r.wall_time:9.2f}")


if __name__ == "__main__":
    main()
