"""Planning that knows about bounces, through ``plan_path`` itself: the EA with and without a landing penalty.

On Itokawa (the shared shape model, exact field) this plans the leg between two of the paper's surface
points with the EA twice from the same seed: once on delta-v alone, once with
:class:`hopopt.touchdown.LandingPenalty` as the EA's ``hop_penalty`` (``weight`` [m/s per m] times the
closed-form post-contact travel of each hop's arrival, :func:`hopopt.touchdown.landing_travel`). It then
settles every planned hop with ``PlanResult.rest_points`` (contact e_n 0.45, mu 0.5, rest below 2 cm;
with ``--mc`` a Monte Carlo spread over 2 % speed, 1 deg pointing, e_n in [0.3, 0.6], mu in [0.3, 0.8]) and
prints, for both plans, the total delta-v against the predicted and simulated post-contact travel.

Run: ``python examples/touchdown_planning.py [--quick] [--weight W] [--mc N]``
"""

from __future__ import annotations

import time

import numpy as np
from _mission_common import example_parser, load_or_exit  # noqa: E402

from hopopt import EAOptions, SearchOptions, plan_path
from hopopt.touchdown import ContactModel, LandingPenalty


def main(fast: bool, weight: float, n_mc: int) -> None:
    body = load_or_exit("itokawa", check_self_intersection=False, resolution="1k" if fast else "4k")
    start = body.closest_point([-183.3, 45.81, 70.15])[0]
    goal = body.closest_point([-144.0, 53.21, 84.67])[0]
    contact = ContactModel(e_n=0.45, mu=0.5, rest_height=0.02)
    ea = dict(population=6 if fast else 10, generations=4 if fast else 10)
    print(f"Itokawa {'1k' if fast else '4k'} (exact field), start-goal {np.linalg.norm(goal - start):.1f} m, "
          f"max hop 25 m; EA N={ea['population']} G={ea['generations']} seed 7; contact e_n {contact.e_n:g}, "
          f"mu {contact.mu:g}; penalty weight {weight:g} m/s per m of travel")
    travel_of = LandingPenalty(body, contact, 1.0)
    rows = []
    for label, w in (("delta-v only", None), ("landing penalty", weight)):
        t0 = time.perf_counter()
        evolve = None if w is None else {"hop_penalty": LandingPenalty(body, contact, w)}
        plan = plan_path(body, start, goal, max_hop=25.0, method="ea", seed=7, search=SearchOptions(body=body),
                         ea=EAOptions(**ea, evolve=evolve))
        wall = time.perf_counter() - t0
        if not plan.success:
            print(f"{label}: plan failed: {plan.message}")
            return
        preds = plan.rest_points(body, contact, n_samples=n_mc, speed_sigma=0.02, angle_sigma=np.radians(1.0),
                                 e_n_range=(0.3, 0.6), mu_range=(0.3, 0.8), seed=17)
        est = sum(travel_of(h) for h in plan.hops)
        sim = sum(p.travel for p in preds)
        rows.append((label, plan, preds, est, sim, wall))
    for label, plan, preds, est, sim, wall in rows:
        print(f"\n{label}: {plan.n_hops} hops, total delta-v {plan.total_dv * 100:.3f} cm/s, predicted travel "
              f"{est:.2f} m, settled travel {sim:.2f} m ({wall:.1f} s to plan)")
        print(f"  {'hop':>3s} {'tof [s]':>8s} {'dv [cm/s]':>9s} {'land [cm/s]':>11s} {'angle [deg]':>11s} "
              f"{'contacts':>8s} {'travel [m]':>10s} {'estimate [m]':>12s} {'spread 1s [m]':>13s}")
        for i, (h, p) in enumerate(zip(plan.hops, preds, strict=True)):
            print(f"  {i:3d} {h.tof:8.0f} {h.delta_v * 100:9.3f} {p.landing_speed * 100:11.3f} "
                  f"{np.degrees(p.landing_angle):11.1f} {p.n_contacts:8d} {p.travel:10.2f} {p.estimate:12.2f} "
                  f"{p.spread[0]:13.2f}")
    (_, a, _, ea_, sa, _), (_, b, _, eb, sb, _) = rows
    print(f"\ntrade-off: the penalty costs {(b.total_dv - a.total_dv) * 100:+.3f} cm/s of delta-v and changes the "
          f"predicted travel by {eb - ea_:+.2f} m, the settled travel by {sb - sa:+.2f} m")


if __name__ == "__main__":
    ap = example_parser(__doc__, "1k model, smaller EA", out=None)
    ap.add_argument("--weight", type=float, default=3e-3, help="penalty weight [m/s per m of travel]")
    ap.add_argument("--mc", type=int, default=0, help="Monte Carlo samples per hop for the rest-point spread")
    a = ap.parse_args()
    main(a.quick, a.weight, a.mc)
