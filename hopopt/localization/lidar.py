"""Simulated scanning 3D LiDAR: ray casting against a body's triangle mesh.

The sensor frame has +z along the scanner's spin axis ("up"), azimuth measured
from +x towards +y and elevation from the x-y plane towards +z. A beam with
azimuth ``phi`` and elevation ``theta`` points along
``(cos theta cos phi, cos theta sin phi, sin theta)``.
"""

from __future__ import annotations

import logging

import numpy as np
import trimesh

from .._validate import float_array, nonnegative, positive, real, vector3
from .._validate import seed as _seed

log = logging.getLogger(__name__)

_DEG = np.pi / 180.0
#: Default beam pattern (chosen by measurement in ``track_hop``: a 30 deg band 10-40 deg below the
#: horizon drifted metres over a hop on the 4k Itokawa mesh; 5-65 deg below it stayed at centimetres).
DEFAULT_FOV_V = 60.0 * _DEG
DEFAULT_ELEVATION = -35.0 * _DEG
DEFAULT_RESOLUTION = (1.0 * _DEG, 1.0 * _DEG)
#: Largest beam grid :class:`Lidar` accepts by default (directions 24 bytes/beam, a scan's ray casting
#: ~0.5 us/beam with Embree): 2,000,000 beams is 48 MB and ~1 s per scan, 90x the default grid.
MAX_BEAMS = 2_000_000


def _intersector(mesh: trimesh.Trimesh):
    """Embree intersector when embreex is installed, else trimesh's pure-Python one."""
    try:
        from trimesh.ray.ray_pyembree import RayMeshIntersector

        return RayMeshIntersector(mesh)
    except Exception:  # pragma: no cover - embreex is an optional extra
        log.info("embreex not available: falling back to trimesh's slow ray-triangle intersector")
        from trimesh.ray.ray_triangle import RayMeshIntersector

        return RayMeshIntersector(mesh)


def _resolution(value) -> np.ndarray:
    """``resolution`` as a (2,) float array [rad] of positive steps: one number (both axes) or two."""
    a = float_array(value, "resolution", "one or two angular steps [rad]",
                    "pass floats in radians (Lidar.from_deg takes degrees)")
    if a.shape not in ((), (2,)):
        raise ValueError(f"resolution must be one number or (azimuth step, elevation step) [rad], got shape "
                         f"{a.shape}")
    res = np.broadcast_to(a, (2,)).copy()
    for v, nm in zip(res, ("resolution[0] (azimuth)", "resolution[1] (elevation)"), strict=True):
        positive(v, nm, "rad")
    return res


class Lidar:
    """A scanning 3D LiDAR with a regular azimuth x elevation beam grid.

    Parameters
    ----------
    fov_h : float [rad]
        Horizontal (azimuth) field of view; ``2 pi`` (default) is a full turn.
    fov_v : float [rad]
        Vertical (elevation) field of view, default 60 deg.
    resolution : float or (2,) float [rad]
        Angular step between beams, ``(azimuth step, elevation step)``; a single
        number is used for both. Default (1 deg, 1 deg): 360 x 61 = 21,960 beams.
    max_range : float [m]
        Hits farther than this are dropped (default 150 m).
    range_noise : float [m]
        Standard deviation of the Gaussian noise added to each range along its
        beam (default 0.02 m). 0 gives exact ranges (up to Embree's float32).
    seed : int or numpy.random.Generator, optional
        Seed of the range noise; each :meth:`scan` draws fresh noise.
    elevation : float [rad]
        Elevation of the centre of the vertical field of view, default -35 deg
        (the beams look down and out, from -65 deg to -5 deg: the ground below for
        texture, the terrain near the horizon for the along-track constraint).
    min_range : float [m]
        Hits closer than this are dropped (default 0.05 m).
    max_beams : int
        Budget of the beam grid (default :data:`MAX_BEAMS`); a finer ``resolution`` raises
        ValueError before anything is allocated (``resolution=1e-4`` rad would be 6.6e8 beams).

    Notes
    -----
    Use :meth:`from_deg` to give angles in degrees. Rays that hit nothing within
    ``max_range`` are dropped, so a scan has ``k <= n_beams`` points.
    """

    def __init__(self, fov_h: float = 2 * np.pi, fov_v: float = DEFAULT_FOV_V,
                 resolution=DEFAULT_RESOLUTION, max_range: float = 150.0,
                 range_noise: float = 0.02, seed=None, *, elevation: float = DEFAULT_ELEVATION,
                 min_range: float = 0.05, max_beams: int = MAX_BEAMS):
        self.fov_h = positive(fov_h, "fov_h", "rad")
        if self.fov_h > 2 * np.pi + 1e-12:
            raise ValueError(f"fov_h must be <= 2 pi rad, got {fov_h!r}; pass the field of view in radians "
                             "(Lidar.from_deg takes degrees)")
        self.fov_v = positive(fov_v, "fov_v", "rad")
        if self.fov_v > np.pi:
            raise ValueError(f"fov_v must be <= pi rad, got {fov_v!r}; pass radians (Lidar.from_deg takes degrees)")
        self.resolution = _resolution(resolution)
        self.max_range = positive(max_range, "max_range", "m")
        self.min_range = nonnegative(min_range, "min_range", "m")
        if self.min_range >= self.max_range:
            raise ValueError(f"min_range must be in [0, max_range={self.max_range}) [m], got {min_range!r}")
        self.range_noise = nonnegative(range_noise, "range_noise", "m")
        self.elevation = real(elevation, "elevation", "rad")
        if abs(self.elevation) + self.fov_v / 2 > np.pi / 2 + 1e-12:
            raise ValueError(f"elevation {elevation!r} rad +- fov_v/2 leaves [-pi/2, pi/2]; reduce one of them")
        self.rng = _seed(seed)
        nh, nv = self._grid_size()
        if isinstance(max_beams, bool) or not isinstance(max_beams, (int, np.integer)) or max_beams < 1:
            raise ValueError(f"max_beams must be a positive integer, got {max_beams!r}")
        if nh * nv > max_beams:
            raise ValueError(f"resolution={np.round(self.resolution, 8).tolist()} rad gives {nh} x {nv} = {nh * nv:,} "
                             f"beams over fov {self.fov_h:.4g} x {self.fov_v:.4g} rad, more than "
                             f"max_beams={max_beams:,} ({nh * nv * 24 / 2**30:.3g} GiB of directions); use a "
                             "coarser resolution (radians; "
                             "Lidar.from_deg takes degrees) or raise max_beams")
        self.directions = self._beam_directions()
        self._cache: tuple[object, object] | None = None

    @classmethod
    def from_deg(cls, fov_h_deg: float = 360.0, fov_v_deg: float = 60.0, resolution_deg=(1.0, 1.0),
                 max_range: float = 150.0, range_noise: float = 0.02, seed=None, *,
                 elevation_deg: float = -35.0, min_range: float = 0.05, max_beams: int = MAX_BEAMS) -> Lidar:
        """Same as the constructor with every angle in degrees."""
        return cls(np.deg2rad(fov_h_deg), np.deg2rad(fov_v_deg), np.deg2rad(np.asarray(resolution_deg, float)),
                   max_range, range_noise, seed, elevation=np.deg2rad(elevation_deg), min_range=min_range,
                   max_beams=max_beams)

    def _grid_size(self) -> tuple[int, int]:
        dh, dv = self.resolution
        full = self.fov_h >= 2 * np.pi - 1e-9
        nh = max(1, int(round(self.fov_h / dh))) if full else max(1, int(np.floor(self.fov_h / dh + 1e-9)) + 1)
        nv = max(1, int(np.floor(self.fov_v / dv + 1e-9)) + 1)
        return nh, nv

    def _beam_directions(self) -> np.ndarray:
        dh, dv = self.resolution
        full = self.fov_h >= 2 * np.pi - 1e-9
        nh, nv = self._grid_size()
        az = (np.arange(nh) * dh - np.pi) if full else np.linspace(-self.fov_h / 2, self.fov_h / 2, nh)
        el = self.elevation + np.linspace(-self.fov_v / 2, self.fov_v / 2, nv) if nv > 1 else np.array([self.elevation])
        A, E = np.meshgrid(az, el, indexing="xy")
        d = np.stack([np.cos(E) * np.cos(A), np.cos(E) * np.sin(A), np.sin(E)], axis=-1).reshape(-1, 3)
        return np.ascontiguousarray(d)

    @property
    def n_beams(self) -> int:
        """Number of beams per scan."""
        return len(self.directions)

    def _ray(self, mesh: trimesh.Trimesh):
        if self._cache is None or self._cache[0] is not mesh:
            self._cache = (mesh, _intersector(mesh))
        return self._cache[1]

    def scan(self, body_or_mesh, position, R_sensor_to_body=None, *, rng=None) -> np.ndarray:
        """Cast every beam from ``position`` and return the hits in the sensor frame.

        Parameters
        ----------
        body_or_mesh : hopopt.Body or trimesh.Trimesh
            Target geometry, body-fixed frame [m].
        position : (3,) float [m]
            Sensor origin in the body frame.
        R_sensor_to_body : (3, 3) float, optional
            Rotation taking sensor-frame vectors to the body frame (default identity).
        rng : numpy.random.Generator, optional
            Noise source for this scan (default the sensor's own, seeded at construction).

        Returns
        -------
        points : (k, 3) float [m]
            Noisy hit points in the sensor frame, ``k <= n_beams``; beams with no hit
            within ``[min_range, max_range]`` are dropped. ``k`` may be 0.
        """
        mesh = getattr(body_or_mesh, "mesh", body_or_mesh)
        if not isinstance(mesh, trimesh.Trimesh):
            raise ValueError("body_or_mesh must be a hopopt.Body or trimesh.Trimesh, "
                             f"got {type(body_or_mesh).__name__}")
        p = vector3(position, "position")
        R = np.eye(3) if R_sensor_to_body is None else np.asarray(R_sensor_to_body, dtype=float)
        if R.shape != (3, 3) or not np.allclose(R.T @ R, np.eye(3), atol=1e-6) or np.linalg.det(R) < 0:
            raise ValueError("R_sensor_to_body must be a (3, 3) proper rotation matrix (R.T R = I, det +1)")
        d_body = self.directions @ R.T
        origins = np.broadcast_to(p, d_body.shape)
        loc, idx_ray, _ = self._ray(mesh).intersects_location(origins, d_body, multiple_hits=False)
        if len(idx_ray) == 0:
            return np.zeros((0, 3))
        rng = self.rng if rng is None else rng
        rho = np.linalg.norm(loc - p, axis=1)
        keep = (rho >= self.min_range) & (rho <= self.max_range)
        idx_ray, rho = idx_ray[keep], rho[keep]
        order = np.argsort(idx_ray, kind="stable")  # beam order, deterministic across backends
        idx_ray, rho = idx_ray[order], rho[order]
        if self.range_noise > 0:
            rho = rho + rng.normal(0.0, self.range_noise, size=rho.shape)
        return self.directions[idx_ray] * rho[:, None]

    def __repr__(self) -> str:
        return (f"Lidar(fov_h={np.rad2deg(self.fov_h):g} deg, fov_v={np.rad2deg(self.fov_v):g} deg, "
                f"resolution={np.rad2deg(self.resolution).round(4).tolist()} deg, elevation="
                f"{np.rad2deg(self.elevation):g} deg, max_range={self.max_range:g} m, "
                f"range_noise={self.range_noise:g} m, {self.n_beams} beams)")
