"""``python -m hopopt.io [folder]``: regenerate the built-in shape files (default: the repository's ``data/``)."""

from __future__ import annotations

import logging
import sys

from ..bodies import write_builtin_shapes
from ..data import REPO_ROOT

logging.basicConfig(level=logging.INFO, format="%(message)s")
write_builtin_shapes(sys.argv[1] if len(sys.argv) > 1 else REPO_ROOT / "data")
