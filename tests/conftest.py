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
