"""Comet 67P (Rosetta's Philae): a hop near Agilkia-like terrain and a short plan on the re-meshed NAVCAM model.

On the catalogue's 67P (``bodies.load("comet_67p", match_mass=True)``: the model encloses 2.9 % more than the
published 18.8 km^3, so its density is set for the published 9.982e12 kg; 12.4043 h). Philae's second arc
after its first touchdown flew ~1 km in ~1 h 50 min at ~0.38 m/s; here: a 1 h hop over ~200 m, its escape
margins with both criteria, and an RRT plan of hops <= 100 m.

    python examples/mission_67p.py --out out/missions
    python examples/mission_67p.py --out out/missions --quick     # shorter plan search (CI)
"""

from __future__ import annotations

import numpy as np
from _mission_common import (
    escape_report,
    example_parser,
    finish_plan_figure,
    hop_panel,
    load_or_exit,
    nearby,
    plot_arc,
    short_plan,
    surface_point,
)

import hopopt


def main(argv=None):
    import matplotlib.pyplot as plt

    ap = example_parser(__doc__, "shorter plan search (CI)", out="out/missions")
    ap.add_argument("--seed", type=int, default=1)
    a = ap.parse_args(argv)
    body = load_or_exit("comet_67p", match_mass=True)
    print(body, f"mass {body.mass:.4g} kg")
    r0 = surface_point(body, [0.3, 1.0, 0.4])
    rf = nearby(body, r0, 150.0, 120.0)
    hop = hopopt.solve_hop(body, r0, rf, 3600.0)
    print(f"hop {np.linalg.norm(rf - r0):.1f} m in 1 h: {hop.message}; {escape_report(body, hop)}")
    start = nearby(body, r0, -100.0, 0.0)
    goal = nearby(body, start, 180.0, -40.0)
    plan = short_plan(body, start, goal, 100.0, a.seed, 200 if a.quick else 400)
    fig = plt.figure(figsize=(12, 5.5))
    ax, loc = hop_panel(fig, body, hop)
    plot_arc(ax, loc, hop.states, "C0", lw=2)
    ax.set_title(f"67P: a {np.linalg.norm(rf - r0):.0f} m hop in 1 h, |v0| {np.linalg.norm(hop.v0) * 100:.1f} cm/s")
    finish_plan_figure(fig, body, plan, start, goal, a.out / "mission_67p.png")
    return 0 if hop.success and plan.success else 1


if __name__ == "__main__":
    raise SystemExit(main())
