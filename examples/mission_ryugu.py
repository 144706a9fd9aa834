"""Ryugu (Hayabusa2's MINERVA-II / MASCOT target): a 1 h hop, its shift under solar radiation pressure, a short plan.

On the JAXA SHAPE_SFM_49k model from the catalogue (``bodies.load("ryugu")``: 1190 kg/m^3, 7.63262 h). The hop
is solved with the exact polyhedral field, then re-flown with the solar radiation pressure on a 1 kg rover of
0.01 m^2 (absorbing and fully reflecting, the Sun in the equatorial plane, shadowed by Ryugu): the shift of
its touchdown point tells whether a mission needs SRP. Then a short RRT plan over ~150 m.

    python examples/mission_ryugu.py --out out/missions           # full
    python examples/mission_ryugu.py --out out/missions --quick    # shorter plan (CI)
"""

from __future__ import annotations

import time

import numpy as np
from _mission_common import (
    escape_report,
    example_parser,
    finish_plan_figure,
    hop_panel,
    load_or_exit,
    plot_arc,
    short_plan,
    surface_point,
)

import hopopt
from hopopt.dynamics import propagate
from hopopt.dynamics.forces import SolarRadiationPressure

ROVER_MASS, ROVER_AREA = 1.0, 0.01  # kg, m^2
SUN = np.array([1.0, 0.0, 0.0])  # in Ryugu's equatorial plane (obliquity ~172 deg: the Sun stays near it)
DISTANCE_AU = 0.99  # Ryugu at arrival


def srp_shift(body, hop, reflectivity: float):
    srp = SolarRadiationPressure.for_body(body, ROVER_AREA / ROVER_MASS, reflectivity, SUN, distance_au=DISTANCE_AU)
    t0 = time.perf_counter()
    tr = propagate(body, hop.r0, hop.v0, hop.tof, disturbance=srp, rtol=1e-10)
    shift = tr.final_state[:3] - propagate(body, hop.r0, hop.v0, hop.tof, rtol=1e-10).final_state[:3]
    # where it actually touches down (the surface crossing), against the hop's target
    land = propagate(body, hop.r0, hop.v0, 1.5 * hop.tof, disturbance=srp, rtol=1e-10, stop_at_impact=True)
    nominal = propagate(body, hop.r0, hop.v0, 1.5 * hop.tof, rtol=1e-10, stop_at_impact=True)
    return srp, tr, shift, (land, nominal), time.perf_counter() - t0


def main(argv=None):
    import matplotlib.pyplot as plt

    ap = example_parser(__doc__, "shorter plan (CI)", out="out/missions")
    ap.add_argument("--seed", type=int, default=1)
    a = ap.parse_args(argv)
    body = load_or_exit("ryugu")
    print(body, f"mass {body.mass:.4g} kg")
    r0 = surface_point(body, [1.0, 0.0, 0.3])
    rf = surface_point(body, [1.0, 0.2, 0.25])
    hop = hopopt.solve_hop(body, r0, rf, 3600.0)
    print(f"hop {np.linalg.norm(rf - r0):.1f} m in 1 h: {hop.message}; {escape_report(body, hop)}")
    arcs = []
    for refl in (0.0, 1.0):
        srp, tr, shift, (land, nominal), dt = srp_shift(body, hop, refl)
        touch = (f"touchdown moved by {np.linalg.norm(land.impact_point - nominal.impact_point) * 100:.1f} cm, "
                 f"{nominal.impact_time - land.impact_time:+.1f} s earlier"
                 if land.impact_point is not None and nominal.impact_point is not None else "no touchdown found")
        print(f"SRP on a {ROVER_MASS:g} kg, {ROVER_AREA:g} m^2 rover, reflectivity {refl:g} "
              f"(|a| = {srp.magnitude:.3g} m/s^2 in sunlight, shadowed by Ryugu): position after 1 h shifted by "
              f"{np.linalg.norm(shift) * 100:.1f} cm {np.round(shift * 100, 1).tolist()} cm; {touch} ({dt:.1f} s)")
        arcs.append((refl, tr))
    start, goal = surface_point(body, [1.0, -0.15, 0.2]), surface_point(body, [1.0, 0.12, 0.1])
    plan = short_plan(body, start, goal, 60.0, a.seed, 100 if a.quick else 300)
    fig = plt.figure(figsize=(12, 5.5))
    ax, loc = hop_panel(fig, body, hop)
    plot_arc(ax, loc, hop.states, "C0", lw=2, label="1 h hop")
    for refl, tr in arcs:
        plot_arc(ax, loc, tr.states, "--", lw=1, label=f"with SRP, reflectivity {refl:g}")
    ax.set_title(f"Ryugu: a {np.linalg.norm(rf - r0):.0f} m hop in 1 h")
    ax.legend(fontsize=7, loc="upper left")
    finish_plan_figure(fig, body, plan, start, goal, a.out / "mission_ryugu.png")
    return 0 if hop.success and plan.success else 1


if __name__ == "__main__":
    raise SystemExit(main())
