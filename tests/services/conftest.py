"""Fixtures of the service-core tests: one in-memory hub per test, and a probe on it."""

from __future__ import annotations

from collections.abc import AsyncIterator

import pytest

from shared.bus import MemoryHub
from tests.services.util import Probe


@pytest.fixture
def hub() -> MemoryHub:
    return MemoryHub()


@pytest.fixture
async def probe(hub: MemoryHub) -> AsyncIterator[Probe]:
    p = Probe(hub)
    yield p
    await p.bus.close()
