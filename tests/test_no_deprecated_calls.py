"""hopopt's own code, examples, benchmarks and notebooks call hopopt in its current spelling (issue 16).

Two checks:

* pyproject.toml's ``filterwarnings`` turns a hopopt deprecation warning attributed to a hopopt module (that
  is: hopopt code calling a deprecated spelling) into an error in every test; :func:`test_the_filter_fails_a_
  deprecated_internal_call` shows that it does. Alias tests call the old spellings from test modules, which
  the filter leaves alone.
* the scripts (examples, benchmarks, notebooks) are scanned for calls that pass a deprecated keyword of
  plan_path, solve_hop, propagate or swarm.deploy (:func:`deprecated_keywords`), and one example's quick mode
  is run with hopopt's deprecation warnings as errors.
"""

from __future__ import annotations

import ast
import json
import os
import subprocess
import sys
import warnings
from dataclasses import fields
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _deprecated_sets() -> dict:
    from hopopt.dynamics import _DEPRECATED as PROP
    from hopopt.hop import _DIRECT
    from hopopt.hop import _MOVED as HOP
    from hopopt.planning.evolution import EvolveOptions
    from hopopt.planning.plan import _MOVED as PLAN
    from hopopt.planning.refine import IpoptOptions, RefineOptions
    from hopopt.planning.scp import SCPOptions

    def names(*classes):
        return {f.name for c in classes for f in fields(c)}

    return {"plan_path": set(PLAN), "solve_hop": {k for k in HOP if k not in _DIRECT}, "propagate": set(PROP),
            "deploy": {"hop_tof", "cone_deg", "hop_options"}, "refine_ipopt": names(RefineOptions, IpoptOptions),
            "refine_scp": names(RefineOptions, SCPOptions), "evolve": names(EvolveOptions)}


def deprecated_keywords(src: str, where: str) -> list[str]:
    """``where:line: func(old keywords)`` for each call in ``src`` that passes a deprecated keyword."""
    sets = _deprecated_sets()
    out = []
    for n in ast.walk(ast.parse(src)):
        if isinstance(n, ast.Call):
            f = n.func
            name = f.attr if isinstance(f, ast.Attribute) else getattr(f, "id", None)
            bad = [k.arg for k in n.keywords if k.arg in sets.get(name, ())]
            if bad:
                out.append(f"{where}:{n.lineno}: {name}({', '.join(bad)})")
    return out


def _sources():
    for p in sorted([*ROOT.glob("examples/*.py"), *ROOT.glob("benchmarks/*.py"), *ROOT.glob("hopopt/cli.py")]):
        yield p.relative_to(ROOT).as_posix(), p.read_text(encoding="utf-8")
    for p in sorted(ROOT.glob("notebooks/*.ipynb")) + sorted(ROOT.glob("docs/**/*.ipynb")):
        cells = json.loads(p.read_text(encoding="utf-8"))["cells"]
        for i, c in enumerate(cells):
            if c["cell_type"] == "code":
                src = "\n".join(line for line in "".join(c["source"]).splitlines()
                                if not line.lstrip().startswith(("%", "!")))
                yield f"{p.relative_to(ROOT).as_posix()}[cell {i}]", src


def test_scripts_use_the_current_spellings():
    found = [hit for where, src in _sources() for hit in deprecated_keywords(src, where)]
    assert not found, f"deprecated keywords passed: {found}"


def test_the_scan_can_fail():
    src = "hopopt.plan_path(b, s, g, population=4)\npropagate(b, r, v, 1.0, method='RK45')\nsolve_hop(b, 1, 2, 3)\n"
    assert deprecated_keywords(src, "x") == ["x:1: plan_path(population)", "x:2: propagate(method)"]


def test_the_filter_fails_a_deprecated_internal_call():
    """The pyproject filter: a deprecated call made from a hopopt module is an error, from a test it is not."""
    from hopopt import bodies
    from hopopt.dynamics import propagate

    b = bodies.sphere(100.0, 1).with_gravity("point_mass")
    code = compile("propagate(b, [101.0, 0, 0], [0.0, 0.01, 0], 10.0, method='RK45')", "<hopopt-internal>", "exec")
    fake = {"__name__": "hopopt.fake_module", "propagate": propagate, "b": b}
    with pytest.raises(DeprecationWarning, match="is deprecated"):
        exec(code, fake)
    with pytest.warns(DeprecationWarning):  # the same call from here only warns
        propagate(b, [101.0, 0, 0], [0.0, 0.01, 0], 10.0, method="RK45")


def test_quick_is_the_examples_ci_flag_and_fast_its_deprecated_alias():
    sys.path.insert(0, str(ROOT / "examples"))
    try:
        import argparse

        from _quick import add_quick
    finally:
        sys.path.pop(0)
    ap = argparse.ArgumentParser()
    add_quick(ap, "CI")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert ap.parse_args(["--quick"]).quick and not ap.parse_args([]).quick
    with pytest.warns(DeprecationWarning, match="--quick"):
        assert ap.parse_args(["--fast"]).quick


_RUN = """
import runpy, sys, warnings
warnings.filterwarnings("error", message=".*is deprecated", category=DeprecationWarning,
                        module=r"(hopopt|__main__|_\\w+)(\\.|$)")
for m in ("hopopt.planning.refine", "hopopt.planning.shooting", "hopopt.touchdown.settle"):  # as in pyproject
    warnings.filterwarnings("default", message=".*is deprecated", category=DeprecationWarning, module=m)
sys.argv = sys.argv[1:]
sys.path.insert(0, "examples")
runpy.run_path(sys.argv[0], run_name="__main__")
"""


@pytest.mark.slow
def test_an_example_quick_mode_triggers_no_deprecation(tmp_path, shared_data):
    """``mission_dimorphos.py --quick`` (solve_hop, propagate, plan_path under forces) under the filter."""
    if not (Path(shared_data) / "dimorphos").exists():
        pytest.skip(f"the Dimorphos shape model is absent from HOPOPT_DATA ({shared_data})")
    env = {**os.environ, "PYTHONPATH": str(ROOT), "MPLBACKEND": "Agg"}
    r = subprocess.run([sys.executable, "-c", _RUN, "examples/mission_dimorphos.py", "--quick", "--out",
                        str(tmp_path)], cwd=ROOT, env=env, capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr[-3000:]
    assert "verified under Didymos: True" in r.stdout


def test_flat_option_dicts_are_translated_to_the_current_spelling():
    """Campaigns/swarm pass users' flat ``hop_options`` / ``propagate_options`` dicts on in the new spelling."""
    from hopopt.dynamics import ImpactSearch, Integrator, propagate_keywords
    from hopopt.hop import HopOptions, hop_keywords

    kw = hop_keywords({"tol": 1e-3, "max_iter": 7, "clearance": False})
    assert kw["tol"] == 1e-3 and "max_iter" not in kw
    assert kw["options"] == HopOptions(max_iter=7, clearance=False)
    assert hop_keywords({"tol": 1e-3}) == {"tol": 1e-3}
    pk = propagate_keywords({"rtol": 1e-9, "method": "RK45", "impact_spacing": 0.2}, stop_at_impact=True)
    assert pk == {"rtol": 1e-9, "integrator": Integrator(method="RK45"), "stop_at_impact": ImpactSearch(spacing=0.2)}
    with pytest.raises(ValueError, match="stop_at_impact"):
        propagate_keywords({"liftoff_height": 0.1})
