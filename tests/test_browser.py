"""The interactive HTML figures and the documentation site, opened in a real headless browser (Debian's chromium).

Each page is loaded with no network but loopback (every host name fails to resolve); the test reads the
browser's console (script errors are failures) and a screenshot (the page must draw something: a figure
covers a good part of its canvas with the mesh). Skipped, with the reason, when no browser is installed,
except where ``HOPOPT_REQUIRE_BROWSER`` is set (CI installs one).
"""

from __future__ import annotations

import functools
import http.server
import os
import re
import shutil
import subprocess
import sys
import threading
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
BROWSER = next((p for p in map(shutil.which, ("chromium", "chromium-browser", "google-chrome")) if p), None)
FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
         "--disable-component-update", "--disable-sync", "--no-first-run", "--disable-extensions",
         "--enable-unsafe-swiftshader",  # software WebGL for plotly's 3-D scenes (no GPU here)
         "--host-resolver-rules=MAP * ~NOTFOUND, EXCLUDE 127.0.0.1",  # nothing leaves the machine
         "--enable-logging=stderr", "--v=0", "--window-size=1000,800", "--virtual-time-budget=20000"]
CONSOLE = re.compile(r":CONSOLE[:(]\d+\)?\] \"(.*)\", source: (\S*)")
#: page backgrounds (white, plotly's 3-D scene grey-blue): pixels far from both are "ink"
BACKGROUNDS = np.array([[255, 255, 255], [229, 236, 246]])


def _need_browser():
    if BROWSER is None:
        if os.environ.get("HOPOPT_REQUIRE_BROWSER"):
            pytest.fail("HOPOPT_REQUIRE_BROWSER is set but no chromium is on the PATH")
        pytest.skip("no headless browser on the PATH (Debian: apt-get install chromium)")


def _open(url: str, tmp_path: Path, action: str = "screenshot"):
    """Load ``url``; returns (console messages as (text, source), screenshot RGB array or dumped DOM)."""
    profile = tmp_path / f"profile-{action}"
    out = tmp_path / "shot.png"
    arg = f"--screenshot={out}" if action == "screenshot" else "--dump-dom"
    res = subprocess.run([BROWSER, *FLAGS, f"--user-data-dir={profile}", arg, url], capture_output=True,
                         text=True, timeout=240, stdin=subprocess.DEVNULL)
    console = CONSOLE.findall(res.stderr)
    if action == "dump-dom":
        assert res.returncode == 0 and res.stdout, f"{BROWSER} failed on {url}:\n{res.stderr[-2000:]}"
        return console, res.stdout
    assert res.returncode == 0 and out.exists(), f"{BROWSER} failed on {url}:\n{res.stderr[-2000:]}"
    import matplotlib.image

    img = matplotlib.image.imread(out)[..., :3]
    return console, np.round(img * 255).astype(int)


def _script_errors(console) -> list[str]:
    return [f"{text} ({src})" for text, src in console
            if re.search(r"Uncaught|\b\w*Error\b", text) and "Failed to load resource" not in text]


def _ink(img: np.ndarray) -> float:
    """Fraction of pixels unlike the page backgrounds."""
    d = np.abs(img[:, :, None, :] - BACKGROUNDS[None, None]).max(-1).min(-1)
    return float(np.mean(d > 40))


@pytest.fixture(scope="module")
def figures(tmp_path_factory):
    pytest.importorskip("plotly")
    import hopopt
    from hopopt import bodies, plot

    out = tmp_path_factory.mktemp("figures")
    body = bodies.itokawa_like()
    hop = hopopt.solve_hop(body, body.mesh.vertices[0], body.mesh.vertices[100], tof=3600.0)
    return {
        "body": plot.save_figure(plot.plot_body(body, backend="plotly"), out / "body.html"),
        "hops": plot.save_figure(plot.plot_hops(body, [hop], backend="plotly"), out / "hops.html"),
    }


def test_html_figures_are_self_contained_by_default(figures):
    for path in figures.values():
        html = path.read_text()
        assert len(html) > 1_000_000, path  # plotly.js embedded
        assert not re.search(r"<script[^>]+src=\"https?://", html), f"{path.name} loads a script from the network"


@pytest.mark.parametrize("name", ["body", "hops"])
def test_html_figure_renders_offline_in_a_browser(figures, name, tmp_path):
    _need_browser()
    console, img = _open(figures[name].as_uri(), tmp_path)
    assert not _script_errors(console), _script_errors(console)
    assert not [t for t, _ in console if "WebGL is not supported" in t or "Context lost" in t], console
    ink = _ink(img)
    assert ink > 0.08, f"{name}.html drew almost nothing offline ({ink:.1%} of the page)"  # the mesh: ~25 %


def test_demo_plan_renders_offline_in_a_browser(tmp_path):
    """``hopopt demo``'s plan.html, as the README's first command wrote it (skipped when it has not run here)."""
    plan = ROOT / "demo_output" / "plan.html"
    if not plan.exists():
        pytest.skip(f"{plan} absent: run the README's first command (hopopt demo --out demo_output)")
    _need_browser()
    console, img = _open(plan.as_uri(), tmp_path)
    assert not _script_errors(console), _script_errors(console)
    assert _ink(img) > 0.08


@pytest.fixture(scope="module")
def site(tmp_path_factory):
    pytest.importorskip("mkdocs")
    pytest.importorskip("mkdocstrings")
    pytest.importorskip("material")
    out = tmp_path_factory.mktemp("site")
    res = subprocess.run([sys.executable, "-m", "mkdocs", "build", "-q", "-d", str(out)], cwd=ROOT,
                         capture_output=True, text=True, timeout=600,
                         env={**os.environ, "NO_MKDOCS_2_WARNING": "1"})
    assert res.returncode == 0, res.stderr[-3000:]
    handler = functools.partial(http.server.SimpleHTTPRequestHandler, directory=str(out))
    handler.log_message = lambda *a, **k: None
    server = http.server.ThreadingHTTPServer(("127.0.0.1", 0), handler)
    threading.Thread(target=server.serve_forever, daemon=True).start()
    yield f"http://127.0.0.1:{server.server_address[1]}"
    server.shutdown()


@pytest.mark.parametrize("page, expect, shot", [("", "hopopt", True), ("api/hop/", "solve_hop", False)])
def test_docs_site_renders_in_a_browser(site, page, expect, shot, tmp_path):
    _need_browser()
    console, dom = _open(f"{site}/{page}", tmp_path, action="dump-dom")
    assert not _script_errors(console), _script_errors(console)
    # the theme's scripts ran: they replace the page's "no-js" class and add the code-block buttons
    assert re.search(r'<html[^>]*class="[^"]*\bjs\b', dom) and 'class="no-js"' not in dom, dom[:500]
    article = re.search(r"<article[^>]*>(.*?)</article>", dom, flags=re.S)
    assert article and expect in article.group(1)
    if shot:  # and it is drawn: header bar, navigation and text
        console, img = _open(f"{site}/{page}", tmp_path)
        assert not _script_errors(console), _script_errors(console)
        assert _ink(img) > 0.02
