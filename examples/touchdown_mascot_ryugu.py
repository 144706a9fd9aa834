"""MASCOT-like release over Ryugu: fall from ~41 m, bounces, rest; numbers next to the published ones.

Published (Scholten et al. 2019, A&A 632, L5; shared data README): released from ~41 m on 2018-10-03,
fell ~350 s, then bounced for ~663 s with four intermediate contacts over ~17 m before settling.

Assumptions (stated, not published inputs): the release site is at latitude -22 deg, longitude 317 deg in
the model frame (MASCOT's region is southern; the frame's longitude origin is the model's own, so
this is *a* southern mid-latitude site, not the real MA-9 site); the release velocity is along the local
inward normal with the speed that makes a free fall in the local effective gravity last 350 s (the
published fall time is used to set it, so it is an input here, not a prediction); contact e_n = 0.4,
mu = 0.3, rest when a rebound's apex is below 3 cm (10 % of the 0.3 m rover). A small Monte Carlo over
e_n in [0.2, 0.6] and mu in [0.1, 0.6] (fast field) shows how much the bounce statistics depend on them.

Run: ``python examples/touchdown_mascot_ryugu.py [--quick] [--out DIR]``
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
from _mission_common import example_parser, load_or_exit  # noqa: E402

from hopopt.touchdown import ContactModel, monte_carlo, settle

PUBLISHED = {"release height [m]": 41.0, "fall [s]": 350.0, "bouncing [s]": 663.0,
             "intermediate contacts": 4, "first contact -> rest [m]": 17.0}


def site(body, lat_deg: float, lon_deg: float) -> tuple[np.ndarray, int]:
    """Surface point and facet where the ray from the centre of mass at (lat, lon) leaves the mesh."""
    la, lo = np.radians(lat_deg), np.radians(lon_deg)
    d = np.array([np.cos(la) * np.cos(lo), np.cos(la) * np.sin(lo), np.sin(la)])
    locs, _, tri = body.mesh.ray.intersects_location(body.center_of_mass[None], d[None])
    k = int(np.argmax((locs - body.center_of_mass) @ d))
    return locs[k], int(tri[k])


def main(fast: bool, out: Path) -> None:
    out.mkdir(parents=True, exist_ok=True)
    body = load_or_exit("ryugu", check_self_intersection=False)
    p, f = site(body, -22.0, 317.0)
    n = body.mesh.face_normals[f]
    w2 = body.spin_rate ** 2
    g = body.acceleration(p) + w2 * np.array([p[0], p[1], 0.0])
    g_n = -float(g @ n)
    h, t_fall = PUBLISHED["release height [m]"], PUBLISHED["fall [s]"]
    v_rel = (h - 0.5 * g_n * t_fall ** 2) / t_fall
    contact = ContactModel(e_n=0.4, mu=0.3, rest_height=0.03)
    t0 = time.perf_counter()
    res = settle(body, p + h * n, -v_rel * n, contact=contact)
    wall = time.perf_counter() - t0
    print(f"Ryugu ({len(body.mesh.faces)} facets, exact field), site lat -22 lon 317 deg, g_n {g_n:.3e} m/s^2, "
          f"release {h:g} m at {v_rel * 100:.2f} cm/s downward (set for a {t_fall:g} s fall in uniform g_n)")
    print(f"settle: {res.message}  [{wall:.1f} s wall, {res.gravity_evaluations} field evaluations]")
    fc = res.first_contact
    if fc is None:
        print("no contact: nothing to compare")
        return
    bounce = res.rest_time - fc.time
    rows = [("release height [m]", h, h), ("fall [s]", PUBLISHED["fall [s]"], fc.time),
            ("bouncing [s]", PUBLISHED["bouncing [s]"], bounce),
            ("intermediate contacts", PUBLISHED["intermediate contacts"], res.n_contacts - 1),
            ("first contact -> rest [m]", PUBLISHED["first contact -> rest [m]"], res.travel)]
    print(f"\n{'quantity':28s} {'published':>10s} {'hopopt':>10s}")
    for name, pub, ours in rows:
        print(f"{name:28s} {pub:10.4g} {ours:10.4g}")
    print(f"first contact {fc.speed_in * 100:.2f} cm/s at {np.degrees(fc.angle_in):.1f} deg from the normal; "
          f"rebound speeds [cm/s]: {', '.join(f'{c.speed_out * 100:.2f}' for c in res.contacts)}")
    print(f"tail of sub-3-cm bounces {res.tail_time:.1f} s, sliding {res.slide_time:.1f} s over "
          f"{res.slide_distance:.3f} m; path length {res.path_length:.2f} m")
    res.plot(body, path=out / "touchdown_mascot_ryugu.png", title="MASCOT-like release on Ryugu")
    n_mc = 6 if fast else 24
    mc = monte_carlo(body.fast, p + h * n, -v_rel * n, contact=contact, e_n_range=(0.2, 0.6), mu_range=(0.1, 0.6),
                     speed_sigma=0.05, angle_sigma=np.radians(2.0), n_samples=n_mc, seed=2018)
    ok = mc.rested
    bt = mc.rest_times[ok] - mc.first_times[ok]
    trav = np.linalg.norm(mc.rest_points[ok] - mc.first_points[ok], axis=1)
    print(f"\nMonte Carlo ({n_mc} samples, fast field; e_n U(0.2, 0.6), mu U(0.1, 0.6), 5 % speed, 2 deg pointing): "
          f"{mc.message}")
    if ok.any():
        print(f"  bouncing time [s]: median {np.median(bt):.0f} (range {bt.min():.0f}-{bt.max():.0f}); intermediate "
              f"contacts median {np.median(mc.n_contacts[ok] - 1):.0f} (range {mc.n_contacts[ok].min() - 1}-"
              f"{mc.n_contacts[ok].max() - 1}); first contact -> rest [m] median {np.median(trav):.1f} "
              f"(range {trav.min():.1f}-{trav.max():.1f})")
    mc.plot_density(body, path=out / "touchdown_mascot_ryugu_density.png", title="MASCOT-like rest points")
    print(f"\nfigures in {out}")


if __name__ == "__main__":
    a = example_parser(__doc__, "fewer Monte Carlo samples").parse_args()
    main(a.quick, a.out)
