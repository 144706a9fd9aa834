"""Localisation along a hop by successive LiDAR scan matching (the paper's Figure 3).

The rover knows its launch pose, the planned hop (launch velocity) and its
attitude schedule. In flight it scans at ``rate_hz`` and registers each scan
onto the previous one (or onto a local map of recent scans) with :func:`icp`,
seeded by a motion prior a real rover would have: the displacement of the
**planned** ballistic arc between the two scan times, rotated into the
current estimated sensor frame. The true arc is never used by the estimator;
it is the planned launch perturbed by a :class:`LaunchError` and propagated with
:func:`hopopt.dynamics.propagate` on the same gravity field.

Frames: all positions are in the body-fixed frame. The sensor frame is the
LiDAR's (see :class:`Lidar`); ``attitude(t)`` gives the rotation sensor ->
body. By default the sensor's +z is the outward surface normal at the launch
point and the sensor is held fixed in the body frame (the rover's attitude is
controlled); :func:`spinning_attitude` gives a rover spinning at a known rate
about a sensor axis. The attitude model only seeds the rotation prior: the
estimated orientation comes from ICP, chained from the known launch attitude.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from .._validate import choice, nonnegative, optional, positive, positive_int, probability, vector3
from .._validate import seed as _seed
from .icp import DEFAULT_METHOD, PreparedCloud, icp, rotation_angle, so3_exp, to_transform
from .lidar import Lidar

log = logging.getLogger(__name__)


@dataclass
class LaunchError:
    """Launch execution error: the true launch velocity differs from the planned one.

    Parameters
    ----------
    speed : float
        Relative speed error magnitude (0.02 = 2 %); its sign is drawn at random (seeded).
    direction_deg : float [deg]
        Angle between the true and planned launch directions; the tilt axis (perpendicular
        to the planned velocity) is drawn at random (seeded).
    """

    speed: float = 0.02
    direction_deg: float = 2.0

    def apply(self, v0, rng: np.random.Generator) -> np.ndarray:
        """The perturbed launch velocity (3,) [m/s] of the planned ``v0`` (3,) [m/s]."""
        v0 = np.asarray(v0, dtype=float)
        s = np.linalg.norm(v0)
        if s == 0:
            return v0.copy()
        u = v0 / s
        a = rng.normal(size=3)
        a -= u * (a @ u)
        a /= np.linalg.norm(a)
        sign = 1.0 if rng.random() < 0.5 else -1.0
        return (1.0 + sign * self.speed) * (so3_exp(a * np.deg2rad(self.direction_deg)) @ v0)


def surface_frame(normal, reference=(1.0, 0.0, 0.0)) -> np.ndarray:
    """Rotation sensor -> body with sensor +z along ``normal`` and sensor +x towards ``reference``."""
    z = np.asarray(normal, dtype=float)
    z = z / np.linalg.norm(z)
    x = np.asarray(reference, dtype=float) - z * (z @ np.asarray(reference, dtype=float))
    if np.linalg.norm(x) < 1e-6:
        x = np.array([0.0, 1.0, 0.0]) - z * z[1]
    x /= np.linalg.norm(x)
    return np.column_stack([x, np.cross(z, x), z])


def spinning_attitude(R0, rate: float, axis=(0.0, 0.0, 1.0)) -> Callable[[float], np.ndarray]:
    """Attitude ``t -> R0 Exp(rate t axis)``: spin at ``rate`` [rad/s] about a sensor-frame ``axis``."""
    R0 = np.asarray(R0, dtype=float)
    ax = np.asarray(axis, dtype=float)
    ax = ax / np.linalg.norm(ax)
    rate = float(rate)
    return lambda t: R0 @ so3_exp(ax * rate * float(t))


@dataclass
class TrackResult:
    """Outcome of :func:`track_hop`; positions in the body frame [m].

    Attributes
    ----------
    times : (n,) float [s]
        Scan times from launch.
    true_positions, planned_positions, estimated_positions : (n, 3) float [m]
        Rover position (the sensor minus its mounting offset).
    errors : (n,) float [m]
        |estimated - true|.
    axis_errors : (n, 3) float [m]
        estimated - true along body x, y, z.
    attitude_errors : (n,) float [rad]
        Angle between the estimated and true sensor attitudes.
    estimated_rotations : (n, 3, 3) float
        Estimated sensor -> body rotations.
    pair_converged, pair_iterations, pair_rmse, pair_fitness, pair_wall_time : (n-1,)
        ICP statistics of each registration (scan k onto its keyframe or the local map).
    pair_translation_errors : (n-1,) float [m]
        Error of each registered translation relative to its keyframe (diagnostic only).
    keyframes : (n,) bool
        Scans that became keyframes.
    pair_covariances : (n-1, 6, 6) float
        ICP covariance of each relative pose (rotation [rad], translation [m]).
    pair_degenerate : (n-1,) bool
        The registration did not observe every rigid motion (``ICPResult.degenerate``): its
        unobservable directions were taken from the motion prior (the planned arc), not measured.
    pair_observability : (n-1,) float
        Smallest eigenvalue of each registration's normalised plane information
        (:func:`hopopt.localization.icp.observability`; below ``degeneracy_threshold`` is degenerate).
    position_sd : (n,) float [m]
        1-sigma position uncertainty of the estimate, accumulated along the keyframe chain from
        the ICP covariances (translation plus keyframe attitude times lever arm); ``inf`` from the
        first registration that fell back to the prior or was degenerate (the estimate is then
        partly the plan's, with no measured bound). A lower bound: the ICP covariance ignores
        correlated errors (measured over the Figure 3 hop at 0.05 Hz: 0.03 m at the end against an
        actual 0.09 m).
    n_points : (n,) int
        Raw LiDAR points per scan.
    v0_planned, v0_true : (3,) float [m/s]
    method : str
    success : bool
        Every registration converged and observed every rigid motion (no fallback to the motion
        prior, no degenerate scene): the error is bounded by ``position_sd``, not by the plan.
    message : str
    wall_time : float [s]
    """

    times: np.ndarray
    true_positions: np.ndarray
    planned_positions: np.ndarray
    estimated_positions: np.ndarray
    errors: np.ndarray
    axis_errors: np.ndarray
    attitude_errors: np.ndarray
    estimated_rotations: np.ndarray
    pair_converged: np.ndarray
    pair_iterations: np.ndarray
    pair_rmse: np.ndarray
    pair_fitness: np.ndarray
    pair_wall_time: np.ndarray
    pair_translation_errors: np.ndarray
    pair_covariances: np.ndarray
    n_points: np.ndarray
    keyframes: np.ndarray
    v0_planned: np.ndarray
    v0_true: np.ndarray
    method: str
    success: bool
    message: str
    wall_time: float
    options: dict = field(default_factory=dict, repr=False)
    pair_degenerate: np.ndarray = field(default_factory=lambda: np.zeros(0, bool), repr=False)
    pair_observability: np.ndarray = field(default_factory=lambda: np.zeros(0), repr=False)
    position_sd: np.ndarray = field(default_factory=lambda: np.zeros(0), repr=False)

    @property
    def iterations(self) -> int:
        """Total ICP iterations over all registrations."""
        return int(self.pair_iterations.sum())

    @property
    def stats(self) -> dict:
        """Counts of the registrations: converged, degenerate, failed (prior used), keyframes."""
        m = len(self.pair_converged)
        return {"registrations": m, "converged": int(self.pair_converged.sum()),
                "degenerate": int(self.pair_degenerate.sum()),
                "failed": int(m - self.pair_converged.sum() - self.pair_degenerate.sum()),
                "keyframes": int(self.keyframes.sum()), "icp_wall_time": float(np.nansum(self.pair_wall_time))}

    @property
    def max_error(self) -> float:
        """Largest absolute position error over the hop [m]."""
        return float(np.max(self.errors))

    @property
    def final_error(self) -> float:
        """Absolute position error at the last scan [m]."""
        return float(self.errors[-1])

    @property
    def distance(self) -> float:
        """Length of the true path [m]."""
        return float(np.linalg.norm(np.diff(self.true_positions, axis=0), axis=1).sum())

    def table(self) -> list[dict]:
        """One row per scan: time, true/estimated positions and errors (for CSV or markdown)."""
        rows = []
        for i, t in enumerate(self.times):
            rows.append({"t_s": float(t),
                         **{f"true_{a}_m": float(self.true_positions[i, j]) for j, a in enumerate("xyz")},
                         **{f"est_{a}_m": float(self.estimated_positions[i, j]) for j, a in enumerate("xyz")},
                         **{f"err_{a}_m": float(self.axis_errors[i, j]) for j, a in enumerate("xyz")},
                         "err_m": float(self.errors[i])})
        return rows


def _orthonormalize(R: np.ndarray) -> np.ndarray:
    """Nearest rotation matrix (SVD): keeps chained products from drifting off SO(3)."""
    U, _, Vt = np.linalg.svd(R)
    return U @ np.diag([1.0, 1.0, np.linalg.det(U @ Vt)]) @ Vt


def _states(traj_or_hop, times):
    s = np.asarray(traj_or_hop.state_at(times))
    return s.reshape(len(times), -1)[:, :3]


def track_hop(body, hop, rate_hz: float = 0.5, lidar: Lidar | None = None, attitude=None,
              launch_error: LaunchError | None = None, local_map: int = 1, seed=None, *,
              method: str = DEFAULT_METHOD, voxel_size: float = 0.5, terrain=None,
              sensor_offset=(0.0, 0.0, 0.5), duration: float | None = None,
              icp_options: dict | None = None, prior: str = "planned", keyframe_distance: float = 5.0,
              keyframe_angle: float = np.deg2rad(10.0), keyframe_fitness: float = 0.5,
              max_rotation_deviation: float = np.deg2rad(3.0), progress: bool = False,
              propagate_fn: Callable | None = None, register: Callable | None = None) -> TrackResult:
    """Fly a hop with launch error, scan at ``rate_hz`` and localise by successive scan matching.

    Parameters
    ----------
    body : hopopt.Body
        Gravity and (unless ``terrain`` is given) the scanned surface.
    hop : HopResult-like
        The PLANNED hop: needs ``r0`` (3,) [m], ``v0`` (3,) [m/s] and ``tof`` [s]. Its launch is
        propagated with ``hopopt.dynamics.propagate`` (planned arc, the prior) and, perturbed by
        ``launch_error``, gives the true arc.
    rate_hz : float [Hz]
        Scan rate (the paper: 0.5 Hz).
    lidar : Lidar, optional
        Default ``Lidar()`` seeded from ``seed`` (360 x 60 deg, 5-65 deg below the horizon, 1 deg).
    attitude : None, (3, 3) array or callable t -> (3, 3)
        Sensor -> body rotation. None: sensor +z along the outward surface normal at ``r0``,
        fixed in the body frame. A callable models a known rotation (see :func:`spinning_attitude`).
    launch_error : LaunchError, optional
        Default ``LaunchError()`` (2 % speed, 2 deg direction). ``LaunchError(0, 0)`` flies the plan.
    local_map : int
        Register each scan onto the union of the last ``local_map`` keyframes (1: the latest only).
    keyframe_distance : float [m]
        A scan becomes the new keyframe (the target of the following scans) once the rover has moved
        this far from the current keyframe; 0 registers every scan onto the previous one (the paper's
        successive scan matching). Errors accumulate only at keyframe changes, so the default 5 m
        drifted 10-50x less than 0 in ``benchmarks/icp.py`` (GICP on the 4k model at 0.1 Hz:
        3 cm instead of 1.6 m over the hop) and makes the drift nearly independent of the scan rate.
    keyframe_angle : float [rad]
        ... or turned this much (default 10 deg).
    keyframe_fitness : float
        ... or the registration's inlier fraction fell below this (the overlap is running out).
    seed : int, optional
        Seeds the launch error and (for the default sensor) the range noise.
    method : str
        ICP objective, default :data:`hopopt.localization.icp.DEFAULT_METHOD`.
    voxel_size : float [m]
        ICP voxel (gate and normal radius scale with it).
    terrain : Body or trimesh.Trimesh, optional
        Geometry the LiDAR sees, default ``body`` (e.g. a finer mesh than the gravity model's).
    sensor_offset : (3,) float [m]
        Sensor origin relative to the rover centre, in the sensor frame (a mast).
    duration : float [s], optional
        Tracking time, default ``hop.tof``; the track ends earlier if the true arc lands.
    icp_options : dict, optional
        Extra keyword arguments for :func:`icp` (default gate: 2 m, shrinking to 1.5 voxels).
    max_rotation_deviation : float [rad]
        A registration whose rotation differs from the attitude prior (the modelled attitude
        change, as a gyro would give) by more than this is rejected (motion prior used instead).
    prior : {"planned", "none"}
        Motion prior of each registration: the planned arc's displacement, or no motion.
    progress : bool
        Show a tqdm progress bar.
    propagate_fn : callable, optional
        Stand-in for ``hopopt.dynamics.propagate(body, r0, v0, tof, stop_at_impact=...)``.
    register : callable, optional
        Replaces :func:`icp`: ``register(source, target, method=..., init=..., **icp_options)`` with
        :class:`PreparedCloud` arguments, returning an object with ``transform``, ``converged``,
        ``iterations``, ``rmse``, ``fitness``, ``wall_time``, ``covariance`` and ``message``
        (used by ``benchmarks/icp.py`` to run Open3D on the same scans).

    Returns
    -------
    TrackResult
    """
    t_start = time.perf_counter()
    rate_hz = positive(rate_hz, "rate_hz", "Hz")
    prior = choice(prior, "prior", ("planned", "none"))
    voxel_size = positive(voxel_size, "voxel_size", "m")
    keyframe_distance = nonnegative(keyframe_distance, "keyframe_distance", "m")
    keyframe_angle = nonnegative(keyframe_angle, "keyframe_angle", "rad")
    keyframe_fitness = probability(keyframe_fitness, "keyframe_fitness")
    max_rotation_deviation = nonnegative(max_rotation_deviation, "max_rotation_deviation", "rad")
    local_map = positive_int(local_map, "local_map")
    for a in ("r0", "v0", "tof"):
        if not hasattr(hop, a):
            raise ValueError(f"hop must have r0, v0 and tof (a hopopt.HopResult); this "
                             f"{type(hop).__name__} has no {a!r}")
    r0 = vector3(hop.r0, "hop.r0", "m")
    v0 = vector3(hop.v0, "hop.v0", "m/s")
    tof = positive(hop.tof, "hop.tof", "s")
    T = positive(duration, "duration", "s") if duration is not None else tof
    rng = _seed(seed)
    if lidar is not None and not isinstance(lidar, Lidar):
        raise ValueError(f"lidar must be a hopopt.localization.Lidar or None, got {type(lidar).__name__}")
    lidar = lidar if lidar is not None else Lidar(seed=rng.integers(2**63))
    launch_error = launch_error if launch_error is not None else LaunchError()
    terrain = terrain if terrain is not None else body
    offset = vector3(sensor_offset, "sensor_offset", "m")
    if icp_options is not None and not isinstance(icp_options, dict):
        raise ValueError(f"icp_options must be a dict of icp() keyword arguments or None, got "
                         f"{type(icp_options).__name__}")
    opts = {"max_correspondence_distance": 2.0, "voxel_size": voxel_size}
    opts.update(icp_options or {})
    opts.pop("init", None)
    opts.pop("method", None)
    vox = optional(positive, opts.pop("voxel_size"), "icp_options['voxel_size']", "m")

    if attitude is None:
        R_fixed = surface_frame(body.surface_normal(r0))
        att = lambda t: R_fixed  # noqa: E731
    elif callable(attitude):
        att = attitude
    else:
        R_fixed = np.asarray(attitude, dtype=float)
        if R_fixed.shape != (3, 3) or not np.allclose(R_fixed.T @ R_fixed, np.eye(3), atol=1e-6):
            raise ValueError("attitude must be None, a (3, 3) rotation matrix or a callable t -> (3, 3)")
        att = lambda t: R_fixed  # noqa: E731

    if propagate_fn is None:
        from ..dynamics import propagate as propagate_fn
    v_true = launch_error.apply(v0, rng)
    planned = propagate_fn(body, r0, v0, T)
    true = propagate_fn(body, r0, v_true, T, stop_at_impact=True)
    t_end = T
    if getattr(true, "impact_time", None) is not None:
        t_end = min(T, float(true.impact_time))
    n = int(np.floor(t_end * rate_hz + 1e-9)) + 1
    times = np.arange(n) / rate_hz
    if n < 2:
        raise ValueError(f"rate_hz={rate_hz} gives {n} scan(s) over {t_end:.4g} s; raise rate_hz")
    p_true = _states(true, times)
    p_plan = _states(planned, times)
    A = np.array([att(t) for t in times])  # true (= modelled) sensor attitudes
    s_true = p_true + A @ offset
    s_plan = p_plan + A @ offset

    R_est = np.empty((n, 3, 3))
    s_est = np.empty((n, 3))
    R_est[0], s_est[0] = A[0], s_true[0]  # known launch pose
    m = n - 1
    conv = np.zeros(m, bool)
    iters = np.zeros(m, int)
    rmse, fit, pwt, perr = (np.full(m, np.nan) for _ in range(4))
    covs = np.full((m, 6, 6), np.nan)
    npts = np.zeros(n, int)
    degen = np.zeros(m, bool)
    obs_min = np.full(m, np.nan)
    var_pos = np.zeros(n)  # accumulated position variance [m^2] (trace)
    var_rot = np.zeros(n)  # accumulated attitude variance [rad^2] (trace)

    def prepare(k):
        pts = lidar.scan(terrain, s_true[k], A[k])
        npts[k] = len(pts)
        try:
            return pts, PreparedCloud(pts, vox, name=f"scan {k}")
        except ValueError as exc:
            log.warning("scan %d unusable: %s", k, exc)
            return pts, None

    # keyframes: (index, raw points, prepared cloud); scan k is registered onto the latest keyframe
    # (or onto the union of the last ``local_map`` keyframes, expressed in the latest one's frame)
    raw0, prep0 = prepare(0)
    keyframes = [(0, raw0, prep0)]
    is_key = np.zeros(n, bool)
    is_key[0] = True
    it = range(1, n)
    if progress:
        from tqdm import tqdm
        it = tqdm(it, desc=f"track_hop ({method})", unit="scan")
    n_fail = n_degen = 0
    for k in it:
        raw_k, prep_k = prepare(k)
        kf, _, prep_kf = keyframes[-1]
        # prior: planned displacement since scan k-1 and the modelled attitude change,
        # expressed relative to the keyframe's estimated pose
        R_pred = R_est[k - 1] @ (A[k - 1].T @ A[k])
        dp = s_plan[k] - s_plan[k - 1] if prior == "planned" else np.zeros(3)
        s_pred = s_est[k - 1] + dp
        T_init = to_transform(R_est[kf].T @ R_pred, R_est[kf].T @ (s_pred - s_est[kf]))
        T_rel = T_init
        res = None
        if prep_k is not None and prep_kf is not None:
            if local_map == 1:
                target = prep_kf
            else:
                pts = []
                for j, rj, _ in keyframes[-local_map:]:
                    if rj is not None and len(rj):
                        pts.append((rj @ R_est[j].T + s_est[j] - s_est[kf]) @ R_est[kf])
                target = PreparedCloud(np.vstack(pts), vox, name="local map")
            res = (register or icp)(prep_k, target, method=method, init=T_init, **opts)
            conv[k - 1], iters[k - 1] = res.converged, res.iterations
            rmse[k - 1], fit[k - 1], pwt[k - 1] = res.rmse, res.fitness, res.wall_time
            covs[k - 1] = res.covariance
            # degenerate: converged along the observed directions, the others held at the prior
            is_degen = bool(getattr(res, "degenerate", False)) and getattr(res, "status", "") == "degenerate"
            ok = res.converged or is_degen
            obs = getattr(res, "observability", None)
            if obs is not None and np.all(np.isfinite(obs)):
                obs_min[k - 1] = float(np.min(obs))
            dev_rot = rotation_angle(res.transform[:3, :3] @ T_init[:3, :3].T)
            if ok and dev_rot > max_rotation_deviation:
                ok = is_degen = False
                res.converged = False
                res.message = (f"rotation {np.rad2deg(dev_rot):.2f} deg away from the attitude prior "
                               f"(max_rotation_deviation {np.rad2deg(max_rotation_deviation):.2f} deg)")
                conv[k - 1] = False
            if ok:
                T_rel = res.transform
                degen[k - 1] = is_degen
                if is_degen:
                    n_degen += 1
                    log.info("scan %d: %s", k, res.message)
            else:
                n_fail += 1
                log.info("scan %d: ICP failed (%s); using the motion prior", k, res.message)
        else:
            n_fail += 1
        if res is not None and res.converged:
            C = np.asarray(res.covariance, dtype=float)
            var_rot[k] = var_rot[kf] + float(np.trace(C[:3, :3]))
            var_pos[k] = var_pos[kf] + float(np.trace(C[3:, 3:])) + var_rot[kf] * float(T_rel[:3, 3] @ T_rel[:3, 3])
        else:
            var_rot[k] = var_pos[k] = np.inf
        R_est[k] = _orthonormalize(R_est[kf] @ T_rel[:3, :3])
        s_est[k] = s_est[kf] + R_est[kf] @ T_rel[:3, 3]
        true_rel = A[kf].T @ (s_true[k] - s_true[kf])
        perr[k - 1] = float(np.linalg.norm(T_rel[:3, 3] - true_rel))
        moved = np.linalg.norm(s_est[k] - s_est[kf])
        turned = rotation_angle(R_est[kf].T @ R_est[k])
        low_overlap = res is None or not (res.converged or degen[k - 1]) or res.fitness < keyframe_fitness
        if moved >= keyframe_distance or turned >= keyframe_angle or low_overlap:
            keyframes.append((k, raw_k, prep_k))
            keyframes = keyframes[-local_map:]
            is_key[k] = True

    p_est = s_est - R_est @ offset
    err_xyz = p_est - p_true
    att_err = np.array([rotation_angle(R_est[i].T @ A[i]) for i in range(n)])
    success = n_fail == 0 and n_degen == 0
    pos_sd = np.sqrt(var_pos)
    message = (f"{n} scans over {t_end:.1f} s ({rate_hz:g} Hz), {method}: max error "
               f"{np.linalg.norm(err_xyz, axis=1).max():.3g} m, final {np.linalg.norm(err_xyz[-1]):.3g} m")
    if n_fail:
        message += f"; {n_fail} registration(s) failed and fell back to the motion prior"
    if n_degen:
        message += (f"; {n_degen} of {m} registration(s) degenerate (the scene does not constrain every rigid "
                    "motion, e.g. a smooth or flat surface): their unobservable directions come from the planned "
                    "arc, not from the scans")
    if not success:
        first = int(np.flatnonzero(~np.isfinite(pos_sd))[0])
        message += f"; the position is not bounded by the measurements from scan {first} (t = {times[first]:.1f} s)"
    else:
        message += f"; 1-sigma position uncertainty at the end {pos_sd[-1]:.3g} m"
    return TrackResult(times, p_true, p_plan, p_est, np.linalg.norm(err_xyz, axis=1), err_xyz, att_err, R_est,
                       conv, iters, rmse, fit, pwt, perr, covs, npts, is_key, v0.copy(), v_true, method, success,
                       message, time.perf_counter() - t_start,
                       {"rate_hz": rate_hz, "local_map": local_map, "voxel_size": vox,
                        "keyframe_distance": keyframe_distance, "lidar": repr(lidar),
                        "launch_error": launch_error, "t_end": t_end, **opts},
                       pair_degenerate=degen, pair_observability=obs_min, position_sd=pos_sd)
