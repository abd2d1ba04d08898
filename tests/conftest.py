"""Fixtures shared by every test: a real Zenoh router on loopback (launched by services.cluster), and the credentials
its sessions log in with."""

from __future__ import annotations

import os
from collections.abc import Iterator
from pathlib import Path

import pytest

os.environ.setdefault("MUJOCO_GL", "egl")  # before any test module imports mujoco: headless rendering
# The clusters the tests start: a model's answer takes no simulated time (a test's tasks do not wait out 12 s of a
# modelled VLM per plan; tests/e2e/test_repeatable.py and the dashboard's cluster run with it).
os.environ.setdefault("FB_MODEL_LATENCY", "none")

from services.cluster import router
from shared.bus.access import CREDENTIALS_FILE


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """Tests marked local_llm run only when asked for by name (-m local_llm): `make test` never runs them."""
    if "local_llm" in (config.getoption("markexpr") or ""):
        return
    kept = [i for i in items if i.get_closest_marker("local_llm") is None]
    if len(kept) != len(items):
        config.hook.pytest_deselected(items=[i for i in items if i not in kept])
        items[:] = kept


@pytest.fixture(scope="session", autouse=True)
def zenoh_credentials(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Path]:
    """The credentials file (shared.bus.access) of the routers this test run starts alone (`router`, the
    `zenoh_router` fixture), named by FB_ZENOH_CREDENTIALS for the whole run: the first router writes it, and every
    bus a test opens, and every process it starts, logs in with it; not the one in ./data that `make up` uses. A
    services.cluster.Cluster keeps its own in its data folder, as `make up` does (`Cluster.credentials`)."""
    path = tmp_path_factory.mktemp("zenoh") / CREDENTIALS_FILE
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("FB_ZENOH_CREDENTIALS", str(path))
        yield path


@pytest.fixture(scope="session")
def zenoh_router() -> Iterator[str]:
    """A `python -m services.router` process on a free loopback port; yields its endpoint."""
    with router() as endpoint:
        yield endpoint
