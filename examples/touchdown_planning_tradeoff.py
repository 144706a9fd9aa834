"""Planning that knows about bounces: launch delta-v against post-contact travel for one hop on Itokawa.

A fast, flat hop is cheap in delta-v but arrives fast and grazing, so the rover bounces and slides far
from the planned landing point; a slow, steep hop costs more but stops near it. For the leg between two
of the paper's surface points this sweeps the time of flight, solves each hop (exact field), and reports
with :func:`hopopt.touchdown.plan_rest_points` (the same call takes a ``PlanResult``) the predicted rest
point, the travel from the target, the closed-form planning estimate (:func:`landing_travel`) and the
Monte Carlo spread of the rest point (2 % speed, 1 deg pointing, e_n in [0.3, 0.6], mu in [0.3, 0.8]).
It then picks the hop minimising ``delta_v + lambda * travel`` for a few weights ``lambda`` [m/s per m],
i.e. the penalty :func:`landing_penalty` puts on top of the delta-v cost.

Run: ``python examples/touchdown_planning_tradeoff.py [--quick] [--out DIR]``
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from _mission_common import example_parser, load_or_exit  # noqa: E402

from hopopt import solve_hop
from hopopt.touchdown import ContactModel, landing_penalty, plan_rest_points


def main(fast: bool, out: Path) -> None:
    import matplotlib.pyplot as plt

    out.mkdir(parents=True, exist_ok=True)
    body = load_or_exit("itokawa", check_self_intersection=False, resolution="4k")
    r0 = body.closest_point([-183.3, 45.81, 70.15])[0]
    rf = body.closest_point([-144.0, 53.21, 84.67])[0]
    contact = ContactModel(e_n=0.45, mu=0.5, rest_height=0.02)
    tofs = [900.0, 1800.0, 3600.0] if fast else [600.0, 900.0, 1200.0, 1800.0, 2700.0, 3600.0]
    hops = [solve_hop(body, r0, rf, t) for t in tofs]
    keep = [(t, h) for t, h in zip(tofs, hops, strict=True) if h.success]
    tofs, hops = [k[0] for k in keep], [k[1] for k in keep]
    n_mc = 6 if fast else 16
    preds = plan_rest_points(hops, body, contact, n_samples=n_mc, speed_sigma=0.02, angle_sigma=np.radians(1.0),
                             e_n_range=(0.3, 0.6), mu_range=(0.3, 0.8), seed=17)
    print(f"Itokawa 4k (exact field), hop {np.linalg.norm(rf - r0):.1f} m; contact e_n {contact.e_n:g}, "
          f"mu {contact.mu:g}; Monte Carlo {n_mc} samples per hop")
    print(f"{'tof [s]':>8s} {'dv [cm/s]':>9s} {'land [cm/s]':>11s} {'angle [deg]':>11s} {'contacts':>8s} "
          f"{'travel [m]':>10s} {'estimate [m]':>12s} {'spread 1s [m]':>13s} {'P(escape)':>9s}")
    dv = np.array([h.delta_v for h in hops])
    travel = np.array([p.travel for p in preds])
    for t, h, p in zip(tofs, hops, preds, strict=True):
        print(f"{t:8.0f} {h.delta_v * 100:9.3f} {p.landing_speed * 100:11.3f} {np.degrees(p.landing_angle):11.1f} "
              f"{p.n_contacts:8d} {p.travel:10.2f} {p.estimate:12.2f} {p.spread[0]:13.2f} {p.escape_probability:9.2f}")
    print("\nbest hop for cost = dv + lambda * travel:")
    for lam in (0.0, 1e-4, 1e-3, 1e-2):
        pen = np.array([landing_penalty(h, body, contact, lam) for h in hops])
        j_est = int(np.argmin(dv + pen))
        j_sim = int(np.argmin(dv + lam * np.nan_to_num(travel, nan=np.inf)))
        print(f"  lambda {lam:7.0e} m/s per m: simulated travel picks tof {tofs[j_sim]:5.0f} s, closed-form "
              f"estimate picks tof {tofs[j_est]:5.0f} s")
    fig, ax = plt.subplots(figsize=(6.5, 4.5))
    err = np.array([p.spread[0] for p in preds])
    ax.errorbar(dv * 100, travel, yerr=err, fmt="o-", capsize=3, label="settle (MC 1-sigma spread)")
    ax.plot(dv * 100, [p.estimate for p in preds], "s--", label="closed-form estimate")
    for t, x, y in zip(tofs, dv, travel, strict=True):
        ax.annotate(f"{t:.0f} s", (x * 100, y), textcoords="offset points", xytext=(5, 5), fontsize=8)
    ax.set(xlabel="launch delta-v [cm/s]", ylabel="travel from the target to rest [m]",
           title="Itokawa: delta-v vs post-contact travel")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(out / "touchdown_planning_tradeoff.png", dpi=120)
    print(f"\nfigure in {out}")


if __name__ == "__main__":
    a = example_parser(__doc__, "three times of flight, fewer samples").parse_args()
    main(a.quick, a.out)
