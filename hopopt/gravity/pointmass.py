"""Point-mass field GM/|r - c| (the two-body stand-in used by Lambert and tests)."""

from __future__ import annotations

import numpy as np

from .model import GravityEval, GravityModel


class PointMassGravity(GravityModel):
    """U = GM/|r - c|, g = -GM (r - c)/|r - c|^3.

    Parameters
    ----------
    gm : float [m^3/s^2]
    center : (3,) float [m]
    """

    name = "point_mass"

    def __init__(self, gm: float, center=(0.0, 0.0, 0.0)):
        self.gm = float(gm)
        self.center = np.asarray(center, dtype=float)
        self.evaluations = 0

    def _evaluate(self, points: np.ndarray, tensor: bool) -> GravityEval:
        if not np.isfinite(points).all():
            raise ValueError("points hold non-finite values; pass finite coordinates in metres")
        self.evaluations += len(points)
        d = points - self.center
        r2 = np.einsum("ij,ij->i", d, d)
        r = np.sqrt(r2)
        U = self.gm / r
        g = -self.gm * d / (r**3)[:, None]
        T = None
        if tensor:
            T = self.gm * (3 * np.einsum("ki,kj->kij", d, d) / (r**5)[:, None, None]
                           - np.eye(3) / (r**3)[:, None, None])
        return GravityEval(U, g, T, np.zeros(len(points)))
