"""hopopt: optimal ballistic hopping on small bodies with irregular gravity.

Units are SI (m, s, kg, rad) and vectors are in the body-fixed frame unless a
name says otherwise.
"""

from __future__ import annotations

import logging

from . import bodies
from .body import Body, MeshError

__version__ = "0.1.0"

__all__ = ["Body", "MeshError", "bodies", "__version__", "solve_hop", "HopResult", "plan_path", "PlanResult"]

# imported on first use (keeps ``import hopopt`` light)
_LAZY = {"solve_hop": ".hop", "HopResult": ".hop", "plan_path": ".planning", "PlanResult": ".planning"}


def __getattr__(name):
    if name in _LAZY:
        import importlib
        return getattr(importlib.import_module(_LAZY[name], __name__), name)
    raise AttributeError(f"module 'hopopt' has no attribute {name!r}")

logging.getLogger(__name__).addHandler(logging.NullHandler())
