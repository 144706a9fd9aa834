"""The structure rules of issue 16, checked on the source (AST), so that they cannot drift back.

* No public function or method in ``hopopt/`` (private modules such as ``_propagator.py`` and the CLI's typer
  commands, whose parameters are its options, excepted) is longer than :data:`MAX_LINES` lines (its docstring not
  counted) or takes more than :data:`MAX_PARAMS` named parameters (``self``/``cls`` and the ``*args`` /
  ``**kwargs`` catch-alls not counted: ``**deprecated`` holds the old spellings for one release).
* Each duplicated rule of the issue has one implementation: no ``_hop_admissible``, no worker body cache
  keyed by ``id(body)``, one ``class Violation``, one off-surface policy, one ``HopLimits``.

Functions in other helpers' files that still break a rule are listed in :data:`KNOWN` with the reason;
the coordinator removes an entry when its owner's branch lands. A new offender fails the test, and so
does a ``KNOWN`` entry that no longer offends (so the list only shrinks).
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1] / "hopopt"
MAX_LINES = 100
MAX_PARAMS = 12

#: "module:qualname" -> why it still offends (owner). Remove an entry when the function is fixed.
KNOWN = {
    # helper "refine": options objects for the EA and the refiners are theirs
    "planning/evolution.py:evolve": "24 parameters (refine)",
    "planning/evolution.py:Evolver.__init__": "15 parameters (refine)",
    "planning/refine.py:refine_ipopt": "224 lines, 35 parameters (refine)",
    "planning/scp.py:refine_scp": "219 lines, 26 parameters (refine)",
}


#: duplicated rules still present in other helpers' files: "module:name" -> who removes it. Same rule as KNOWN.
KNOWN_DUPLICATES = {
}


def _modules():
    for p in sorted(ROOT.rglob("*.py")):
        yield p.relative_to(ROOT).as_posix(), ast.parse(p.read_text(encoding="utf-8"), filename=str(p))


def _is_private_module(mod: str) -> bool:
    """``_propagator.py``, ``gravity/_x.py``: not public API (``__init__.py`` and ``__main__.py`` are)."""
    return any(part.startswith("_") and part not in ("__init__.py", "__main__.py") for part in mod.split("/"))


def _is_cli_command(fn) -> bool:
    """A typer command (``@app.command(...)``): one parameter per command-line option, by design."""
    return any(isinstance(d, ast.Call) and isinstance(d.func, ast.Attribute) and d.func.attr == "command"
               for d in fn.decorator_list)


def _public_functions(tree):
    """(qualname, node, is_method) of module-level functions and methods of module-level classes, public only."""
    for node in tree.body:
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)) and not node.name.startswith("_"):
            yield node.name, node, False
        elif isinstance(node, ast.ClassDef) and not node.name.startswith("_"):
            for sub in node.body:
                if isinstance(sub, (ast.FunctionDef, ast.AsyncFunctionDef)) and \
                        (not sub.name.startswith("_") or sub.name == "__init__"):
                    yield f"{node.name}.{sub.name}", sub, True


def code_lines(fn) -> int:
    """Lines of ``fn`` from its ``def`` to its end, without the docstring."""
    n = fn.end_lineno - fn.lineno + 1
    body = fn.body
    if body and isinstance(body[0], ast.Expr) and isinstance(getattr(body[0], "value", None), ast.Constant) \
            and isinstance(body[0].value.value, str):
        n -= body[0].end_lineno - body[0].lineno + 1
    return n


def n_params(fn, is_method: bool) -> int:
    a = fn.args
    names = [x.arg for x in (*a.posonlyargs, *a.args, *a.kwonlyargs)]
    if is_method and names and names[0] in ("self", "cls"):
        names = names[1:]
    return len(names)


def offenders() -> dict:
    out = {}
    for mod, tree in _modules():
        if _is_private_module(mod):
            continue
        for qual, fn, is_method in _public_functions(tree):
            if _is_cli_command(fn):
                continue
            why = []
            if code_lines(fn) > MAX_LINES:
                why.append(f"{code_lines(fn)} lines")
            if n_params(fn, is_method) > MAX_PARAMS:
                why.append(f"{n_params(fn, is_method)} parameters")
            if why:
                out[f"{mod}:{qual}"] = ", ".join(why)
    return out


def test_no_new_long_or_wide_public_function():
    found = offenders()
    new = {k: v for k, v in found.items() if k not in KNOWN}
    assert not new, f"public functions over {MAX_LINES} lines / {MAX_PARAMS} parameters: {new}"


def test_known_offenders_still_offend():
    """A fixed function must leave KNOWN (the list only shrinks)."""
    fixed = sorted(set(KNOWN) - set(offenders()))
    assert not fixed, f"remove from KNOWN (fixed now): {fixed}"


def test_the_checker_can_fail():
    wide = ast.parse("def f(a, b, c, d, e, f, g, h, i, j, k, l, m, *args, **kw):\n    '''doc\n\n    '''\n"
                     + "    x = 1\n" * 100)
    fn = wide.body[0]
    assert n_params(fn, False) == 13 and code_lines(fn) == 101
    method = ast.parse("class A:\n    def g(self, a):\n        pass\n").body[0].body[0]
    assert n_params(method, True) == 1


def _defs(name: str) -> list:
    """Modules that define a function or class called ``name`` (anywhere, nested included)."""
    out = []
    for mod, tree in _modules():
        for node in ast.walk(tree):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)) and node.name == name:
                out.append(mod)
    return out


def _unknown(mods, name) -> list:
    return [m for m in mods if f"{m}:{name}" not in KNOWN_DUPLICATES]


def test_hop_admissibility_has_one_implementation():
    assert _defs("HopLimits") == ["constraints.py"]
    assert _unknown(_defs("_hop_admissible"), "_hop_admissible") == []


def test_known_duplicates_still_exist():
    """A removed duplicate must leave KNOWN_DUPLICATES (the list only shrinks)."""
    gone = [k for k in KNOWN_DUPLICATES if k.split(":")[0] not in _defs(k.split(":")[1])]
    assert not gone, f"remove from KNOWN_DUPLICATES (gone now): {gone}"


def test_one_violation_type():
    assert _defs("Violation") == ["constraints.py"]


def test_one_off_surface_policy():
    assert _defs("surface_point") == ["constraints.py"]
    for name in ("_check_surface", "_surface_point", "_snap"):
        assert name not in {n for mod, tree in _modules() if mod in ("hop.py", "planning/plan.py")
                            for n in (x.name for x in ast.walk(tree) if isinstance(x, ast.FunctionDef))}


def _uses_id_of_body(tree) -> bool:
    return any(isinstance(n, ast.Call) and isinstance(n.func, ast.Name) and n.func.id == "id"
               and n.args and isinstance(n.args[0], ast.Name) and n.args[0].id == "body" for n in ast.walk(tree))


@pytest.mark.parametrize("mod", ["planning/rrt.py", "parallel.py", "campaigns/__init__.py", "swarm.py"])
def test_no_worker_body_cache_keyed_by_id(mod):
    """Bodies go to workers by content (a persistent worker must not reuse a stale body whose id came back)."""
    tree = dict(_modules())[mod]
    assert "_body_spec" not in {x.name for x in ast.walk(tree) if isinstance(x, ast.FunctionDef)}
    assert not _uses_id_of_body(tree)


def test_no_recursive_solve_hop():
    tree = dict(_modules())["hop.py"]
    fn = next(n for n in tree.body if isinstance(n, ast.FunctionDef) and n.name == "solve_hop")
    assert not any(isinstance(n, ast.Call) and getattr(n.func, "id", None) == "solve_hop" for n in ast.walk(fn))
