"""MkDocs hook: the examples gallery is generated from ``examples/*.py`` (their docstrings), so it never lags."""

from __future__ import annotations

import ast
from pathlib import Path

MARKER = "<!-- examples-gallery -->"
EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


def gallery() -> str:
    parts = []
    for path in sorted(EXAMPLES.glob("*.py")):
        doc = ast.get_docstring(ast.parse(path.read_text())) or "(no description)"
        parts.append(f"## `examples/{path.name}`\n\n```text\n{doc.strip()}\n```\n")
    return "\n".join(parts) if parts else "No examples yet.\n"


def on_page_markdown(markdown, page, config, files, **kwargs):
    if MARKER in markdown:
        return markdown.replace(MARKER, gallery())
    return markdown
