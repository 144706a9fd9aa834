"""Philae-like touchdown on comet 67P: ~1 m/s arrival, 0.38 m/s rebound, a long flight, rest.

Published (Biele et al. 2015, Science 349, aaa9816; shared data README): first touchdown at Agilkia at
~1 m/s, rebound at ~0.38 m/s, a flight of ~1 h 50 min over ~1 km, a second touchdown, a short hop at
~3 cm/s, rest at Abydos.

Assumptions (stated): the model is a re-mesh of an early NAVCAM shape (not the ESA model; its frame's
longitudes are its own), so the touchdown site is *a* site on the head lobe (the +x end of the model at
mid latitude), not Agilkia. The arrival is 1.0 m/s at 20 deg from the local normal and, to show the
sensitivity, along it. The first contact's e_n is solved so that, with little friction (mu = 0.05), the
rebound is the published 0.38 m/s (Philae's damper dissipated most of the normal speed, its harpoons did
not fire); the later contacts use e_n = 0.3, mu = 0.6 (per-facet parameters: the first-contact values on
the facets within 30 m of the site). Rest when a rebound's apex is below 10 cm (10 % of the 1 m lander).

Run: ``python examples/touchdown_philae_67p.py [--out DIR]``
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
from _mission_common import example_parser, load_or_exit  # noqa: E402
from scipy.optimize import brentq

from hopopt.touchdown import ContactModel, impulse, settle

PUBLISHED = {"touchdown speed [m/s]": 1.0, "rebound speed [m/s]": 0.38, "first flight [min]": 110.0,
             "first flight distance [m]": 1000.0, "second hop speed [m/s]": 0.03}


def head_site(body) -> tuple[np.ndarray, int]:
    """A head-lobe surface point: the ray from the centre of mass towards (+x, +z) at 30 deg latitude."""
    d = np.array([np.cos(np.radians(30.0)), 0.0, np.sin(np.radians(30.0))])
    locs, _, tri = body.mesh.ray.intersects_location(body.center_of_mass[None], d[None])
    k = int(np.argmax((locs - body.center_of_mass) @ d))
    return locs[k], int(tri[k])


def run(body, p, n, angle_deg: float, out: Path) -> None:
    """One touchdown arriving at 1 m/s ``angle_deg`` off the normal; prints the comparison table."""
    tang = np.cross(n, [0.0, 0.0, 1.0])
    tang /= np.linalg.norm(tang)
    a = np.radians(angle_deg)
    v_arr = PUBLISHED["touchdown speed [m/s]"] * (-np.cos(a) * n + np.sin(a) * tang)
    near = np.linalg.norm(body.mesh.triangles_center - p, axis=1) < 30.0
    mu1 = 0.05

    def rebound(e):
        return float(np.linalg.norm(impulse(v_arr, n, e, mu1, 0.0)[0])) - PUBLISHED["rebound speed [m/s]"]
    e1 = brentq(rebound, 0.0, 1.0)
    print(f"\n--- arrival {angle_deg:g} deg off the normal: first-contact e_n = {e1:.3f} (mu = {mu1:g}) gives the "
          f"published {PUBLISHED['rebound speed [m/s]']:g} m/s rebound (an input, not a prediction)")
    contact = ContactModel(e_n=np.where(near, e1, 0.3), mu=np.where(near, mu1, 0.6), rest_height=0.1)
    start = p - 2.0 * v_arr  # 2 s before the touchdown, so the arc arrives at ~1 m/s
    t0 = time.perf_counter()
    res = settle(body, start, v_arr, contact=contact, max_time=3 * 86400.0)
    wall = time.perf_counter() - t0
    print(f"settle: {res.message}  [{wall:.1f} s wall, {res.gravity_evaluations} field evaluations]")
    cs = res.contacts
    if len(cs) < 2:
        print(f"only {len(cs)} contact(s): {res.status}")
        return
    c1, c2 = cs[0], cs[1]
    rows = [("touchdown speed [m/s]", c1.speed_in), ("rebound speed [m/s]", c1.speed_out),
            ("first flight [min]", (c2.time - c1.time) / 60.0),
            ("first flight distance [m]", float(np.linalg.norm(c2.point - c1.point))),
            ("second hop speed [m/s]", c2.speed_out)]
    print(f"{'quantity':28s} {'published':>10s} {'hopopt':>10s}")
    for name, ours in rows:
        print(f"{name:28s} {PUBLISHED[name]:10.4g} {ours:10.4g}")
    print(f"rebound {np.degrees(c1.angle_out):.0f} deg off the normal; contacts: {len(cs)}; speeds in/out [m/s]: "
          + "; ".join(f"{c.speed_in:.3f}/{c.speed_out:.3f}" for c in cs[:6]) + (" ..." if len(cs) > 6 else ""))
    if res.success:
        print(f"rest {np.linalg.norm(res.rest_point - c1.point):.0f} m from the first touchdown, "
              f"{(res.rest_time - c1.time) / 3600:.2f} h after it (path {res.path_length:.0f} m)")
    res.plot(body, path=out / f"touchdown_philae_67p_{angle_deg:g}deg.png",
             title=f"Philae-like touchdown on 67P (arrival {angle_deg:g} deg off the normal)")


def main(out: Path) -> None:
    out.mkdir(parents=True, exist_ok=True)
    body = load_or_exit("67p", check_self_intersection=False)
    p, f = head_site(body)
    n = body.mesh.face_normals[f]
    print(f"67P ({len(body.mesh.faces)} facets, exact field, GM {body.gm:.1f} m^3/s^2, period "
          f"{body.rotation_period / 3600:.4g} h); escape speed at the site {body.escape_speed(p):.3f} m/s")
    for angle in (20.0, 0.0):
        run(body, p, n, angle, out)
    print(f"\nfigures in {out}")


if __name__ == "__main__":
    main(example_parser(__doc__, "the same run (accepted for symmetry with the other examples)").parse_args().out)
