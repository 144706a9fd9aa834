"""Shape-model readers: trimesh formats and PDS plate files."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import trimesh


def read_shape(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """Vertices (nv, 3) float (file units) and faces (nf, 3) int of a shape file."""
    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"shape model {str(path)!r} does not exist")
    mesh = trimesh.load(path, force="mesh", process=False)
    return np.asarray(mesh.vertices, dtype=float), np.asarray(mesh.faces, dtype=np.int64)
