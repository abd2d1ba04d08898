"""Fixtures shared by every test: a real Zenoh router on loopback (launched by services.cluster)."""

from __future__ import annotations

import os
from collections.abc import Iterator

import pytest

os.environ.setdefault("MUJOCO_GL", "egl")  # before any test module imports mujoco: headless rendering
# The clusters the tests start: a model's answer takes no simulated time (a test's tasks do not wait out 12 s of a
# modelled VLM per plan; tests/e2e/test_repeatable.py and the dashboard's cluster run with it).
os.environ.setdefault("FB_MODEL_LATENCY", "none")

from services.cluster import router


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """Tests marked local_llm run only when asked for by name (-m local_llm): `make test` never runs them."""
    if "local_llm" in (config.getoption("markexpr") or ""):
        return
    kept = [i for i in items if i.get_closest_marker("local_llm") is None]
    if len(kept) != len(items):
        config.hook.pytest_deselected(items=[i for i in items if i not in kept])
        items[:] = kept


@pytest.fixture(scope="session")
def zenoh_router() -> Iterator[str]:
    """A `python -m services.router` process on a free loopback port; yields its endpoint."""
    with router() as endpoint:
        yield endpoint
