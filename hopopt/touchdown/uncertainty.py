"""Landing uncertainty: the linear first-contact ellipse from the STM, and a seeded Monte Carlo of
first contacts and rest points over launch errors and contact parameters on any executor.

Launch-error model (both): the launch speed is ``|v0| (1 + e_s)``, ``e_s ~ N(0, speed_sigma)``, and
the direction is turned from ``v0`` by the small rotation vector ``angle_sigma (z1 a + z2 b)``
(``z1, z2 ~ N(0, 1)``, ``a, b`` unit vectors perpendicular to ``v0``): a pointing error of
``angle_sigma`` [rad] per perpendicular axis. Its covariance is
``|v0|^2 (speed_sigma^2 u u^T + angle_sigma^2 (I - u u^T))``, ``u = v0 / |v0|``.
"""

from __future__ import annotations

import logging
import threading
import time
from dataclasses import dataclass, field

import numpy as np

from .. import _validate as V
from ..dynamics import propagate
from .contact import ContactModel
from .settle import settle

log = logging.getLogger(__name__)


def _perp_basis(u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    a = np.cross(u, [1.0, 0.0, 0.0] if abs(u[0]) < 0.9 else [0.0, 1.0, 0.0])
    a /= np.linalg.norm(a)
    return a, np.cross(u, a)


def launch_covariance(v0, speed_sigma: float, angle_sigma: float) -> np.ndarray:
    """(3, 3) [m^2/s^2] covariance of the launch velocity under the module's error model."""
    v0 = V.vector3(v0, "v0", "m/s")
    s = float(np.linalg.norm(v0))
    u = v0 / s
    P = np.outer(u, u)
    return s * s * (speed_sigma ** 2 * P + angle_sigma ** 2 * (np.eye(3) - P))


def tangent_basis(normal: np.ndarray, direction: np.ndarray) -> np.ndarray:
    """(2, 3): downrange (``direction`` projected on the plane normal to ``normal``) and crossrange unit vectors."""
    n = normal / np.linalg.norm(normal)
    d = direction - (direction @ n) * n
    if np.linalg.norm(d) < 1e-12 * max(np.linalg.norm(direction), 1e-300):
        d = _perp_basis(n)[0]
    d = d / np.linalg.norm(d)
    return np.stack([d, np.cross(n, d)])


def _ellipse(cov: np.ndarray) -> tuple[np.ndarray, float]:
    lam, vec = np.linalg.eigh(cov)
    semi = np.sqrt(np.maximum(lam[::-1], 0.0))
    major = vec[:, -1]
    orient = float(np.arctan2(major[1], major[0]))
    return semi, (orient + np.pi / 2) % np.pi - np.pi / 2


@dataclass
class LinearCovariance:
    """First-contact uncertainty to first order, on the tangent plane at the nominal contact.

    Attributes
    ----------
    impact_point : (3,) float [m]
    impact_time : float [s]
    impact_velocity : (3,) float [m/s]
    normal : (3,) float
        Facet normal at the impact.
    tangent_basis : (2, 3) float
        Downrange and crossrange unit vectors.
    sensitivity : (3, 3) float [s]
        d(contact point) / d(v0) including the shift of the contact time:
        ``(I - v_c n^T / (n . v_c)) Phi_rv(t_c)``.
    velocity_covariance : (3, 3) float [m^2/s^2]
    covariance_3d : (3, 3) float [m^2]
    covariance : (2, 2) float [m^2]
        On the tangent basis.
    semi_axes_1sigma : (2,) float [m]
        Major, minor.
    orientation : float [rad]
        Major axis from downrange towards crossrange.
    success : bool
    message : str
    gravity_evaluations : int
    wall_time : float [s]
    """

    impact_point: np.ndarray
    impact_time: float
    impact_velocity: np.ndarray
    normal: np.ndarray
    tangent_basis: np.ndarray
    sensitivity: np.ndarray
    velocity_covariance: np.ndarray
    covariance_3d: np.ndarray
    covariance: np.ndarray
    semi_axes_1sigma: np.ndarray
    orientation: float
    success: bool
    message: str
    gravity_evaluations: int
    wall_time: float

    def ellipse_points(self, k: float = 1.0, n: int = 100) -> np.ndarray:
        """(n, 3) [m] points of the k-sigma ellipse about the nominal contact, in the tangent plane."""
        lam, vec = np.linalg.eigh(self.covariance)
        t = np.linspace(0, 2 * np.pi, n)
        xy = k * (np.sqrt(np.maximum(lam, 0)) * np.stack([np.cos(t), np.sin(t)], 1)) @ vec.T
        return self.impact_point + xy @ self.tangent_basis


def first_contact_covariance(body, r0, v0, *, speed_sigma: float = 0.0, angle_sigma: float = 0.0,
                             velocity_covariance=None, max_time: float = 3.0e5,
                             rtol: float = 1e-10, disturbance=None) -> LinearCovariance:
    """Linear covariance of the first-contact point for a launch-velocity covariance.

    Parameters
    ----------
    body : Body
    r0 : (3,) float [m]
    v0 : (3,) float [m/s]
        Nominal launch (relative to the rotating surface).
    speed_sigma : float
        Relative speed error (1 sigma).
    angle_sigma : float [rad]
        Pointing error per perpendicular axis (1 sigma).
    velocity_covariance : (3, 3) float [m^2/s^2], optional
        Instead of the two sigmas.
    max_time : float [s]
        Search horizon for the contact.
    rtol : float
    disturbance : optional
        Forces besides gravity (:mod:`hopopt.dynamics.forces`), on the launch's clock (t = 0 at ``r0``), in the
        nominal arc and its STM.

    Returns
    -------
    LinearCovariance
        ``success`` False (NaN ellipse, reason in ``message``) when the nominal arc finds no contact.
    """
    t0 = time.perf_counter()
    r0 = V.vector3(r0, "r0")
    v0 = V.vector3(v0, "v0", "m/s")
    if velocity_covariance is None:
        if not np.linalg.norm(v0) > 0:
            raise ValueError("v0 is zero: speed/pointing errors need a launch velocity; pass velocity_covariance")
        P = launch_covariance(v0, V.nonnegative(speed_sigma, "speed_sigma"),
                              V.nonnegative(angle_sigma, "angle_sigma", "rad"))
    else:
        P = V.float_array(velocity_covariance, "velocity_covariance", "a (3, 3) covariance [m^2/s^2]")
        if P.shape != (3, 3) or not np.allclose(P, P.T) or np.linalg.eigvalsh(P).min() < -1e-15 * abs(P).max():
            raise ValueError(f"velocity_covariance must be a symmetric positive semi-definite (3, 3) matrix, "
                             f"got shape {P.shape}")
    nan2 = np.full((2, 2), np.nan)
    first = settle(body, r0, v0, max_time=V.positive(max_time, "max_time", "s"), max_contacts=1, rtol=rtol,
                   disturbance=disturbance)
    nev = first.gravity_evaluations
    fcon = first.first_contact
    if fcon is None:
        return LinearCovariance(np.full(3, np.nan), float("nan"), np.full(3, np.nan), np.full(3, np.nan),
                                np.full((2, 3), np.nan), np.full((3, 3), np.nan), P, np.full((3, 3), np.nan), nan2,
                                np.full(2, np.nan), float("nan"), False,
                                f"no first contact: {first.message}", nev, time.perf_counter() - t0)
    tc, pc, fc, vc = fcon.time, fcon.point, fcon.facet, fcon.v_in
    st = propagate(body, r0, v0, tc, stm=True, rtol=rtol, dense=False,
                   **({} if disturbance is None else {"disturbance": disturbance}))
    nev += st.gravity_evaluations
    n = np.asarray(body.mesh.face_normals[fc], float)
    phi_rv = st.stm[:3, 3:]
    S = (np.eye(3) - np.outer(vc, n) / float(n @ vc)) @ phi_rv
    C3 = S @ P @ S.T
    B = tangent_basis(n, pc - r0)
    C2 = B @ C3 @ B.T
    semi, orient = _ellipse(C2)
    return LinearCovariance(pc, tc, vc, n, B, S, P, C3, C2, semi, orient, True,
                            f"first contact at t = {tc:.6g} s; 1-sigma semi-axes {semi[0]:.4g} m x {semi[1]:.4g} m",
                            int(nev), time.perf_counter() - t0)


# ---------------------------------------------------------------------------------------------
# Monte Carlo
# ---------------------------------------------------------------------------------------------

_local = threading.local()


def _worker_body(spec):
    cache = getattr(_local, "cache", None)
    if cache is None:
        cache = _local.cache = {}
    b = cache.get(spec.token)
    if b is None:
        if len(cache) >= 4:
            cache.pop(next(iter(cache)))
        b = cache[spec.token] = spec.build()
    return b


def sample_launch(v0: np.ndarray, i: int, entropy: int, speed_sigma: float, angle_sigma: float,
                  e_n_range, mu_range, contact: ContactModel) -> tuple[np.ndarray, float | None, float | None]:
    """Sample ``i`` (launch velocity (3,), e_n, mu) from its own stream ``SeedSequence(entropy, spawn_key=(i,))``.

    Five numbers are always drawn in the same order (speed, two pointing, e_n, mu), so sample ``i`` is
    the same whatever the executor, chunking or which ranges are given. ``None`` keeps the model's value.
    """
    rng = np.random.default_rng(np.random.SeedSequence(entropy, spawn_key=(int(i),)))
    zs, z1, z2, ue, um = rng.standard_normal(), rng.standard_normal(), rng.standard_normal(), rng.random(), \
        rng.random()
    s = float(np.linalg.norm(v0))
    if s > 0:
        u = v0 / s
        a, b = _perp_basis(u)
        rot = angle_sigma * (z1 * a + z2 * b)
        ang = float(np.linalg.norm(rot))
        d = u if ang == 0 else np.cos(ang) * u + np.sin(ang) * np.cross(rot / ang, u)
        v = s * (1.0 + speed_sigma * zs) * d
    else:
        v = v0.copy()
    e_n = None if e_n_range is None else e_n_range[0] + (e_n_range[1] - e_n_range[0]) * ue
    mu = None if mu_range is None else mu_range[0] + (mu_range[1] - mu_range[0]) * um
    return v, e_n, mu


def _mc_task(idx, spec, r0, vel, e_n, mu, contact, options):
    body = _worker_body(spec)
    rows = []
    for i in idx:
        kw = {}
        if not np.isnan(e_n[i]):
            kw["e_n"] = float(e_n[i])
        if not np.isnan(mu[i]):
            kw["mu"] = float(mu[i])
        model = contact.with_values(**kw) if kw else contact
        try:
            res = settle(body, r0, vel[i], contact=model, **options)
            fc = res.first_contact
            rows.append((int(i), res.status, None if fc is None else fc.point, np.nan if fc is None else fc.time,
                         res.rest_point, res.rest_time, res.n_contacts, res.path_length, res.message))
        except Exception as exc:  # recorded, never dropped
            rows.append((int(i), "failed", None, np.nan, np.full(3, np.nan), np.nan, 0, np.nan,
                         f"error {type(exc).__name__}: {exc}"))
    return rows


@dataclass
class TouchdownMonteCarlo:
    """Seeded scatter of first contacts and rest points (body frame, SI).

    Attributes
    ----------
    launch_velocities : (n, 3) float [m/s]
    e_n, mu : (n,) float
        Sampled contact parameters (NaN where the model's own were used).
    first_points : (n, 3) float [m]
        NaN where there was no contact.
    first_times : (n,) float [s]
    rest_points : (n, 3) float [m]
        NaN unless at rest.
    rest_times : (n,) float [s]
    n_contacts : (n,) int
    path_lengths : (n,) float [m]
    status : list of str
        Per sample: "rest", "escaped", "budget", "failed".
    messages : list of str
    rested, escaped : (n,) bool
    nominal : SettleResult
        The unperturbed launch with the unperturbed contact model.
    first_basis, rest_basis : (2, 3) float
        Tangent bases at the nominal first contact and nominal rest point.
    first_offsets, rest_offsets : (n, 2) float [m]
        Relative to the nominal first contact / rest point, on those bases.
    first_covariance, rest_covariance : (2, 2) float [m^2]
    first_semi_axes, rest_semi_axes : (2,) float [m]
        1-sigma major and minor semi-axes.
    escape_probability : float
    seed : int
        Root entropy (reproduces the run).
    n_samples, n_workers, chunksize : int
    success : bool
        Every sample was run without error and at least two came to rest (or made a first contact for
        ``first_contact_only``).
    message : str
    wall_time : float [s]
    """

    launch_velocities: np.ndarray
    e_n: np.ndarray
    mu: np.ndarray
    first_points: np.ndarray
    first_times: np.ndarray
    rest_points: np.ndarray
    rest_times: np.ndarray
    n_contacts: np.ndarray
    path_lengths: np.ndarray
    status: list
    messages: list
    rested: np.ndarray
    escaped: np.ndarray
    nominal: object
    first_basis: np.ndarray
    rest_basis: np.ndarray
    first_offsets: np.ndarray
    rest_offsets: np.ndarray
    first_covariance: np.ndarray
    rest_covariance: np.ndarray
    first_semi_axes: np.ndarray
    rest_semi_axes: np.ndarray
    escape_probability: float
    seed: int
    n_samples: int
    n_workers: int
    chunksize: int
    success: bool
    message: str
    wall_time: float
    extra: dict = field(default_factory=dict)

    def density_map(self, body, bins=(72, 36)) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Rest-point density on a longitude/latitude map about the centre of mass.

        Returns
        -------
        density : (bins[1], bins[0]) float [1/rad^2]
            Fraction of all samples per unit (longitude, latitude) area.
        lon_edges : (bins[0] + 1,) float [rad]
        lat_edges : (bins[1] + 1,) float [rad]
        """
        lon, lat = surface_lonlat(body, self.rest_points[self.rested])
        H, xe, ye = np.histogram2d(lon, lat, bins=bins, range=[[-np.pi, np.pi], [-np.pi / 2, np.pi / 2]])
        area = np.diff(xe)[:, None] * np.diff(ye)[None, :]
        return (H / max(self.n_samples, 1) / area).T, xe, ye

    def plot_density(self, body, **kw):
        """See :func:`hopopt.touchdown.plot.plot_rest_density`."""
        from .plot import plot_rest_density
        return plot_rest_density(self, body, **kw)


def surface_lonlat(body, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Longitude and latitude [rad] of (n, 3) points about the body's centre of mass."""
    d = np.atleast_2d(points) - body.center_of_mass
    return np.arctan2(d[:, 1], d[:, 0]), np.arcsin(np.clip(d[:, 2] / np.linalg.norm(d, axis=1), -1, 1))


def _check_range(rng, name, low, high):
    if rng is None:
        return None
    a = V.float_array(rng, name, "a (low, high) pair")
    if a.shape != (2,) or not (low <= a[0] <= a[1] <= high):
        raise ValueError(f"{name} must be a (low, high) pair with {low:g} <= low <= high <= {high:g}, got {rng!r}")
    return (float(a[0]), float(a[1]))


def _scatter(points, ok, origin, basis):
    off = (points - origin) @ basis.T
    off[~ok] = np.nan
    if ok.sum() >= 2:
        cov = np.cov(off[ok].T)
        semi, _ = _ellipse(cov)
    else:
        cov, semi = np.full((2, 2), np.nan), np.full(2, np.nan)
    return off, cov, semi


@dataclass(frozen=True)
class MonteCarloOptions:
    """How :func:`monte_carlo` runs (not what it samples); each field may also be passed to it as a keyword.

    Attributes
    ----------
    executor : concurrent.futures.Executor or dask.distributed.Client, optional
        Anything with ``submit(fn, *args)`` returning futures with ``result()``. Default: run in this
        process. Results are identical for any executor, worker count and chunksize.
    chunksize : int, optional
        Samples per task (default: n_samples / (4 workers)).
    first_contact_only : bool
        Stop each sample at its first contact (``settle(max_contacts=1)``): cheap first-contact scatter.
    settle_options : dict, optional
        Keyword arguments of :func:`settle` (e.g. ``max_time``, ``rtol``).
    progress : bool
        tqdm bar over samples.
    """

    executor: object = None
    chunksize: int | None = None
    first_contact_only: bool = False
    settle_options: dict | None = None
    progress: bool = False


def _mc_settle_options(o: MonteCarloOptions) -> dict:
    import inspect

    opts = dict(o.settle_options or {})
    allowed = [k for k, p in inspect.signature(settle).parameters.items()
               if p.kind is inspect.Parameter.KEYWORD_ONLY and k != "contact"]
    if "disturbance" in opts:
        raise ValueError("settle_options['disturbance']: pass the forces as monte_carlo(..., disturbance=...) "
                         "(they act on the nominal and every sample)")
    for k in opts:
        if k not in allowed:
            raise ValueError(f"settle_options[{k!r}]: settle has no keyword {k!r}; valid: {', '.join(allowed)}")
    if o.first_contact_only:
        opts["max_contacts"] = 1
    if o.executor is not None and not callable(getattr(o.executor, "submit", None)):
        raise ValueError(f"executor must have .submit (concurrent.futures.Executor or dask Client), got "
                         f"{type(o.executor).__name__}")
    return opts


def _mc_workers(executor) -> int:
    if executor is None:
        return 1
    n_workers = int(getattr(executor, "_max_workers", 0) or 0)
    if not n_workers and hasattr(executor, "nthreads"):
        n_workers = max(1, int(sum(executor.nthreads().values())))
    return max(n_workers, 1)


def _mc_run(o: MonteCarloOptions, n: int, cs: int, args: tuple) -> list:
    """Rows of every sample, chunk by chunk in submission order."""
    from tqdm.auto import tqdm

    chunks = [np.arange(i, min(i + cs, n)) for i in range(0, n, cs)]
    rows = []
    with tqdm(total=n, desc="touchdown MC", disable=not o.progress, unit="sample") as bar:
        if o.executor is None:
            for c in chunks:
                rows += _mc_task(c, *args)
                bar.update(len(c))
        else:
            futs = [(o.executor.submit(_mc_task, c, *args), c) for c in chunks]
            for f, c in futs:  # in submission order: works for concurrent.futures and dask futures alike
                rows += f.result()
                bar.update(len(c))
    return rows


def _mc_rows(rows: list, n: int) -> dict:
    """Per-sample arrays from the workers' rows."""
    out = dict(first_points=np.full((n, 3), np.nan), first_times=np.full(n, np.nan),
               rest_points=np.full((n, 3), np.nan), rest_times=np.full(n, np.nan), n_contacts=np.zeros(n, int),
               path_lengths=np.full(n, np.nan), status=[""] * n, messages=[""] * n)
    for i, st, fp, ftime, rp, rtime, k, length, m in rows:
        out["status"][i], out["messages"][i], out["first_times"][i] = st, m, ftime
        out["rest_times"][i], out["n_contacts"][i], out["path_lengths"][i] = rtime, k, length
        if fp is not None:
            out["first_points"][i] = fp
        out["rest_points"][i] = rp
    out["rested"] = np.array([s == "rest" for s in out["status"]])
    out["escaped"] = np.array([s == "escaped" for s in out["status"]])
    return out


def _mc_scatter(body, r0, nominal, got: dict, n: int) -> dict:
    """Tangent bases, offsets, covariances and semi-axes of the first contacts and rest points."""
    nan = (np.full((2, 3), np.nan), np.full((n, 2), np.nan), np.full((2, 2), np.nan), np.full(2, np.nan))
    has_first = np.isfinite(got["first_points"]).all(axis=1)
    fc = nominal.first_contact
    if fc is not None:
        fb = tangent_basis(fc.normal, fc.point - r0)
        first = (fb, *_scatter(got["first_points"], has_first, fc.point, fb))
    else:
        first = nan
    if nominal.success:
        rn = np.asarray(body.mesh.face_normals[nominal.rest_facet], float)
        rb = tangent_basis(rn, nominal.rest_point - r0)
        rest = (rb, *_scatter(got["rest_points"], got["rested"], nominal.rest_point, rb))
    else:
        rest = nan
    keys = ("basis", "offsets", "covariance", "semi_axes")
    return {**{f"first_{k}": v for k, v in zip(keys, first, strict=True)},
            **{f"rest_{k}": v for k, v in zip(keys, rest, strict=True)}}


def monte_carlo(body, r0, v0, *, contact: ContactModel | None = None, speed_sigma: float = 0.0,
                angle_sigma: float = 0.0, e_n_range=None, mu_range=None, n_samples: int, seed,
                disturbance=None, options: MonteCarloOptions | None = None, **run) -> TouchdownMonteCarlo:
    """Seeded Monte Carlo of first contacts and rest points over launch errors and contact parameters.

    Parameters
    ----------
    body : Body
        Its own field is used in the workers (shipped by content, see :func:`hopopt.campaigns.body_spec`).
    r0 : (3,) float [m]
    v0 : (3,) float [m/s]
        Nominal launch state.
    contact : ContactModel, optional
    speed_sigma : float
        Relative launch-speed error (1 sigma).
    angle_sigma : float [rad]
        Pointing error per perpendicular axis (1 sigma).
    e_n_range, mu_range : (low, high), optional
        Uniform ranges of the contact parameters (override the model's, also per-facet ones).
    n_samples : int
    seed : int or None
        Root seed (None: fresh entropy, recorded in ``seed``).
    disturbance : Force or sequence of Force, optional
        Forces besides gravity (:mod:`hopopt.dynamics.forces`: a binary's primary, SRP, ...) on every sample and
        the nominal, on the launch's clock (t = 0 at ``r0``; :func:`settle`). Shipped to the workers with the
        samples, so a process pool needs forces that pickle (the built-in kinds do).
    options : MonteCarloOptions, optional
        How it runs: ``executor``, ``chunksize``, ``first_contact_only``, ``settle_options``, ``progress``.
    **run
        The same fields as keywords (``executor=client``), overriding ``options``.

    Returns
    -------
    TouchdownMonteCarlo
    """
    from dataclasses import fields, replace

    from ..campaigns import body_spec

    t0 = time.perf_counter()
    names = {f.name for f in fields(MonteCarloOptions)}
    if set(run) - names:
        raise TypeError(f"monte_carlo() got unexpected keyword argument(s) {sorted(set(run) - names)}; "
                        f"run options: {', '.join(sorted(names))}")
    o = replace(options if options is not None else MonteCarloOptions(), **run)
    r0 = V.vector3(r0, "r0")
    v0 = V.vector3(v0, "v0", "m/s")
    model = contact if contact is not None else ContactModel()
    model.check(body)
    ss = V.nonnegative(speed_sigma, "speed_sigma")
    sa = V.nonnegative(angle_sigma, "angle_sigma", "rad")
    er = _check_range(e_n_range, "e_n_range", 0.0, 1.0)
    mr = _check_range(mu_range, "mu_range", 0.0, np.inf)
    n = V.positive_int(n_samples, "n_samples")
    seed = V.optional(V.nonnegative_int, seed, "seed")
    opts = _mc_settle_options(o)
    if disturbance is not None:
        from .settle import _disturbance

        opts["disturbance"] = list(_disturbance(disturbance, body))
    entropy = int(np.random.SeedSequence(seed).entropy)
    draws = [sample_launch(v0, i, entropy, ss, sa, er, mr, model) for i in range(n)]
    vel = np.stack([d[0] for d in draws])
    e_n = np.array([np.nan if d[1] is None else d[1] for d in draws])
    mu = np.array([np.nan if d[2] is None else d[2] for d in draws])
    spec = body_spec(body)
    n_workers = _mc_workers(o.executor)
    cs = max(1, int(np.ceil(n / (4 * n_workers)))) if o.chunksize is None else V.positive_int(o.chunksize, "chunksize")
    got = _mc_rows(_mc_run(o, n, cs, (spec, r0, vel, e_n, mu, model, opts)), n)
    nominal = settle(_worker_body(spec), r0, v0, contact=model, **opts)
    rested, escaped = got["rested"], got["escaped"]
    has_first = np.isfinite(got["first_points"]).all(axis=1)
    msgs = got["messages"]
    errors = sum(m.startswith("error") for m in msgs)
    enough = int(has_first.sum() if o.first_contact_only else rested.sum())
    ok = errors == 0 and enough >= 2
    msg = (f"{int(rested.sum())} at rest, {int(escaped.sum())} escaped, {int(has_first.sum())} with a first contact "
           f"of {n} (speed_sigma {ss:g}, angle_sigma {sa:g} rad, e_n {er or 'model'}, mu {mr or 'model'}, "
           f"{n_workers} workers)")
    if errors:
        first_err = next(m for m in msgs if m.startswith("error"))
        msg = f"{errors} samples raised (first: {first_err}); " + msg
    (log.info if ok else log.warning)("touchdown monte_carlo: %s", msg)
    return TouchdownMonteCarlo(
        launch_velocities=vel, e_n=e_n, mu=mu, **got, nominal=nominal, **_mc_scatter(body, r0, nominal, got, n),
        escape_probability=float(escaped.mean()), seed=entropy, n_samples=n, n_workers=n_workers, chunksize=cs,
        success=ok, message=msg, wall_time=time.perf_counter() - t0)
