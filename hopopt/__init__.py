"""hopopt: optimal ballistic hopping on small bodies with irregular gravity.

Units are SI (m, s, kg, rad) and vectors are in the body-fixed frame unless a
name says otherwise.

``import hopopt`` is light: :class:`Body`, :class:`MeshError` and :mod:`hopopt.bodies`
are imported at once; every other name of :data:`__all__` (the solvers, their result
and error types, and the subpackages ``swarm``, ``campaigns``, ``localization``,
``dynamics``, ``lambert``, ``plot``, ...) is imported on first use.
"""

from __future__ import annotations

import importlib
import logging

from . import bodies
from .body import Body, MeshError

__version__ = "0.1.0"

#: name -> module that defines it (relative), imported on first attribute access
_LAZY = {
    # solvers
    "solve_hop": ".hop", "plan_path": ".planning", "propagate": ".dynamics",
    # results
    "HopResult": ".hop", "PlanResult": ".planning", "Trajectory": ".dynamics", "SwarmResult": ".swarm",
    "ReachabilityResult": ".campaigns", "DispersionResult": ".campaigns", "ICPResult": ".localization",
    "TrackResult": ".localization", "RRTResult": ".planning.rrt", "EAResult": ".planning.evolution",
    "RefineResult": ".planning.refine",
    "SettleResult": ".touchdown", "ContactModel": ".touchdown",
    # options and limits
    "HopOptions": ".hop", "SearchOptions": ".planning", "EAOptions": ".planning", "VerifyOptions": ".planning",
    "HopLimits": ".constraints", "Violation": ".constraints",
    "RefineOptions": ".planning.refine", "IpoptOptions": ".planning.refine", "SCPOptions": ".planning.scp",
    "EvolveOptions": ".planning.evolution",
    # errors
    "HopError": ".hop", "LambertError": ".lambert", "ShapeFormatError": ".io.shapes",
    "ResultFileError": ".io.results", "NativeLibraryError": "._native",
    "LaunchErrorModel": ".launch_error",
}
#: subpackages and modules reachable as attributes (``hopopt.swarm.deploy(...)`` after ``import hopopt``)
_SUBMODULES = ("campaigns", "data", "dynamics", "geometry", "gravity", "hop", "io", "lambert", "localization",
               "planning", "plot", "swarm",
               "touchdown", "constraints")

__all__ = ["Body", "MeshError", "bodies", "__version__", *_LAZY, *_SUBMODULES]


def __getattr__(name):
    if name in _LAZY:
        value = getattr(importlib.import_module(_LAZY[name], __name__), name)
    elif name in _SUBMODULES:
        value = importlib.import_module(f".{name}", __name__)
    else:
        raise AttributeError(f"module 'hopopt' has no attribute {name!r}")
    globals()[name] = value  # later look-ups skip __getattr__
    return value


def __dir__():
    return sorted(set(globals()) | set(__all__))


logging.getLogger(__name__).addHandler(logging.NullHandler())
