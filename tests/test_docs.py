"""The documentation builds without warnings (``mkdocs build --strict``); skipped without mkdocs."""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def test_mkdocs_build_strict(tmp_path):
    pytest.importorskip("mkdocs")
    pytest.importorskip("mkdocstrings")
    pytest.importorskip("material")
    site = tmp_path / "site"
    res = subprocess.run([sys.executable, "-m", "mkdocs", "build", "--strict", "-d", str(site)], cwd=ROOT,
                         capture_output=True, text=True, timeout=300,
                         env={**os.environ, "NO_MKDOCS_2_WARNING": "1"})
    assert res.returncode == 0, res.stderr[-3000:]
    assert (site / "index.html").exists()
    # the API pages hold the rendered docstrings, the gallery lists every example
    assert "solve_hop" in (site / "api" / "hop" / "index.html").read_text()
    gallery = (site / "examples" / "index.html").read_text()
    for ex in sorted((ROOT / "examples").glob("*.py")):
        assert ex.name in gallery, ex.name
    assert not (site / "hooks.py").exists()


def test_every_module_has_an_api_page():
    """Each public module of hopopt appears in a ``::: module`` directive of docs/ (so new modules get documented)."""
    text = "\n".join(p.read_text() for p in (ROOT / "docs").rglob("*.md"))
    documented = set(re.findall(r"^::: ([\w.]+)", text, flags=re.M))
    modules = set()
    for p in (ROOT / "hopopt").rglob("*.py"):
        rel = p.relative_to(ROOT).with_suffix("")
        parts = rel.parts
        if any(x.startswith("_") for x in parts) or parts[-1] == "__main__":
            continue
        modules.add(".".join(parts))
    missing = sorted(m for m in modules if m not in documented and not any(d.startswith(m + ".") for d in documented))
    assert not missing, f"modules without an API page (add a ::: directive under docs/api/): {missing}"
