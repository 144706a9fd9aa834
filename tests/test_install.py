"""hopopt installs like real software: the native library is built at install time and needs nothing at run time.

- with no C compiler on the PATH, hopopt computes the same gravity, hops and plans (same library, same numbers);
- an unwritable home and cache folder break nothing (nothing is written at run time);
- every vector variant built for this CPU gives the same field (to round-off);
- the loader names the fix for a missing, stale or foreign library, and each slower fallback warns once;
- the sdist holds what the build needs, and the wheel built from it works from another folder without sources
  (and its scalar variant uses no AVX, the AVX2 one no AVX-512: nothing is tuned to the build machine).
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest

from hopopt import _native, _native_build

ROOT = Path(__file__).resolve().parents[1]

#: gravity (exact and fast), one hop and one small plan on itokawa_like, printed as JSON
PROBE = r"""
import json, sys, warnings
import numpy as np
warnings.simplefilter("error", RuntimeWarning)  # a slower fallback would warn: make it fail
import hopopt
from hopopt import _native, bodies

body = bodies.itokawa_like()
rng = np.random.default_rng(7)
d = rng.normal(size=(40, 3))
d /= np.linalg.norm(d, axis=1)[:, None]
pts = d * rng.uniform(0.6, 12.0, size=(40, 1)) * body.radius
ev = body.gravity.evaluate(pts, True)
fast = body.fast.gravity.evaluate(pts, False)
out = {"variant": _native.library().variant, "hopopt": hopopt.__file__, "r": np.linalg.norm(pts, axis=1).tolist(),
       "U": ev.potential.tolist(), "g": ev.acceleration.tolist(), "T": ev.gradient.tolist(),
       "fast_g": fast.acceleration.tolist(), "radius": body.radius}
if "--hop" in sys.argv:
    hop = hopopt.solve_hop(body, body.mesh.vertices[0], body.mesh.vertices[100], tof=3600.0)
    a = body.closest_point(np.array([-150.0, 40.0, 60.0]))[0].reshape(3)
    b = body.closest_point(np.array([-60.0, 90.0, 60.0]))[0].reshape(3)
    plan = hopopt.plan_path(body, a, b, max_hop=50.0, method="rrt", seed=0)
    out.update(v0=hop.v0.tolist(), hop_iterations=hop.iterations, plan_dv=plan.total_dv, plan_hops=plan.n_hops,
               plan_nodes=np.asarray(plan.nodes).tolist())
print("RESULT " + json.dumps(out))
"""


def _python(code: str, *args: str, env: dict | None = None, cwd=None, timeout=600) -> dict:
    """Run ``code`` in a fresh interpreter that imports the hopopt under test (from any ``cwd``)."""
    import hopopt

    base = {k: v for k, v in os.environ.items() if k not in ("HOPOPT_SIMD", "HOPOPT_NO_NATIVE")}
    base["PYTHONPATH"] = os.pathsep.join([str(Path(hopopt.__file__).resolve().parents[1]),
                                          *filter(None, [os.environ.get("PYTHONPATH")])])
    res = subprocess.run([sys.executable, "-c", code, *args], capture_output=True, text=True, timeout=timeout,
                         env={**base, "OPENBLAS_NUM_THREADS": "1", "MPLBACKEND": "Agg", **(env or {})},
                         cwd=cwd, stdin=subprocess.DEVNULL)
    assert res.returncode == 0, f"exit {res.returncode}:\n{res.stdout[-2000:]}\n{res.stderr[-4000:]}"
    line = [x for x in res.stdout.splitlines() if x.startswith("RESULT ")][-1]
    return json.loads(line[len("RESULT "):])


def _no_compiler_path(tmp_path) -> str:
    """A PATH without cc/gcc/clang (only this Python's folder, which has no compiler in a virtualenv)."""
    bindir = tmp_path / "bin"
    bindir.mkdir(exist_ok=True)
    for tool in ("cc", "gcc", "clang"):
        assert not (bindir / tool).exists()
    return str(bindir)


@pytest.fixture(scope="module")
def reference():
    """The probe in a normal environment (this process's PATH, home and cache)."""
    return _python(PROBE, "--hop", cwd=ROOT)


def test_same_gravity_hops_and_plans_without_a_compiler(reference, tmp_path):
    path = _no_compiler_path(tmp_path)
    got = _python(PROBE, "--hop", env={"PATH": path, "CC": "/nonexistent/cc"}, cwd=ROOT)
    assert shutil.which("cc", path=path) is None and shutil.which("gcc", path=path) is None
    assert got["variant"] == reference["variant"]
    for key in ("U", "g", "T", "fast_g"):
        a, b = np.asarray(got[key]), np.asarray(reference[key])
        scale = np.abs(b).reshape(len(b), -1).max(1).reshape((-1,) + (1,) * (b.ndim - 1))
        assert np.all(np.abs(a - b) <= 1e-12 * scale), key
    np.testing.assert_allclose(got["v0"], reference["v0"], rtol=1e-12)
    assert got["hop_iterations"] == reference["hop_iterations"]
    assert got["plan_hops"] == reference["plan_hops"]
    np.testing.assert_allclose(got["plan_dv"], reference["plan_dv"], rtol=1e-12)
    np.testing.assert_allclose(got["plan_nodes"], reference["plan_nodes"], rtol=0, atol=1e-9)


def test_unwritable_home_and_cache_break_nothing(reference, tmp_path):
    # /proc refuses new entries even to root, so nothing can be written under these folders
    env = {"HOME": "/proc/hopopt-no-home", "XDG_CACHE_HOME": "/proc/hopopt-no-cache",
           "XDG_CONFIG_HOME": "/proc/hopopt-no-config", "XDG_DATA_HOME": "/proc/hopopt-no-data",
           "HOPOPT_CACHE": "/proc/hopopt-no-cache", "MPLCONFIGDIR": "/proc/hopopt-no-mpl"}
    code = PROBE + r"""
from hopopt import plot
import tempfile, pathlib
d = pathlib.Path(tempfile.mkdtemp())
plot.save_figure(plot.plot_body(body, color_by=None), d / "body.png")
print("RESULT " + json.dumps({**out, "png": (d / "body.png").stat().st_size}))
"""
    got = _python(code, env=env, cwd="/")
    assert got["png"] > 1000
    np.testing.assert_allclose(got["g"], reference["g"], rtol=1e-12, atol=0)


def _variants_here() -> list[str]:
    level = _native.library().hopopt_cpu_level()
    return [name for name, need, _ in _native_build.variants() if need <= level and _native._path(name) is not None]


@pytest.mark.parametrize("variant", [v[0] for v in _native_build.variants()])
def test_every_vector_variant_gives_the_same_field(reference, variant):
    """Variants differ only in rounding (vector vs scalar atan2/log1p, FMA): 1e-12 relative up to 3 radii, where the
    hops are; farther out the double sums' cancellation grows as (r/R)^2 for any implementation, bound 1e-13 (r/R)^2."""
    if _native._path(variant) is None:
        pytest.skip(f"the {variant} variant was not built on this platform")
    if variant not in _variants_here():
        pytest.skip(f"this CPU cannot run the {variant} variant (hopopt_cpu_level "
                    f"{_native.library().hopopt_cpu_level()})")
    got = _python(PROBE, env={"HOPOPT_SIMD": variant}, cwd=ROOT)
    assert got["variant"] == variant
    rr = np.asarray(reference["r"]) / reference["radius"]
    bound = np.maximum(1e-12, 1e-13 * rr**2)
    for key in ("U", "g", "T"):
        a, b = np.asarray(got[key]), np.asarray(reference[key])
        err = np.abs(a - b).reshape(len(b), -1).max(1) / np.abs(b).reshape(len(b), -1).max(1)
        assert np.all(err <= bound), (key, err.max(), rr[np.argmax(err / bound)])
    np.testing.assert_allclose(got["fast_g"], reference["fast_g"], rtol=1e-11,
                               atol=1e-12 * np.abs(reference["fast_g"]).max())


# ------------------------------------------------------------------------------------------ the loader
def test_loader_names_the_fix_for_missing_stale_and_foreign_libraries(tmp_path, monkeypatch):
    monkeypatch.setattr(_native, "PACKAGE_DIR", tmp_path)
    with pytest.raises(_native.NativeLibraryError, match=r"missing.*(pip install|reinstall)"):
        _native._open("scalar")
    suffix = _native.importlib.machinery.EXTENSION_SUFFIXES[0]
    (tmp_path / f"_native_scalar{suffix}").write_bytes(b"not a shared library")
    with pytest.raises(_native.NativeLibraryError, match=r"cannot be loaded.*(pip install|reinstall)"):
        _native._open("scalar")
    monkeypatch.undo()
    monkeypatch.setitem(_native.ABI, "hopopt_native_abi", 999)
    with pytest.raises(_native.NativeLibraryError, match=r"stale.*999.*(pip install|reinstall)"):
        _native._open("scalar")
    monkeypatch.undo()
    monkeypatch.setitem(_native.ENTRY_POINTS, "hopopt_entry_point_of_the_future", (_native._int, ()))
    with pytest.raises(_native.NativeLibraryError, match=r"stale.*lacks an entry point"):
        _native._open("scalar")


def test_every_table_entry_is_bound():
    lib = _native.library()
    for name, proto in _native.ENTRY_POINTS.items():
        assert lib.address(name) > 0, name
        if proto is not None:
            assert getattr(lib, name).argtypes == list(proto[1]), name
    assert lib.hopopt_native_variant().decode() == lib.variant
    assert {k: getattr(lib, k)() for k in _native.ABI} == _native.ABI


def test_bad_simd_choice_is_a_clear_error(monkeypatch):
    monkeypatch.setenv("HOPOPT_SIMD", "sse9")
    _native.reset()
    try:
        with pytest.raises(_native.NativeLibraryError, match="HOPOPT_SIMD='sse9'"):
            _native.library()
    finally:
        monkeypatch.delenv("HOPOPT_SIMD")
        _native.reset()


def test_without_the_library_each_fallback_warns_once_and_the_fast_field_raises():
    code = r"""
import json, warnings
import numpy as np
warnings.simplefilter("always")
import hopopt
from hopopt import bodies
from hopopt.planning.plan import _resolve_search_body
body = bodies.ellipsoid(120.0, 80.0, 60.0, subdivisions=2)
with warnings.catch_warnings(record=True) as rec:
    warnings.simplefilter("always")
    r0 = body.closest_point(np.array([130.0, 0.0, 0.0]))[0].reshape(3)
    rf = body.closest_point(np.array([0.0, 90.0, 20.0]))[0].reshape(3)
    h1 = hopopt.solve_hop(body, r0, rf, tof=1800.0)
    h2 = hopopt.solve_hop(body.with_gravity("exact"), r0, rf, tof=1800.0)
    try:
        body.with_gravity("fast")
        fast = "built"
    except RuntimeError as exc:
        fast = str(exc)
    search = _resolve_search_body(body, None)
print("RESULT " + json.dumps({"warnings": [str(w.message) for w in rec if w.category is RuntimeWarning],
                              "fast": fast, "ok": bool(h1.success and h2.success), "search": search.gravity.name,
                              "backend": body.gravity.backend}))
"""
    got = _python(code, env={"HOPOPT_NO_NATIVE": "1"}, cwd=ROOT)
    assert got["ok"] and got["backend"] == "numpy" and got["search"] == "exact"
    w = got["warnings"]
    assert sum("NumPy path" in x for x in w) == 1, w  # once, though two exact fields were built
    assert sum("solve_ivp" in x for x in w) == 1, w
    assert sum("plan_path searches on the exact field" in x for x in w) == 1, w
    assert all("slower" in x and "HOPOPT_NO_NATIVE" in x for x in w), w
    assert "native library" in got["fast"] and "with_gravity('exact')" in got["fast"]


# ------------------------------------------------------------------------------------------ sdist and wheel
@pytest.mark.slow
def test_sdist_and_wheel_build_and_the_wheel_runs_from_another_folder(reference, tmp_path):
    pytest.importorskip("build")
    if shutil.which(os.environ.get("CC", "cc")) is None:
        pytest.skip("no C compiler to build the wheel with")
    dist = tmp_path / "dist"
    res = subprocess.run([sys.executable, "-m", "build", "--no-isolation", "--outdir", str(dist), str(ROOT)],
                         capture_output=True, text=True, timeout=900, stdin=subprocess.DEVNULL)
    assert res.returncode == 0, res.stdout[-3000:] + res.stderr[-3000:]
    sdist, = dist.glob("hopopt-*.tar.gz")  # the wheel was built from this sdist: it holds the sources
    wheel, = dist.glob("hopopt-*.whl")
    names = zipfile.ZipFile(wheel).namelist()
    libs = sorted(n for n in names if n.startswith("hopopt/_native_") and not n.endswith(".py"))
    assert [n.split("/")[1].split(".")[0] for n in libs] == sorted(f"_native_{v[0]}" for v in _native_build.variants())
    assert not [n for n in names if n.endswith((".c", ".h"))], "the wheel ships C sources"
    site = tmp_path / "site"
    zipfile.ZipFile(wheel).extractall(site)
    got = _python(PROBE, env={"PYTHONPATH": str(site), "PATH": _no_compiler_path(tmp_path)}, cwd="/")
    assert got["hopopt"].startswith(str(site)), got["hopopt"]
    np.testing.assert_allclose(got["g"], reference["g"], rtol=1e-12, atol=0)
    if shutil.which("objdump") and _native_build.is_x86_64():
        for lib in libs:
            asm = subprocess.run(["objdump", "-d", str(site / lib)], capture_output=True, text=True).stdout
            ymm, zmm = "%ymm" in asm, "%zmm" in asm
            variant = lib.split("_native_")[1].split(".")[0]
            assert (ymm, zmm) == {"scalar": (False, False), "avx2": (True, False), "avx512": (True, True)}[variant], lib


# ------------------------------------------------------------------------------------------ data folder, surface
def test_data_folder_search_order(tmp_path, monkeypatch):
    from hopopt import data

    monkeypatch.setenv("XDG_DATA_HOME", str(tmp_path / "xdg"))  # platformdirs' per-user folder on Linux
    monkeypatch.setenv("HOPOPT_DATA", str(tmp_path / "env"))
    assert data.data_dir() == tmp_path / "env"
    monkeypatch.delenv("HOPOPT_DATA")
    shared = (data.REPO_ROOT / ".." / "shared" / "data").resolve()
    # no per-user folder: ../shared/data only from a source checkout, else the (absent) per-user folder
    monkeypatch.setattr(data, "SOURCE_CHECKOUT", True)
    assert data.data_dir() == (shared if shared.is_dir() else data.user_data_dir())
    monkeypatch.setattr(data, "SOURCE_CHECKOUT", False)
    assert data.data_dir() == data.user_data_dir() == tmp_path / "xdg" / "hopopt"
    (tmp_path / "xdg" / "hopopt").mkdir(parents=True)
    monkeypatch.setattr(data, "SOURCE_CHECKOUT", True)
    assert data.data_dir() == tmp_path / "xdg" / "hopopt"  # an existing per-user folder wins over ../shared


def test_public_surface_is_lazy_and_complete():
    code = r"""
import json, sys
import hopopt
before = {m for m in ("casadi", "cvxpy", "hopopt.swarm", "hopopt.plot", "hopopt.campaigns") if m in sys.modules}
names = {n: type(getattr(hopopt, n)).__name__ for n in hopopt.__all__}
print("RESULT " + json.dumps({"before": sorted(before), "names": names, "dir": dir(hopopt),
                              "hop_error": hopopt.HopError.__mro__[1].__name__}))
"""
    got = _python(code, cwd="/")
    assert got["before"] == [], got["before"]  # import hopopt stays light
    for mod in ("swarm", "campaigns", "localization", "dynamics", "lambert", "plot"):
        assert got["names"][mod] == "module" and mod in got["dir"], mod
    for name in ("HopError", "HopResult", "PlanResult", "LambertError", "SwarmResult", "Trajectory",
                 "NativeLibraryError"):
        assert got["names"][name] == "type" and name in got["dir"], name
    assert got["hop_error"] == "RuntimeError"
