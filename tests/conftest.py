"""Fixtures shared by every test: a real Zenoh router on loopback (launched by services.cluster)."""

from __future__ import annotations

import os
from collections.abc import Iterator

import pytest

os.environ.setdefault("MUJOCO_GL", "egl")  # before any test module imports mujoco: headless rendering

from services.cluster import router


@pytest.fixture(scope="session")
def zenoh_router() -> Iterator[str]:
    """A `python -m services.router` process on a free loopback port; yields its endpoint."""
    with router() as endpoint:
        yield endpoint
