"""Where hopopt finds the real shape models it does not ship (``HOPOPT_DATA``)."""

from __future__ import annotations

import os
from pathlib import Path

#: repository root when hopopt runs from a checkout (editable install)
REPO_ROOT = Path(__file__).resolve().parents[1]


def data_dir() -> Path:
    """Folder of real shape models: ``$HOPOPT_DATA``, default ``../shared/data`` beside the repo root."""
    env = os.environ.get("HOPOPT_DATA")
    if env:
        return Path(env).expanduser()
    return (REPO_ROOT / ".." / "shared" / "data").resolve()
