"""Dimorphos under Didymos (Hera's cubesats): a hop and a short plan in the frame of the mutual orbit.

``bodies.didymos_system()`` puts the frame on Dimorphos, rotating with the circular synchronous orbit
(11.921473 h, pre-DART) with Didymos 1189 m away along +x; Didymos's pull minus its pull on Dimorphos's centre
is one more force (a point mass, or with ``--extended`` its own field spinning at 2.26 h). The same hop is solved
with and without Didymos; the lone-body launch, flown under Didymos, misses. The plan: hops through two
waypoints by ``plan_path`` with ``search={"disturbance": system.forces}`` (searched, solved and verified
under Didymos). Touchdown: the hop's bounces and rest point by ``hop.settle(contact, disturbance=system.forces)``,
against the same launch settled without Didymos.

    python examples/mission_dimorphos.py --out out/missions
    python examples/mission_dimorphos.py --out out/missions --quick   # no extended-primary hop (CI)
"""

from __future__ import annotations

import sys
import time

import numpy as np
from _mission_common import (
    draw_plan_panel,
    draw_site,
    escape_report,
    example_parser,
    nearby,
    plot_arc,
    save,
    site_frame,
)

import hopopt
from hopopt import bodies
from hopopt.dynamics import propagate
from hopopt.touchdown import ContactModel

TOF = 1800.0  # s


def main(argv=None):
    import matplotlib.pyplot as plt

    ap = example_parser(__doc__, "skip the extended-primary hop (CI)", out="out/missions")
    a = ap.parse_args(argv)
    try:
        system = bodies.didymos_system(primary="point_mass")
    except FileNotFoundError as exc:
        print(f"skipped: {exc}")
        sys.exit(0)
    b = system.secondary
    print(f"{b}; Didymos {system.primary.mass:.3g} kg at {system.separation:.1f} m, mu = {system.mass_ratio:.5f}")
    r0 = b.closest_point(np.array([0.0, 200.0, 0.0]))[0]
    rf = b.closest_point(np.array([-150.0, 150.0, 40.0]))[0]
    hop = hopopt.solve_hop(b, r0, rf, TOF, disturbance=system.forces)
    alone = hopopt.solve_hop(b, r0, rf, TOF)
    miss = propagate(b, r0, alone.v0, TOF, disturbance=system.forces)
    dv = np.linalg.norm(hop.v0 - alone.v0)
    print(f"hop {np.linalg.norm(rf - r0):.1f} m in {TOF / 60:.0f} min under Didymos: {hop.message}; "
          f"{escape_report(b, hop)} (Dimorphos alone)")
    print(f"  without Didymos: |v0| = {np.linalg.norm(alone.v0) * 100:.2f} cm/s, |dv0| = {dv * 100:.3f} cm/s "
          f"({100 * dv / np.linalg.norm(alone.v0):.1f} %); flown under Didymos it misses by "
          f"{np.linalg.norm(miss.final_state[:3] - rf):.2f} m")
    contact = ContactModel(e_n=0.3, mu=0.6)  # a regolith-like contact (e_n, mu of the touchdown examples)
    rest = hop.settle(contact, disturbance=system.forces)  # bounces, sliding, rest: all under Didymos
    rest_alone = hop.settle(contact)
    print(f"  touchdown under Didymos: {rest.message}; first contact "
          f"{np.linalg.norm(rest.first_contact.point - rf) * 100:.2f} cm from the target")
    apart = np.linalg.norm(rest_alone.rest_point - rest.rest_point)
    off = np.linalg.norm(rest_alone.first_contact.point - rf)
    print(f"  the same launch settled without Didymos rests {apart:.1f} m away (first contact {off:.2f} m off "
          "the target)")
    if not a.quick:
        t0 = time.perf_counter()
        ext = bodies.didymos_system(primary="fast")
        h_ext = hopopt.solve_hop(ext.secondary, r0, rf, TOF, disturbance=ext.forces)
        print(f"  Didymos as its spinning polyhedral (fast) field: {h_ext.message}, |v0 - v0(point mass)| = "
              f"{np.linalg.norm(h_ext.v0 - hop.v0) * 1e3:.3f} mm/s ({time.perf_counter() - t0:.0f} s)")
    legs = [r0, nearby(b, r0, -30.0, 20.0), nearby(b, r0, -60.0, 45.0), nearby(b, r0, -80.0, 80.0)]
    # plan_path flies every stage (search, final solve, verification) under Didymos
    result = hopopt.plan_path(b, legs[0], legs[-1], waypoints=legs[1:-1], max_hop=50.0, method="rrt", seed=1,
                              search={"disturbance": system.forces})
    print(result.message)
    plan = result.hops
    for h in plan:
        flown = propagate(b, h.r0, h.v0, h.tof, disturbance=system.forces).final_state[:3]
        print(f"  plan hop {np.linalg.norm(h.rf - h.r0):5.1f} m in {h.tof / 60:.0f} min: |v0| = "
              f"{np.linalg.norm(h.v0) * 100:.2f} cm/s, re-flown under Didymos it misses by "
              f"{np.linalg.norm(flown - h.rf):.1e} m, without Didymos by {h.verify(b):.2f} m")
    total = sum(float(np.linalg.norm(h.v0)) for h in plan)
    print(f"plan: {len(plan)} hops, sum |v0| = {total * 100:.2f} cm/s, verified under Didymos: {result.success}")
    fig = plt.figure(figsize=(12, 5.5))
    ax = fig.add_subplot(121, projection="3d")
    site = np.vstack([hop.states[:, :3], miss.states[:, :3], *(r.rest_point[None] for r in (rest, rest_alone)
                                                                if r.success)])
    loc = site_frame(site)
    draw_site(ax, b, site, loc)
    plot_arc(ax, loc, hop.states, "C0", lw=2, label="solved under Didymos")
    plot_arc(ax, loc, alone.states, "C1", lw=1, label="solved without Didymos")
    plot_arc(ax, loc, miss.states, "C1--", lw=1, label="that launch flown under Didymos")
    for res, col, what in ((rest, "C0", "rest under Didymos"), (rest_alone, "C1", "rest without Didymos")):
        if res.success:
            t, p = res.sample(40)
            ax.plot(*loc(p[t >= res.first_contact.time]).T, col, lw=0.8, alpha=0.6)
            ax.scatter(*loc(res.rest_point[None]).T, c=col, marker="x", s=30, label=what)
    ax.set_title(f"Dimorphos: a {np.linalg.norm(rf - r0):.0f} m hop in {TOF / 60:.0f} min")
    ax.legend(fontsize=7, loc="upper left")
    draw_plan_panel(fig.add_subplot(122, projection="3d"), b, plan, legs,
                    f"{len(plan)} hops under Didymos, sum |v0| {total * 100:.1f} cm/s")
    save(fig, a.out / "mission_dimorphos.png")
    return 0 if hop.success and result.success and rest.success else 1


if __name__ == "__main__":
    raise SystemExit(main())
