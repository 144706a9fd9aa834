"""Figures of a bounce sequence and of rest-point scatter (matplotlib, Agg-safe)."""

from __future__ import annotations

import numpy as np


def _local_patch(body, points: np.ndarray, margin: float, max_faces: int = 4000):
    """Facets (k, 3, 3) [m] whose centroids lie within ``margin`` of the points' bounding box."""
    lo, hi = points.min(0) - margin, points.max(0) + margin
    c = body.mesh.triangles_center
    sel = np.nonzero(((c >= lo) & (c <= hi)).all(axis=1))[0]
    if len(sel) > max_faces:
        d = np.linalg.norm(c[sel] - points.mean(0), axis=1)
        sel = sel[np.argsort(d)[:max_faces]]
    return body.mesh.triangles[sel], body.mesh.face_normals[sel]


def plot_settle(result, body, *, path=None, title: str | None = None, n_per_arc: int = 150,
                margin: float | None = None):
    """Two panels: the 3-D path over the local surface with contact markers, and height above the surface vs time.

    Parameters
    ----------
    result : SettleResult
    body : Body
    path : str or Path, optional
        Save the figure there (png/pdf/svg).
    title : str, optional
    n_per_arc : int
        Samples per ballistic arc.
    margin : float [m], optional
        Surface drawn around the path (default: half the path's extent, at least 5 m).

    Returns
    -------
    matplotlib.figure.Figure
    """
    import matplotlib.pyplot as plt
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection

    t, p = result.sample(n_per_arc)
    h = body.signed_height(p)
    fig = plt.figure(figsize=(12, 5))
    ax = fig.add_subplot(1, 2, 1, projection="3d")
    ext = float(np.ptp(p, axis=0).max())
    tri, nrm = _local_patch(body, p, margin if margin is not None else max(0.5 * ext, 5.0))
    light = np.array([0.4, -0.6, 0.7]) / np.linalg.norm([0.4, -0.6, 0.7])
    shade = 0.35 + 0.65 * np.clip(nrm @ light, 0, 1)
    colors = np.c_[shade[:, None] * [0.78, 0.76, 0.72], np.full(len(shade), 0.55)]
    ax.add_collection3d(Poly3DCollection(tri, facecolors=colors, edgecolor="none"))
    ax.plot(*p.T, color="tab:red", lw=1.2, label="path")
    if result.contacts:
        cp = np.array([c.point for c in result.contacts])
        ax.scatter(*cp.T, color="tab:blue", s=18, label=f"contacts ({len(cp)})", depthshade=False)
    if result.success:
        ax.scatter(*result.rest_point, color="k", marker="*", s=80, label="rest", depthshade=False)
    allp = np.vstack([p, tri.reshape(-1, 3)]) if len(tri) else p
    c = 0.5 * (allp.min(0) + allp.max(0))
    r = 0.5 * float(np.ptp(p, axis=0).max()) * 1.3 + 1e-9
    ax.set(xlim=(c[0] - r, c[0] + r), ylim=(c[1] - r, c[1] + r), zlim=(c[2] - r, c[2] + r),
           xlabel="x [m]", ylabel="y [m]", zlabel="z [m]")
    ax.legend(loc="upper left", fontsize=8)
    ax2 = fig.add_subplot(1, 2, 2)
    ax2.plot(t - result.t0, h, color="tab:red", lw=1.0)
    for ci in result.contacts:
        ax2.axvline(ci.time - result.t0, color="tab:blue", lw=0.5, alpha=0.5)
    if result.success:
        ax2.axvline(result.rest_time - result.t0, color="k", lw=1.0, ls="--", label="rest")
        ax2.legend(fontsize=8)
    ax2.set(xlabel="time since start [s]", ylabel="height above surface [m]",
            title=f"{result.n_contacts} contacts, status {result.status}")
    return _finish(fig, title, path)


def plot_rest_density(mc, body, *, path=None, bins=(120, 60), title: str | None = None, zoom: bool = True):
    """Rest points (and first contacts) on a longitude/latitude map, coloured by density.

    Parameters
    ----------
    mc : TouchdownMonteCarlo
    body : Body
    path : str or Path, optional
    bins : (int, int)
        Longitude and latitude bins of the global density map.
    zoom : bool
        Also draw a panel zoomed on the scatter in the tangent plane of the nominal rest point [m].

    Returns
    -------
    matplotlib.figure.Figure
    """
    import matplotlib.pyplot as plt

    from .uncertainty import surface_lonlat

    dens, xe, ye = mc.density_map(body, bins)
    fig, axes = plt.subplots(1, 2 if zoom else 1, figsize=(12 if zoom else 7, 4.5), squeeze=False)
    ax = axes[0, 0]
    im = ax.pcolormesh(np.degrees(xe), np.degrees(ye), np.ma.masked_equal(dens, 0), cmap="magma_r", shading="flat")
    fig.colorbar(im, ax=ax, label="rest-point density [1/rad$^2$]")
    ok = np.isfinite(mc.first_points).all(1)
    if ok.any():
        lon, lat = surface_lonlat(body, mc.first_points[ok])
        ax.plot(np.degrees(lon), np.degrees(lat), ".", ms=2, color="tab:blue", alpha=0.4, label="first contacts")
        ax.legend(fontsize=8)
    ax.set(xlabel="longitude [deg]", ylabel="latitude [deg]", xlim=(-180, 180), ylim=(-90, 90))
    if zoom:
        ax2 = axes[0, 1]
        if np.isfinite(mc.rest_offsets).any():
            ax2.hexbin(*mc.rest_offsets[mc.rested].T, gridsize=30, cmap="magma_r", mincnt=1)
        if np.isfinite(mc.first_offsets).any():
            fo = (mc.first_points[ok] - mc.nominal.rest_point) @ mc.rest_basis.T if mc.nominal.success else None
            if fo is not None:
                ax2.plot(*fo.T, ".", ms=2, color="tab:blue", alpha=0.4, label="first contacts")
        ax2.plot(0, 0, "k*", ms=10, label="nominal rest")
        ax2.set(xlabel="downrange [m]", ylabel="crossrange [m]", aspect="equal",
                title=f"rest points: {int(mc.rested.sum())} of {mc.n_samples}")
        ax2.legend(fontsize=8)
    return _finish(fig, title, path)


def _finish(fig, title, path):
    """Title, layout and (when ``path`` is given) save at 120 dpi; returns ``fig``."""
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    if path is not None:
        fig.savefig(path, dpi=120)
    return fig
