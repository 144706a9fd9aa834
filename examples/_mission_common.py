"""Shared helpers of the mission examples (mission_ryugu.py, mission_67p.py, mission_dimorphos.py)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from _quick import add_quick  # noqa: E402
from mpl_toolkits.mplot3d.art3d import Poly3DCollection  # noqa: E402

from hopopt import bodies  # noqa: E402
from hopopt.escape import launch_speed_limit  # noqa: E402


def example_parser(doc: str, quick_help: str, out: str | None = "examples/out") -> argparse.ArgumentParser:
    """The examples' command line: the docstring's first line as description, ``--quick`` (CI mode, ``quick_help``
    says what it shortens) and ``--out`` (the figure folder, default ``out``; None: no ``--out``)."""
    ap = argparse.ArgumentParser(description=doc.splitlines()[0])
    add_quick(ap, quick_help)
    if out is not None:
        ap.add_argument("--out", type=Path, default=Path(out))
    return ap


def load_or_exit(name: str, **kw):
    """The catalogue body, or exit 0 with the catalogue's message when its file is absent (nothing to show)."""
    try:
        return bodies.load(name, **kw)
    except FileNotFoundError as exc:
        print(f"skipped: {exc}")
        sys.exit(0)


def surface_point(body, direction) -> np.ndarray:
    """The surface point seen from far along ``direction`` (closest point to 3 radii out)."""
    d = np.asarray(direction, dtype=float)
    return body.closest_point(3.0 * body.radius * d / np.linalg.norm(d))[0]


def escape_report(body, hop) -> str:
    """The launch speed against the paper's and the rotating-frame limit in the launch direction."""
    d = hop.v0 / np.linalg.norm(hop.v0)
    paper = launch_speed_limit(body, hop.r0, criterion="paper")
    rot = launch_speed_limit(body, hop.r0, d, "rotating")
    return (f"|v0| = {np.linalg.norm(hop.v0) * 100:.2f} cm/s; escape limit along it: rotating {rot * 100:.2f} cm/s, "
            f"paper {paper * 100:.2f} cm/s")


def site_frame(points):
    """A local frame at the site of ``points``: returns ``to_local(x)`` mapping body-frame points (n, 3) [m]
    to (east, north, up) [m] about the site's centre (up: away from the body's centre)."""
    p = np.asarray(points, dtype=float)
    c = (p.min(0) + p.max(0)) / 2
    up = c / np.linalg.norm(c)
    east = np.cross([0.0, 0.0, 1.0], up)
    east = east / np.linalg.norm(east) if np.linalg.norm(east) > 1e-9 else np.array([1.0, 0.0, 0.0])
    north = np.cross(up, east)
    basis = np.stack([east, north, up])
    return lambda x: (np.asarray(x, dtype=float) - c) @ basis.T


def draw_site(ax, body, points, to_local, pad=0.5, max_faces=12000):
    """The facets around ``points`` in the local (east, north, up) frame, with equal axes."""
    q = to_local(points)
    lo, hi = q.min(0), q.max(0)
    c, s = (lo + hi) / 2, max((hi - lo).max() / 2 * (1 + pad), 5.0)
    mesh = body.mesh
    cen = to_local(mesh.triangles_center)
    keep = np.nonzero((np.abs(cen[:, :2] - c[:2]) <= s).all(1) & (np.abs(cen[:, 2] - c[2]) <= 2 * s))[0]
    if len(keep) > max_faces:
        keep = keep[np.argsort(np.linalg.norm(cen[keep] - c, axis=1))[:max_faces]]
    tri = to_local(mesh.triangles[keep].reshape(-1, 3)).reshape(-1, 3, 3)
    nrm = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    nrm /= np.linalg.norm(nrm, axis=1)[:, None]
    shade = 0.3 + 0.6 * np.clip(nrm @ np.array([0.3, -0.4, 0.87]), 0, 1)
    ax.add_collection3d(Poly3DCollection(tri, facecolors=plt.cm.gray(shade), edgecolor="none", alpha=0.5))
    ax.set(xlim=(c[0] - s, c[0] + s), ylim=(c[1] - s, c[1] + s), zlim=(c[2] - s, c[2] + s),
           xlabel="east [m]", ylabel="north [m]", zlabel="up [m]")
    ax.view_init(elev=20.0, azim=-70.0)


def plot_arc(ax, to_local, states, *args, **kw):
    ax.plot(*to_local(np.asarray(states)[:, :3]).T, *args, **kw)


def short_plan(body, start, goal, max_hop: float, seed: int, iterations: int):
    """An RRT plan ``start`` -> ``goal`` (hops <= ``max_hop`` [m]), its message and table printed."""
    import hopopt

    print(f"plan over {np.linalg.norm(goal - start):.0f} m, hops <= {max_hop:g} m")
    plan = hopopt.plan_path(body, start, goal, max_hop=max_hop, method="rrt", seed=seed,
                            search={"iterations": iterations})
    print(plan.message)
    if plan.hops:
        print(plan.table())
    return plan


def hop_panel(fig, body, hop):
    """The figure's left panel: 3-D axes at ``hop``'s site with the site drawn; (axes, to_local)."""
    ax = fig.add_subplot(121, projection="3d")
    loc = site_frame(hop.states[:, :3])
    draw_site(ax, body, hop.states[:, :3], loc)
    return ax, loc


def draw_plan_panel(ax, body, hops, points, title: str, colors=None) -> None:
    """A plan's panel: the site around its hops (around ``points`` without hops), each hop's arc, the plan's
    ``points`` (n, 3) [m] as markers (``colors`` one per point, default black) and ``title``."""
    pts = np.vstack([h.states[:, :3] for h in hops] or [np.stack(points)])
    loc = site_frame(pts)
    draw_site(ax, body, pts, loc)
    for h in hops:
        plot_arc(ax, loc, h.states, lw=1.5)
    ax.scatter(*loc(np.stack(points)).T, c="k" if colors is None else colors, s=12 if colors is None else 25)
    ax.set_title(title)


def finish_plan_figure(fig, body, plan, start, goal, path: Path) -> None:
    """The right panel (an RRT ``plan`` from ``start``, green, to ``goal``, red) and the figure saved to ``path``."""
    draw_plan_panel(fig.add_subplot(122, projection="3d"), body, plan.hops, [start, goal],
                    f"RRT plan: {plan.n_hops} hops, sum |v0| {plan.total_dv * 100:.1f} cm/s", colors=["g", "r"])
    save(fig, path)


def save(fig, path: Path) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    print(f"wrote {path}")


def nearby(body, p, east: float, north: float) -> np.ndarray:
    """The surface point about ``east``, ``north`` [m] from the surface point ``p`` (local horizontal at p)."""
    p = np.asarray(p, dtype=float)
    up = p / np.linalg.norm(p)
    e = np.cross([0.0, 0.0, 1.0], up)
    e = e / np.linalg.norm(e) if np.linalg.norm(e) > 1e-9 else np.array([1.0, 0.0, 0.0])
    n = np.cross(up, e)
    return body.closest_point(p + east * e + north * n + 0.25 * np.hypot(east, north) * up)[0]
