"""Build and load the compiled polyhedral kernel (``_polyhedral.c``).

The kernel is independent of the mesh (the mesh is passed at run time), so it
is compiled once per source hash, compiler flags and platform, and cached in
``$HOPOPT_CACHE`` (default ``~/.cache/hopopt``). Without a working C compiler
:func:`load_kernel` returns ``None`` and the caller falls back to NumPy.
"""

from __future__ import annotations

import ctypes
import hashlib
import logging
import os
import platform
import shutil
import subprocess
import sys
import tempfile
from functools import lru_cache
from pathlib import Path

import numpy as np

log = logging.getLogger(__name__)

_HERE = Path(__file__).resolve().parent
_SOURCES = ("_polyhedral.c", "_kernel.h", "_mvec.h")
_FLAG_SETS = (
    ["-O3", "-march=native", "-fno-math-errno", "-fopenmp"],
    ["-O3", "-fno-math-errno", "-fopenmp"],
    ["-O3"],
)


def cache_dir() -> Path:
    """Folder that holds compiled kernels (``$HOPOPT_CACHE`` or ``~/.cache/hopopt``)."""
    root = os.environ.get("HOPOPT_CACHE")
    return Path(root) if root else Path.home() / ".cache" / "hopopt"


def _compiler() -> str | None:
    for name in (os.environ.get("CC"), "cc", "gcc", "clang"):
        if name and shutil.which(name):
            return name
    return None


def _key(cc: str, flags: list[str], sources: tuple[str, ...], directory: Path = _HERE) -> str:
    h = hashlib.sha256()
    for name in sources:
        h.update((directory / name).read_bytes())
    h.update(" ".join([cc, *flags, platform.machine(), platform.node(), sys.platform]).encode())
    return h.hexdigest()[:16]


def _compile(cc: str, flags: list[str], source: str, target: Path, directory: Path = _HERE) -> bool:
    target.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(dir=target.parent) as tmp:
        out = Path(tmp) / target.name
        cmd = [cc, *flags, "-fPIC", "-shared", "-o", str(out), str(directory / source), "-lm"]
        res = subprocess.run(cmd, capture_output=True, text=True)
        if res.returncode != 0:
            log.debug("compile failed (%s): %s", " ".join(cmd), res.stderr.strip())
            return False
        os.replace(out, target)  # atomic: concurrent builders never see half a file
    return True


_i64p = np.ctypeslib.ndpointer(np.int64, flags="C_CONTIGUOUS")
_f64p = np.ctypeslib.ndpointer(np.float64, flags="C_CONTIGUOUS")


def _bind(lib: ctypes.CDLL) -> ctypes.CDLL:
    f = lib.hopopt_poly_eval
    f.restype = ctypes.c_int
    f.argtypes = [
        ctypes.c_int64, _f64p, ctypes.c_void_p,
        ctypes.c_int64, _f64p,
        ctypes.c_int64, _i64p, _f64p, _f64p,
        ctypes.c_int64, _i64p, _f64p,
        ctypes.c_double, ctypes.c_int, ctypes.c_int, _f64p,
    ]
    lib.hopopt_max_threads.restype = ctypes.c_int
    return lib


def load_library(stem: str, sources: tuple[str, ...], directory: Path | None = None) -> ctypes.CDLL | None:
    """Compile ``sources[0]`` (which may include the other ``sources``) into a cached shared library.

    ``directory`` holds the sources (default: this package, ``hopopt/gravity``).

    Returns the loaded library, or ``None`` when there is no working C compiler
    or ``HOPOPT_NO_COMPILE=1`` is set. Callers bind the argument types.
    """
    if os.environ.get("HOPOPT_NO_COMPILE"):
        return None
    cc = _compiler()
    if cc is None:
        return None
    directory = _HERE if directory is None else Path(directory)
    for flags in _FLAG_SETS:
        target = cache_dir() / f"{stem}-{_key(cc, flags, sources, directory)}.so"
        if not target.exists():
            log.info("compiling %s with %s %s", sources[0], cc, " ".join(flags))
            if not _compile(cc, flags, sources[0], target, directory):
                continue
        try:
            return ctypes.CDLL(str(target))
        except OSError as exc:  # e.g. a stale or foreign file
            log.debug("could not load %s: %s", target, exc)
    return None


@lru_cache(maxsize=1)
def load_kernel() -> ctypes.CDLL | None:
    """Return the compiled polyhedral kernel, building it on first use; ``None`` if impossible.

    Set ``HOPOPT_NO_COMPILE=1`` to force the NumPy path.
    """
    lib = load_library("polyhedral", _SOURCES)
    return _bind(lib) if lib is not None else None
