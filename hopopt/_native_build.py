"""How hopopt's native library is built: sources, flags and vector variants (stdlib only).

Read by ``setup.py`` at install time (by file path: the build environment has no
NumPy) and by :mod:`hopopt._native` to tell a stale library from a current one in
a source checkout. Every variant is one complete shared library
``hopopt/_native_<variant><EXT_SUFFIX>`` holding every entry point; the loader
picks the widest one the running CPU supports (``hopopt_cpu_level``), so what is
built for others never depends on the build machine's CPU (no ``-march=native``).
"""

from __future__ import annotations

import hashlib
import platform
from pathlib import Path

#: translation units of every variant, relative to the ``hopopt`` package folder
SOURCES = ("_native.c", "gravity/_polyhedral.c", "gravity/_fast.c", "_dop853.c")
#: headers they include (part of the source hash)
HEADERS = ("gravity/_kernel.h", "gravity/_mvec.h")
#: flags of every variant; -fopenmp is dropped when the compiler lacks OpenMP
BASE_FLAGS = ("-O3", "-fno-math-errno", "-fopenmp")
LINK_FLAGS = ("-fopenmp",)
#: level returned by ``hopopt_cpu_level`` that each variant needs, and its extra flags (widest first).
#: avx2 is x86-64-v3's vector part (AVX2 + FMA, libmvec's 4-lane atan2/log1p); avx512 is x86-64-v4's.
X86_VARIANTS = (
    ("avx512", 2, ("-mavx512f", "-mavx512dq", "-mavx512bw", "-mavx512vl", "-mavx2", "-mfma")),
    ("avx2", 1, ("-mavx2", "-mfma")),
    ("scalar", 0, ()),
)


def is_x86_64() -> bool:
    return platform.machine().lower() in ("x86_64", "amd64")


def variants() -> tuple[tuple[str, int, tuple[str, ...]], ...]:
    """The variants built on this platform: all three on x86-64, the portable scalar one elsewhere."""
    return X86_VARIANTS if is_x86_64() else (("scalar", 0, ()),)


def source_hash(package_dir: Path) -> str:
    """SHA-256 (16 hex digits) of the sources and headers, as embedded in the library at build time."""
    h = hashlib.sha256()
    for name in (*SOURCES, *HEADERS):
        h.update(name.encode())
        h.update((Path(package_dir) / name).read_bytes())
    return h.hexdigest()[:16]
