"""The structure rules of issue 16, checked on the source (AST), so that they cannot drift back.

* No public function or method in ``hopopt/`` (private modules such as ``_propagator.py`` and the CLI's typer
  commands, whose parameters are its options, excepted) is longer than :data:`MAX_LINES` lines (its docstring not
  counted) or takes more than :data:`MAX_PARAMS` named parameters (``self``/``cls`` and the ``*args`` /
  ``**kwargs`` catch-alls not counted: ``**deprecated`` holds the old spellings for one release).
* Each duplicated rule of the issue has one implementation: no ``_hop_admissible``, no worker body cache
  keyed by ``id(body)``, one ``class Violation``, one off-surface policy, one ``HopLimits``, and the
  rotating-frame equations of motion written only in ``dynamics/`` (no Coriolis term ``2 w v`` elsewhere).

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


#: modules that still write the rotating-frame equations of motion themselves -> who moves them onto
#: hopopt.dynamics.eom (the coordinator removes an entry when that branch lands; same rule as KNOWN)
KNOWN_EOM_COPIES = {
}

#: names a spin rate goes by in hopopt's code
_SPIN = {"w", "omega", "spin", "spin_rate", "wz", "w_z"}


def _factors(node):
    """The factors of a product chain ``a * b * c`` (unary minus dropped)."""
    if isinstance(node, ast.BinOp) and isinstance(node.op, ast.Mult):
        return _factors(node.left) + _factors(node.right)
    if isinstance(node, ast.UnaryOp) and isinstance(node.op, ast.USub):
        return _factors(node.operand)
    return [node]


def coriolis_lines(tree) -> list[int]:
    """Lines that write the Coriolis term: a product with the factor 2 and a spin rate (``2 * w * v[1]``,
    ``-2 * w``, ``2 * body.spin_rate``) or 2 times a cross product (``2 * np.cross(omega, v)``)."""
    out = []
    for n in ast.walk(tree):
        if not (isinstance(n, ast.BinOp) and isinstance(n.op, ast.Mult)):
            continue
        f = _factors(n)
        two = any(isinstance(x, ast.Constant) and x.value in (2, 2.0) and not isinstance(x.value, bool) for x in f)
        spin = any((isinstance(x, ast.Name) and x.id in _SPIN) or (isinstance(x, ast.Attribute) and x.attr in _SPIN)
                   for x in f)
        cross = any(isinstance(x, ast.Call) and getattr(x.func, "attr", getattr(x.func, "id", None)) == "cross"
                    for x in f)
        # 2 w alone (a matrix entry), 2 w v[i] (a component), or 2 (w x v); not 2 u w (a speed called w)
        alone = len(f) == 2
        component = any(isinstance(x, ast.Subscript) for x in f)
        if two and ((spin and (alone or component)) or cross):
            out.append(n.lineno)
    return sorted(set(out))


def _eom_copies() -> dict:
    return {mod: lines for mod, tree in _modules() if not mod.startswith("dynamics/")
            for lines in [coriolis_lines(tree)] if lines}


def test_equations_of_motion_are_written_once():
    """Only ``dynamics/`` (``eom.py``; ``_dop853.c`` is C) writes r'' = g - 2 w x v - w x (w x r): the refiners'
    integrators and linearisations call :mod:`hopopt.dynamics.eom`."""
    new = {m: v for m, v in _eom_copies().items() if m not in KNOWN_EOM_COPIES}
    assert not new, f"modules writing the Coriolis term themselves (use hopopt.dynamics.eom): {new}"


def test_known_eom_copies_still_exist():
    gone = sorted(set(KNOWN_EOM_COPIES) - set(_eom_copies()))
    assert not gone, f"remove from KNOWN_EOM_COPIES (gone now): {gone}"


def test_the_coriolis_check_can_fail():
    """It finds each way the term was written in refine.py and scp.py before issue 16, and not a centrifugal term."""
    src = ("a = ca.vertcat(g[0, :] + 2 * w * v[1, :] + w * w * r[0, :], g[1, :] - 2 * w * v[0, :])\n"
           "Cc = np.array([[0.0, 2 * w, 0.0], [-2 * w, 0.0, 0.0], [0.0, 0.0, 0.0]])\n"
           "a = g - 2 * np.cross(omega, v)\n"
           "c = 2.0 * body.spin_rate * v[0]\n"
           "cent = w2 * np.array([r[0], r[1], 0.0]) + 2 * x + 2 * u * w / g_n\n")
    assert coriolis_lines(ast.parse(src)) == [1, 2, 3, 4]
    eom = (ROOT / "dynamics" / "eom.py").read_text(encoding="utf-8")
    assert coriolis_lines(ast.parse(eom)), "the one statement itself is found"
