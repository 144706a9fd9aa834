"""Argument checks shared by the public API: messages name the argument, the value and the fix."""

from __future__ import annotations

import numpy as np


def as_points(r, name: str = "r") -> tuple[np.ndarray, bool]:
    """Return ``r`` as a C-contiguous (n, 3) float array and whether it was a single (3,) point.

    Raises
    ------
    ValueError
        If ``r`` is not (3,) or (n, 3), or holds a NaN or infinity.
    """
    a = np.asarray(r, dtype=np.float64)
    single = a.ndim == 1
    if single:
        a = a[None, :]
    if a.ndim != 2 or a.shape[1] != 3:
        raise ValueError(f"{name} must have shape (3,) or (n, 3) [m], got shape {np.shape(r)}")
    if not np.all(np.isfinite(a)):
        bad = np.argwhere(~np.isfinite(a).all(axis=1)).ravel()
        raise ValueError(f"{name} holds non-finite values at row(s) {bad[:5].tolist()}: {a[bad[0]].tolist()}; "
                         "pass finite coordinates in metres")
    return np.ascontiguousarray(a), single


def positive(value, name: str, unit: str) -> float:
    """Return ``value`` as a float, raising ``ValueError`` unless it is finite and > 0."""
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a positive number [{unit}], got {value!r}") from None
    if not np.isfinite(v) or v <= 0:
        raise ValueError(f"{name} must be finite and > 0 [{unit}], got {value!r}")
    return v
