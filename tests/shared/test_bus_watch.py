"""watch_alive on both buses (the in-memory one and a real router): the tokens alive when the watch begins, then
each token that appears or goes, delivered on the event loop."""

from __future__ import annotations

import asyncio
import time
import uuid
from collections.abc import AsyncIterator, Callable

import pytest

from shared.bus import Bus, MemoryBus, MemoryHub, ZenohBus, keys

WAIT_S = 10.0


@pytest.fixture(params=["memory", pytest.param("zenoh", marks=pytest.mark.bus)])
async def buses(request: pytest.FixtureRequest) -> AsyncIterator[tuple[Bus, Bus, Bus]]:
    """A watcher and two services on one hub or one router."""
    if request.param == "zenoh":
        endpoint = request.getfixturevalue("zenoh_router")
        made: list[Bus] = [await ZenohBus.connect(name, [endpoint], 10) for name in ("watcher", "svc-a", "svc-b")]
    else:
        hub = MemoryHub()
        made = [MemoryBus(hub, name) for name in ("watcher", "svc-a", "svc-b")]
    yield made[0], made[1], made[2]
    for bus in made:
        await bus.close()


async def until(cond: Callable[[], bool], what: str) -> None:
    deadline = time.monotonic() + WAIT_S
    while not cond():
        assert time.monotonic() < deadline, f"{what}: not within {WAIT_S} s"
        await asyncio.sleep(0.01)


async def test_a_watch_sees_the_tokens_alive_then_each_change(buses: tuple[Bus, Bus, Bus]) -> None:
    watcher, a, b = buses
    first = keys.service_token("svc-a", uuid.uuid4().hex[:8])
    a.declare_token(first)
    deadline = time.monotonic() + WAIT_S
    while first not in await watcher.alive(keys.ALL_SERVICE_TOKENS):  # the token travels through the router
        assert time.monotonic() < deadline, "the token never appeared"
        await asyncio.sleep(0.02)

    seen: list[tuple[str, bool]] = []
    loop = asyncio.get_running_loop()

    def on_change(key: str, alive: bool) -> None:
        assert asyncio.get_running_loop() is loop  # handed to the loop, never run on Zenoh's thread
        seen.append((key, alive))

    watcher.watch_alive(keys.ALL_SERVICE_TOKENS, on_change)  # type: ignore[attr-defined]
    await until(lambda: (first, True) in seen, "the token alive before the watch (history)")
    second = keys.service_token("svc-b", uuid.uuid4().hex[:8])
    b.declare_token(second)
    await until(lambda: (second, True) in seen, "a token declared after")
    await b.close()
    await until(lambda: (second, False) in seen, "the token of a closed session gone")
    assert (first, False) not in seen
