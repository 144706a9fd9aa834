"""Shared fixtures: the real shape models are found through HOPOPT_DATA and skipped when absent."""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import pytest  # noqa: E402

from hopopt import bodies  # noqa: E402
from hopopt.data import data_dir  # noqa: E402


def _itokawa(resolution):
    try:
        return bodies.itokawa(resolution=resolution)
    except FileNotFoundError as exc:
        pytest.skip(f"real Itokawa model absent (set HOPOPT_DATA): {exc}")


@pytest.fixture(scope="session")
def itokawa_1k():
    return _itokawa("1k")


@pytest.fixture(scope="session")
def itokawa_4k():
    return _itokawa("4k")


@pytest.fixture(scope="session")
def itokawa_full():
    return _itokawa("full")


@pytest.fixture(scope="session")
def shared_data():
    d = data_dir()
    if not d.exists():
        pytest.skip(f"HOPOPT_DATA folder {d} absent")
    return d


def pytest_collection_modifyitems(config, items):
    """Tests marked ``long`` (tens of minutes each) run only with ``HOPOPT_LONG_TESTS=1``: CI's whole run must
    stay under 20 minutes, and their numbers are reproduced by the benchmark scripts they name."""
    if os.environ.get("HOPOPT_LONG_TESTS") == "1":
        return
    skip = pytest.mark.skip(reason="long acceptance run: set HOPOPT_LONG_TESTS=1 to run it")
    for item in items:
        if "long" in item.keywords:
            item.add_marker(skip)


@pytest.fixture(scope="module")
def ball():
    """100 m sphere, point-mass field (exact for a sphere), no spin (the planning tests' body; a module may
    define its own ``ball``)."""
    from hopopt import bodies

    return bodies.sphere(100.0, subdivisions=3).with_gravity("point_mass")


@pytest.fixture(scope="module")
def ends(ball):
    """Two surface points of ``ball`` 112 deg apart on the equator: (start, goal) (3,) [m]."""
    return ball.closest_point([100.0, 0, 0])[0], ball.closest_point([-60.0, 80.0, 0])[0]
