"""Built-in bodies: analytic shapes, a generated Itokawa-like body, and the real Gaskell Itokawa model."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import trimesh

from ._validate import positive
from .body import Body
from .data import data_dir

#: Itokawa's published figures (Fujiwara et al. 2006; Gaskell model volume).
ITOKAWA_DENSITY = 1950.0  # kg/m^3
ITOKAWA_PERIOD = 12.132 * 3600.0  # s

_ITOKAWA_FILES = {
    "full": "itokawa_gaskell64q_m.obj",
    "4k": "itokawa_gaskell64q_dec4k_m.obj",
    "1k": "itokawa_gaskell64q_dec1k_m.obj",
}


def sphere(radius: float = 100.0, subdivisions: int = 3, *, density: float = 2000.0,
           rotation_period: float = float("inf")) -> Body:
    """Icosphere of circumscribed ``radius`` [m] (vertices on the sphere), 20 * 4**subdivisions facets."""
    radius = positive(radius, "radius", "m")
    mesh = trimesh.creation.icosphere(subdivisions=int(subdivisions), radius=radius)
    return Body(mesh, density, rotation_period, name=f"sphere{radius:g}m")


def ellipsoid(a: float, b: float, c: float, subdivisions: int = 3, *, density: float = 2000.0,
              rotation_period: float = float("inf")) -> Body:
    """Triaxial ellipsoid with semi-axes ``a``, ``b``, ``c`` [m] along x, y, z (vertices on the surface)."""
    axes = np.array([positive(a, "a", "m"), positive(b, "b", "m"), positive(c, "c", "m")])
    mesh = trimesh.creation.icosphere(subdivisions=int(subdivisions), radius=1.0)
    mesh = trimesh.Trimesh(mesh.vertices * axes, mesh.faces, process=False)
    return Body(mesh, density, rotation_period, name=f"ellipsoid{a:g}x{b:g}x{c:g}m")


def cube(side: float = 100.0, *, density: float = 2000.0, rotation_period: float = float("inf")) -> Body:
    """Cube of edge ``side`` [m] centred on the origin, 12 facets."""
    side = positive(side, "side", "m")
    mesh = trimesh.creation.box(extents=(side, side, side))
    return Body(mesh, density, rotation_period, name=f"cube{side:g}m")


def itokawa(path=None, resolution: str = "full", *, density: float = ITOKAWA_DENSITY,
            rotation_period: float = ITOKAWA_PERIOD) -> Body:
    """The Gaskell Itokawa shape model (Q=64, metres) from ``$HOPOPT_DATA/itokawa/``.

    Parameters
    ----------
    path : str or Path, optional
        An explicit file; default ``$HOPOPT_DATA/itokawa/<file for resolution>``.
    resolution : {"full", "4k", "1k"}
        49,152 facets, or the 4,000 / 1,000-facet decimations (tests only).

    Raises
    ------
    FileNotFoundError
        When the file is absent; the message names the file expected.
    """
    if resolution not in _ITOKAWA_FILES:
        raise ValueError(f"resolution={resolution!r}: use one of {sorted(_ITOKAWA_FILES)}")
    p = Path(path) if path is not None else data_dir() / "itokawa" / _ITOKAWA_FILES[resolution]
    if not p.exists():
        raise FileNotFoundError(
            f"Itokawa shape model not found at {p}. Expected {_ITOKAWA_FILES[resolution]} under "
            "$HOPOPT_DATA/itokawa/ (default ../shared/data beside the repo). The Gaskell Itokawa "
            "shape model is public NASA PDS data (HAY-A-AMICA-5-ITOKAWASHAPE-V1.0, ver64q).")
    return Body.from_file(p, density=density, rotation_period=rotation_period, units="m",
                          name=f"itokawa_{resolution}")
