"""The gravity-model interface shared by every field hopopt evaluates."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class GravityEval:
    """Gravity at n field points (body frame, SI units).

    Attributes
    ----------
    potential : (n,) float [m^2/s^2]
        U, positive, U -> GM/|r| far away (Werner & Scheeres sign convention).
    acceleration : (n, 3) float [m/s^2]
        g = grad U.
    gradient : (n, 3, 3) float [1/s^2] or None
        grad grad U (symmetric); ``None`` when not requested.
    laplacian : (n,) float [1/s^2]
        -4 pi G rho inside, 0 outside, -2 pi G rho on a facet.
    """

    potential: np.ndarray
    acceleration: np.ndarray
    gradient: np.ndarray | None
    laplacian: np.ndarray


class GravityModel:
    """Base class: subclasses implement :meth:`_evaluate` on validated (n, 3) points."""

    #: short name used in results and reports ("exact", "fast", "point_mass", ...)
    name = "abstract"

    def evaluate(self, points: np.ndarray, tensor: bool = False) -> GravityEval:
        """Evaluate at ``points`` (n, 3) float [m]; ``tensor`` adds the gradient.

        Anything but a (n, 3) float64 array is checked first (``ValueError`` naming ``points``).
        """
        if not (type(points) is np.ndarray and points.dtype == np.float64 and points.ndim == 2
                and points.shape[1] == 3):
            if isinstance(points, np.ndarray) and points.ndim == 2 and points.shape[1] != 3:
                raise ValueError(f"points must have shape (n, 3) [m], got shape {points.shape}")
            from .._validate import as_points

            points, _ = as_points(points, "points")
        return self._evaluate(points, tensor)

    def _evaluate(self, points: np.ndarray, tensor: bool) -> GravityEval:  # pragma: no cover
        raise NotImplementedError
