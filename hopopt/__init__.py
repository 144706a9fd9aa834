"""hopopt: optimal ballistic hopping on small bodies with irregular gravity.

Units are SI (m, s, kg, rad) and vectors are in the body-fixed frame unless a
name says otherwise.
"""

from __future__ import annotations

import logging

from . import bodies
from .body import Body, MeshError

__version__ = "0.1.0"

__all__ = ["Body", "MeshError", "bodies", "__version__"]

logging.getLogger(__name__).addHandler(logging.NullHandler())
