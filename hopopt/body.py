"""A small body: closed triangle mesh, constant density, uniform spin about +z."""

from __future__ import annotations

import logging
import warnings
from functools import cached_property
from pathlib import Path

import numpy as np
import trimesh

from . import _config
from ._validate import as_points, positive
from .gravity.model import GravityEval, GravityModel

log = logging.getLogger(__name__)

_UNITS = {"m": 1.0, "km": 1000.0}


class MeshError(ValueError):
    """A shape model that cannot be used as a body (open, inconsistent, degenerate)."""


def _check_mesh(mesh: trimesh.Trimesh, name: str) -> trimesh.Trimesh:
    if len(mesh.faces) < 4:
        raise MeshError(f"{name}: mesh has {len(mesh.faces)} facets; a closed body needs at least 4")
    finite = np.isfinite(mesh.vertices).all(axis=1)
    if not finite.all():
        raise MeshError(f"{name}: {int((~finite).sum())} vertices hold NaN or infinite coordinates "
                        f"(first: row {int(np.argmin(finite))}); fix the shape model")
    if not mesh.is_watertight:
        _, uses = np.unique(mesh.edges_sorted, axis=0, return_counts=True)
        n_open, n_multi = int((uses == 1).sum()), int((uses > 2).sum())
        raise MeshError(
            f"{name}: mesh is not watertight (closed): {n_open} open (boundary) edges and {n_multi} edges "
            f"shared by more than two facets, among {len(mesh.faces)} facets; fill the holes "
            "(trimesh: mesh.fill_holes()) or fix the shape model")
    if not mesh.is_winding_consistent:
        raise MeshError(
            f"{name}: facet winding is inconsistent (neighbouring facets disagree on orientation); "
            "fix it with trimesh.repair.fix_winding(mesh)")
    with np.errstate(invalid="ignore", divide="ignore"):  # trimesh divides by the volume (centre of mass)
        vol = float(mesh.volume)
    if not np.isfinite(vol) or abs(vol) < 1e-12 * float(mesh.scale) ** 3:
        raise MeshError(f"{name}: mesh encloses zero volume ({vol:.3g} m^3): it is flat or degenerate; "
                        "check the shape model (and that no axis was scaled to zero)")
    if vol < 0:
        warnings.warn(f"{name}: facet normals point inward (volume {vol:.4g} m^3); flipping them",
                      UserWarning, stacklevel=3)
        mesh = trimesh.Trimesh(mesh.vertices, mesh.faces[:, ::-1], process=False)
    return mesh


#: cached properties that depend only on the mesh (and density), shared by with_gravity's bodies
_MESH_CACHES = ("volume", "center_of_mass", "normal_radius", "radius", "surface")


class Body:
    """A constant-density small body rotating uniformly about its body +z axis.

    Parameters
    ----------
    mesh : trimesh.Trimesh
        Closed, consistently wound triangle mesh in the body-fixed frame [m].
        Inward-facing meshes are flipped with a warning.
    density : float [kg/m^3]
    rotation_period : float [s]
        Sidereal period; the spin is omega = (0, 0, 2 pi / period) [rad/s].
        ``float('inf')`` gives a non-rotating body.
    name : str
    gravity : GravityModel or None
        Field to evaluate; default the exact polyhedral field of ``mesh``.

    Examples
    --------
    >>> from hopopt import bodies
    >>> b = bodies.sphere(100.0, density=2000.0)
    >>> round(b.gm, 4)
    0.5559
    """

    def __init__(self, mesh: trimesh.Trimesh, density: float, rotation_period: float, *,
                 name: str = "body", gravity: GravityModel | None = None, validate: bool = True):
        if not isinstance(mesh, trimesh.Trimesh):
            raise TypeError(f"mesh must be a trimesh.Trimesh, got {type(mesh).__name__}")
        self.name = str(name)
        self.density = positive(density, "density", "kg/m^3")
        try:
            period = float(rotation_period)
        except (TypeError, ValueError):
            raise ValueError(f"rotation_period must be a number [s], got {rotation_period!r}") from None
        if not (period > 0):
            raise ValueError(f"rotation_period must be > 0 [s] (inf for no spin), got {rotation_period!r}")
        self.rotation_period = period
        self.mesh = _check_mesh(mesh, self.name) if validate else mesh
        self._gravity = gravity

    # ------------------------------------------------------------------ construction
    @classmethod
    def from_file(cls, path, *, density: float, rotation_period: float, units: str = "m",
                  name: str | None = None) -> Body:
        """Read a shape model: OBJ/PLY/STL (trimesh) or a PDS plate file (``.tab``, ICQ grid).

        Parameters
        ----------
        path : str or Path
        density : float [kg/m^3]
        rotation_period : float [s]
        units : {"m", "km"}
            Length unit of the file; vertices are converted to metres. A mesh
            whose extent suggests the other unit raises a warning.
        name : str, optional
            Default: the file name without extension.
        """
        from .io.shapes import read_shape  # local: keeps import of hopopt light

        if units not in _UNITS:
            raise ValueError(f"units={units!r}: use 'm' or 'km'")
        path = Path(path)
        vertices, faces = read_shape(path)
        vertices = vertices * _UNITS[units]
        extent = float(np.ptp(vertices, axis=0).max())
        if units == "m" and extent < _config.KM_SUSPECT_EXTENT:
            warnings.warn(f"{path.name}: largest extent is {extent:.3g} m; if the file is in km pass units='km'",
                          UserWarning, stacklevel=2)
        if units == "km" and extent > 1e6:
            warnings.warn(f"{path.name}: largest extent is {extent:.3g} m after km->m; "
                          "if the file is in metres pass units='m'", UserWarning, stacklevel=2)
        mesh = trimesh.Trimesh(vertices, faces, process=True)
        return cls(mesh, density, rotation_period, name=name or path.stem)

    def with_gravity(self, kind: str | GravityModel = "exact", **options) -> Body:
        """A body sharing this mesh that evaluates another field.

        Parameters
        ----------
        kind : {"exact", "fast", "point_mass"} or GravityModel
            ``"exact"``: polyhedral (Werner & Scheeres); ``"fast"``: the
            planning-speed field (see :mod:`hopopt.gravity.fast`);
            ``"point_mass"``: GM/|r| about the centre of mass.
        **options
            Passed to the model's constructor.
        """
        if isinstance(kind, GravityModel):
            model = kind
        elif kind == "exact":
            from .gravity.polyhedral import PolyhedralGravity
            model = PolyhedralGravity(self.mesh.vertices, self.mesh.faces, self.density, **options)
        elif kind == "point_mass":
            from .gravity.pointmass import PointMassGravity
            model = PointMassGravity(self.gm, self.center_of_mass, **options)
        elif kind == "fast":
            from .gravity.fast import FastGravity
            model = FastGravity(self, **options)
        else:
            raise ValueError(f"kind={kind!r}: use 'exact', 'fast', 'point_mass' or a GravityModel")
        out = Body(self.mesh, self.density, self.rotation_period, name=self.name, gravity=model, validate=False)
        # the mesh is shared: so are whatever of its derived quantities this body has computed already
        # (the surface query's trees take ~50 ms to build on the full Itokawa model)
        for key in _MESH_CACHES:
            if key in self.__dict__:
                out.__dict__[key] = self.__dict__[key]
        return out

    # ------------------------------------------------------------------ properties
    @property
    def gravity(self) -> GravityModel:
        """The field this body evaluates (exact polyhedral by default)."""
        if self._gravity is None:
            from .gravity.polyhedral import PolyhedralGravity
            self._gravity = PolyhedralGravity(self.mesh.vertices, self.mesh.faces, self.density)
        return self._gravity

    @cached_property
    def volume(self) -> float:
        """Enclosed volume [m^3]."""
        return float(self.mesh.volume)

    @property
    def mass(self) -> float:
        """Mass [kg] = density * volume."""
        return self.density * self.volume

    @property
    def gm(self) -> float:
        """Gravitational parameter G M [m^3/s^2]."""
        return _config.G * self.mass

    @cached_property
    def center_of_mass(self) -> np.ndarray:
        """(3,) float [m], uniform density."""
        return np.asarray(self.mesh.center_mass, dtype=float)

    @property
    def spin_rate(self) -> float:
        """|omega| [rad/s] (0 for an infinite period)."""
        return 2.0 * np.pi / self.rotation_period

    @property
    def omega(self) -> np.ndarray:
        """(3,) float [rad/s], spin vector (0, 0, 2 pi / rotation_period)."""
        return np.array([0.0, 0.0, self.spin_rate])

    @cached_property
    def exact(self) -> Body:
        """This body with the exact polyhedral field (itself if it already has it)."""
        if self.gravity.name == "exact":
            return self
        return self.with_gravity("exact")

    @cached_property
    def fast(self) -> Body:
        """This body with the planning-speed field, default options (itself if it already has one).

        Built on first use and kept: the tree of the full Gaskell Itokawa model takes ~0.3 s.
        """
        if self.gravity.name == "fast":
            return self
        return self.with_gravity("fast")

    @cached_property
    def normal_radius(self) -> float:
        """Radius [m] over which local surface normals are averaged: the mean edge length."""
        return float(self.mesh.edges_unique_length.mean())

    @cached_property
    def radius(self) -> float:
        """Circumscribing radius about the origin [m]."""
        return float(np.sqrt((self.mesh.vertices**2).sum(1)).max())

    # ------------------------------------------------------------------ gravity
    def evaluate(self, r, tensor: bool = False) -> GravityEval:
        """Potential, acceleration, (optionally) gradient and Laplacian at ``r`` (3,) or (n, 3) [m]."""
        pts, _ = as_points(r)
        return self.gravity.evaluate(pts, tensor)

    def potential(self, r) -> np.ndarray | float:
        """U(r) [m^2/s^2], positive (U -> GM/|r| far away); ``r`` (3,) or (n, 3) [m]."""
        pts, single = as_points(r)
        U = self.gravity.evaluate(pts, False).potential
        return float(U[0]) if single else U

    def acceleration(self, r) -> np.ndarray:
        """g(r) = grad U, (3,) or (n, 3) [m/s^2]."""
        pts, single = as_points(r)
        g = self.gravity.evaluate(pts, False).acceleration
        return g[0] if single else g

    def gravity_gradient(self, r) -> np.ndarray:
        """grad grad U, (3, 3) or (n, 3, 3) [1/s^2], symmetric."""
        pts, single = as_points(r)
        T = self.gravity.evaluate(pts, True).gradient
        return T[0] if single else T

    def laplacian(self, r) -> np.ndarray | float:
        """Laplacian of U [1/s^2]: -4 pi G rho inside, 0 outside."""
        pts, single = as_points(r)
        lap = self.gravity.evaluate(pts, False).laplacian
        return float(lap[0]) if single else lap

    def escape_speed(self, r) -> np.ndarray | float:
        """Speed that reaches zero energy from ``r``: sqrt(2 |U(r)|) [m/s].

        This is the paper's escape constraint. It ignores the body's spin: in
        the rotating frame a launch along the spin's tangential velocity
        escapes with less (see :meth:`rotating_escape_speed` in the docs).
        """
        U = self.potential(r)
        return np.sqrt(2.0 * np.abs(U))

    def gravity_function(self, kind: str = "callback"):
        """CasADi ``Function`` r (3,) -> (U, g (3,)); its Jacobian of g is the gradient tensor.

        Parameters
        ----------
        kind : {"callback", "symbolic"}
            ``"callback"`` wraps this body's numeric field (fast; first
            derivatives exact from the analytic tensor); ``"symbolic"`` builds
            per-edge and per-facet SX kernels ``map``ped and summed, so any
            derivative order is available (exact field only).
        """
        from .gravity import symbolic
        return symbolic.gravity_function(self, kind)

    # ------------------------------------------------------------------ surface
    @cached_property
    def surface(self):
        """Exact closest-point / signed-height queries (:class:`hopopt.geometry.SurfaceQuery`)."""
        from .geometry import SurfaceQuery
        return SurfaceQuery(self.mesh)

    def closest_point(self, r) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Closest surface points, distances [m] and facet indices for ``r`` (n, 3) or (3,)."""
        pts, single = as_points(r)
        p, d, f = self.surface.closest(pts)
        if single:
            return p[0], d[0], f[0]
        return p, d, f

    def contains(self, r) -> np.ndarray | bool:
        """True where ``r`` is inside the body (solid-angle test: exact for closed meshes)."""
        pts, single = as_points(r)
        inside = self.mesh.contains(pts)
        return bool(inside[0]) if single else inside

    def signed_height(self, r) -> np.ndarray | float:
        """Distance to the surface [m], negative inside the body."""
        pts, single = as_points(r)
        h, _ = self.surface.signed_height(pts)
        return float(h[0]) if single else h

    def surface_normal(self, r) -> np.ndarray:
        """Outward unit normal of the facet closest to ``r``, (3,) or (n, 3)."""
        pts, single = as_points(r)
        _, _, f = self.surface.closest(pts)
        n = self.mesh.face_normals[f]
        return n[0] if single else n

    def sample_surface(self, n: int, seed=None) -> tuple[np.ndarray, np.ndarray]:
        """``n`` area-weighted random surface points (n, 3) [m] and their facet indices."""
        rng = np.random.default_rng(seed)
        areas = self.mesh.area_faces
        f = rng.choice(len(areas), size=int(n), p=areas / areas.sum())
        u, v = rng.random(n), rng.random(n)
        flip = u + v > 1
        u[flip], v[flip] = 1 - u[flip], 1 - v[flip]
        tri = self.mesh.triangles[f]
        p = tri[:, 0] + u[:, None] * (tri[:, 1] - tri[:, 0]) + v[:, None] * (tri[:, 2] - tri[:, 0])
        return p, f

    def __repr__(self) -> str:
        return (f"Body({self.name!r}, {len(self.mesh.faces)} facets, density={self.density:g} kg/m^3, "
                f"period={self.rotation_period / 3600:g} h, gravity={self.gravity.name})")
