"""The Zenoh behaviour the cluster relies on when its router dies: two client sessions of our bus, the router killed
and restarted by supervisord on the same port; each session reconnects by itself, its liveliness token is seen again,
its subscription receives again and its queryable answers again, with no code of ours re-declaring anything."""

from __future__ import annotations

import asyncio
import time
from collections.abc import Awaitable, Callable
from pathlib import Path

import pytest

from services.cluster import Cluster
from shared.bus import Envelope, ZenohBus, keys
from shared.errors import BusError
from shared.messages import LogEntry, Observation, ObserveRequest

pytestmark = [pytest.mark.chaos, pytest.mark.timeout(180)]

DEADLINE_S = 60.0


async def until(what: str, check: Callable[[], Awaitable[bool]]) -> None:
    deadline = time.monotonic() + DEADLINE_S
    while not await check():
        assert time.monotonic() < deadline, f"{what} not within {DEADLINE_S} s"
        await asyncio.sleep(0.1)


async def test_sessions_reconnect_and_their_declarations_come_back(tmp_path: Path) -> None:
    cluster = Cluster(tmp_path, processes=("router",)).start()
    try:
        cluster.wait_up("router")
        a = await ZenohBus.connect("svc-a", [cluster.endpoint], 30, credentials=cluster.credentials)
        b = await ZenohBus.connect("svc-b", [cluster.endpoint], 30, credentials=cluster.credentials)
        try:
            await check_reconnect(cluster, a, b)
        finally:
            await a.close()
            await b.close()
    finally:
        cluster.stop()


async def check_reconnect(cluster: Cluster, a: ZenohBus, b: ZenohBus) -> None:
    token = keys.service_token("svc-a", a.instance)
    a.declare_token(token)
    got: list[str] = []

    def on_log(env: Envelope) -> None:
        got.append(env.decode(LogEntry).message)

    a.subscribe(keys.log("svc-b", b.instance), on_log)

    async def observe(_: ObserveRequest) -> Observation:
        return Observation(robot="r", sim_time=2.5, objects=[])

    query_key = keys.perception_observe("chaos-r")
    a.serve(query_key, ObserveRequest, observe)

    async def token_seen() -> bool:
        return token in await b.alive(keys.ALL_SERVICE_TOKENS)

    def received(mark: str) -> Callable[[], Awaitable[bool]]:
        async def check() -> bool:  # published again until it arrives: the first may precede the route
            msg = LogEntry(service="svc-b", instance=b.instance, level="info", message=mark)
            await b.publish(keys.log("svc-b", b.instance), msg)
            return mark in got

        return check

    async def answered() -> bool:
        try:
            return (await b.query(query_key, ObserveRequest(), Observation, timeout=1.0)).sim_time == 2.5
        except BusError:
            return False

    # b's watch: a token withdrawn because b's own router died is unseen most often, gone where Zenoh reports the
    # withdrawal before it drops the router from the session's list (the gateway's lifelines look again then)
    changes: list[tuple[str, bool | None]] = []
    b.watch_alive(
        keys.ALL_SERVICE_TOKENS, lambda k, alive: changes.append((k, alive)), lambda k: changes.append((k, None))
    )

    async def seen(change: tuple[str, bool | None]) -> bool:
        return change in changes

    async def withdrawn(key: str) -> bool:
        return (key, None) in changes or (key, False) in changes

    for stage in ("before", "after"):
        await until(f"{stage} the router's death: the token", token_seen)
        await until(f"{stage} the router's death: the token watched", lambda: seen((token, True)))
        await until(f"{stage} the router's death: the sample", received(stage))
        await until(f"{stage} the router's death: the answer", answered)
        assert b.linked()
        if stage == "before":
            old = cluster.kill("router")
            await until("the token withdrawn as b's router died", lambda: withdrawn(token))
            changes.clear()
            cluster.wait_up("router", not_pid=old)
