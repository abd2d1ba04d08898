"""Shared fixtures for the simulation-core tests (headless EGL rendering)."""

from __future__ import annotations

import os
from collections.abc import Iterator

os.environ.setdefault("MUJOCO_GL", "egl")  # must precede the first mujoco import

import pytest

from sim import SimBrainstem


@pytest.fixture(scope="session")
def bs() -> Iterator[SimBrainstem]:
    # One brainstem for the session: its renderer costs ~0.4 s to create. Every test resets it.
    bs = SimBrainstem()
    yield bs
    bs.close()


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    """Every test in this folder needs MuJoCo: mark it `sim` so the Makefile's ladder can select it."""
    for item in items:
        if "tests/sim/" in str(item.fspath).replace(os.sep, "/"):
            item.add_marker(pytest.mark.sim)
