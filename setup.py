"""Build hopopt's native library at install time (``pip install .``, ``python -m build``).

The metadata is in ``pyproject.toml``; this file only declares the compiled part:
one complete shared library per vector variant (``hopopt/_native_<variant>*.so``:
scalar everywhere, plus AVX2+FMA and AVX-512 on x86-64), loaded with ctypes by
``hopopt/_native.py``, which picks the widest variant the running CPU supports.
No ``-march=native``: a wheel built here runs on any x86-64 (or any CPU of the
architecture it was built for). The recipe (sources, flags, variants) is
``hopopt/_native_build.py``.

Set ``HOPOPT_BUILD_VARIANTS=scalar`` (comma-separated names) to build fewer variants.
"""

from __future__ import annotations

import importlib.util
import os
import tempfile
from pathlib import Path

from setuptools import Extension, setup
from setuptools.command.build_ext import build_ext

HERE = Path(__file__).resolve().parent
_spec = importlib.util.spec_from_file_location("_native_build", HERE / "hopopt" / "_native_build.py")
recipe = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(recipe)


def _extensions() -> list[Extension]:
    digest = recipe.source_hash(HERE / "hopopt")
    wanted = os.environ.get("HOPOPT_BUILD_VARIANTS")
    wanted = {w.strip() for w in wanted.split(",")} | {"scalar"} if wanted else None
    exts = []
    for name, _level, flags in recipe.variants():
        if wanted is not None and name not in wanted:
            continue
        exts.append(Extension(
            f"hopopt._native_{name}",
            sources=[f"hopopt/{s}" for s in recipe.SOURCES],
            include_dirs=["hopopt/gravity"],
            depends=[f"hopopt/{s}" for s in recipe.HEADERS],
            define_macros=[("HOPOPT_VARIANT", f'"{name}"'), ("HOPOPT_SOURCE_HASH", f'"{digest}"')],
            extra_compile_args=[*recipe.BASE_FLAGS, *flags],
            extra_link_args=list(recipe.LINK_FLAGS),
            libraries=["m"],
        ))
    return exts


class BuildNative(build_ext):
    """build_ext for ctypes libraries: own object folder per variant, OpenMP only when it works,
    vector variants optional (the scalar one is required)."""

    def _compiles(self, flags: list[str]) -> bool:
        with tempfile.TemporaryDirectory() as tmp:
            src = Path(tmp) / "probe.c"
            src.write_text("#include <omp.h>\nint main(void) { return omp_get_max_threads() > 0 ? 0 : 1; }\n")
            try:
                objs = self.compiler.compile([str(src)], output_dir=tmp, extra_postargs=flags)
                self.compiler.link_executable(objs, "probe", output_dir=tmp, extra_postargs=flags)
            except Exception:  # noqa: BLE001 - any failure means "no OpenMP"
                return False
        return True

    def build_extensions(self):
        if self.compiler.compiler_type != "unix":
            raise RuntimeError(f"hopopt's native library is built with a GCC/Clang-style compiler; "
                               f"found {self.compiler.compiler_type!r}")
        if not self._compiles(["-fopenmp"]):
            self.announce("hopopt: the C compiler has no OpenMP; building single-threaded kernels", 3)
            for ext in self.extensions:
                ext.extra_compile_args = [f for f in ext.extra_compile_args if f != "-fopenmp"]
                ext.extra_link_args = [f for f in ext.extra_link_args if f != "-fopenmp"]
        super().build_extensions()

    def build_extension(self, ext):
        temp = self.build_temp
        self.build_temp = os.path.join(temp, ext.name.rsplit(".", 1)[-1])  # same sources, other flags
        try:
            super().build_extension(ext)
        except Exception as exc:  # noqa: BLE001
            if ext.name.endswith("_scalar"):
                raise RuntimeError(f"hopopt's native library could not be built ({exc}); a C compiler "
                                   "(gcc or clang) is needed to install hopopt from source") from exc
            self.warn(f"hopopt: skipping the {ext.name} variant ({exc}); the scalar one is used on such CPUs")
            target = self.get_ext_fullpath(ext.name)
            if os.path.exists(target):
                os.remove(target)
        finally:
            self.build_temp = temp


setup(ext_modules=_extensions(), cmdclass={"build_ext": BuildNative})
