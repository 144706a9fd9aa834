"""Print pip constraints pinning every direct requirement of pyproject.toml (and the named extras) to its
declared minimum: ``python .ci/lowest.py test > lowest.txt; pip install -c lowest.txt ".[test]"``.

Transitive dependencies stay free (the newest that fit), as ``uv pip install --resolution lowest-direct``.
"""

from __future__ import annotations

import re
import sys
import tomllib
from pathlib import Path

project = tomllib.loads((Path(__file__).resolve().parents[1] / "pyproject.toml").read_text())["project"]
reqs = list(project["dependencies"])
for extra in sys.argv[1:]:
    reqs += [r for r in project["optional-dependencies"][extra] if not r.startswith(project["name"])]
pins = {}
for req in reqs:
    m = re.match(r"^\s*([A-Za-z0-9_.\-]+)(\[[^\]]*\])?\s*>=\s*([^,;\s]+)", req)
    if m is None:
        raise SystemExit(f"{req!r}: every requirement needs a lower bound 'name>=version'")
    name = re.sub(r"[-_.]+", "-", m.group(1)).lower()
    pins[name] = max(pins.get(name, m.group(3)), m.group(3), key=lambda v: [int(x) for x in re.findall(r"\d+", v)])
for name, version in sorted(pins.items()):
    print(f"{name}=={version}")
