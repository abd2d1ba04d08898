"""/health's presence: up from liveliness, restarting (with a restart count) for a service that was up and is gone,
down for one never seen or gone for long; over the in-memory bus, with heartbeats as services publish them."""

from __future__ import annotations

import asyncio
import time
from collections.abc import AsyncIterator, Callable
from typing import Any

import httpx
import pytest

from services.gateway.app import create_app
from services.gateway.deps import GatewayState
from services.gateway.presence import Presence
from services.gateway.routes.health import SERVICES
from shared.bus import MemoryBus, MemoryHub, Role, keys
from shared.messages import Heartbeat
from shared.settings import Settings


class Clock:
    def __init__(self) -> None:
        self.now = 1000.0

    def __call__(self) -> float:
        return self.now


def beat(service: str, pid: int, started_at: float, instance: str | None = None) -> Heartbeat:
    return Heartbeat(service=service, instance=instance or str(pid), pid=pid, started_at=started_at, uptime_s=1.0)


def token(service: str, instance: str) -> str:
    return keys.service_token(service, instance)


def test_never_seen_is_down_alive_is_up_gone_is_restarting_then_down() -> None:
    clock = Clock()
    p = Presence(SERVICES, restarting_s=60, clock=clock)
    assert p.state([])["executor"].status == "down"
    up = p.state([token("executor", "41")])["executor"]
    assert (up.status, up.restarts, up.last_seen_s) == ("up", 0, 0.0)
    clock.now += 2
    gone = p.state([])["executor"]
    assert (gone.status, gone.restarts, gone.last_seen_s) == ("restarting", 0, 2.0)
    clock.now += 58
    assert p.state([])["executor"].status == "restarting"
    clock.now += 1  # gone for longer than restarting_s: it is not coming back by itself
    assert p.state([])["executor"].status == "down"
    back = p.state([token("executor", "42")])["executor"]
    assert (back.status, back.restarts) == ("up", 1)  # another instance (pid) than the one seen


def test_a_new_process_is_a_restart_and_the_same_one_again_is_not() -> None:
    clock = Clock()
    p = Presence(SERVICES, restarting_s=60, clock=clock)
    p.heartbeat(beat("planner", 7, 100.0))
    p.heartbeat(beat("planner", 7, 100.0))
    p.state([token("planner", "7")])  # its token: the same incarnation
    assert p.state([token("planner", "7")])["planner"].restarts == 0
    p.heartbeat(beat("planner", 9, 130.0))
    p.heartbeat(beat("planner", 7, 100.0))  # a late heartbeat of the old process is not another restart
    state = p.state([token("planner", "9")])["planner"]
    assert (state.status, state.restarts, state.pid) == ("up", 1, 9)


def test_a_named_instance_restarted_under_the_same_name_counts_by_its_pid_and_start() -> None:
    p = Presence(SERVICES, restarting_s=60, clock=Clock())
    p.state([token("memory", "hippo")])  # the token first: no process known yet
    p.heartbeat(beat("memory", 5, 10.0, instance="hippo"))  # its first heartbeat: the same incarnation
    assert p.state([])["memory"].restarts == 0
    p.heartbeat(beat("memory", 6, 20.0, instance="hippo"))  # FB_INSTANCE=hippo again, another process
    p.heartbeat(beat("memory", 6, 25.0, instance="hippo"))  # the pid reused by a third start
    assert p.state([token("memory", "hippo")])["memory"].restarts == 2


def test_what_is_not_a_listed_service_s_token_is_ignored() -> None:
    p = Presence(SERVICES, restarting_s=60, clock=Clock())
    state = p.state(["fb/svc/recorder", "fb/other/x/y", token("bench", "1")])
    assert {s.status for s in state.values()} == {"down"} and set(state) == set(SERVICES)
    p.heartbeat(beat("bench", 5, 1.0))  # a session /health does not list: not kept, so nothing makes it grow
    assert "bench" not in p._seen


async def health_when(client: httpx.AsyncClient, cond: Callable[[dict[str, Any]], bool]) -> dict[str, Any]:
    """/health once `cond` holds of it: a heartbeat reaches the gateway's handler through its inbox."""
    deadline = time.monotonic() + 5
    while True:
        health: dict[str, Any] = (await client.get("/health")).json()
        if cond(health):
            return health
        assert time.monotonic() < deadline, health
        await asyncio.sleep(0.01)


@pytest.fixture
async def client(hub: MemoryHub) -> AsyncIterator[httpx.AsyncClient]:
    bus = MemoryBus(hub, "gateway", role=Role.OBSERVER)
    state = GatewayState(bus=bus, settings=Settings())
    transport = httpx.ASGITransport(app=create_app(state))
    async with httpx.AsyncClient(transport=transport, base_url="http://gateway") as c:
        yield c
    await bus.close()


async def test_health_reports_a_restarted_service_from_its_heartbeats(
    client: httpx.AsyncClient, hub: MemoryHub
) -> None:
    first = (await client.get("/health")).json()  # the app alone: it starts watching heartbeats here
    assert first["services"] == {name: "down" for name in SERVICES}
    assert first["detail"]["executor"] == {"status": "down", "restarts": 0, "pid": None, "last_seen_s": None}

    old = MemoryBus(hub, "executor", "1001")
    old.declare_token(keys.service_token("executor", "1001"))
    await old.publish(keys.heartbeat("executor", "1001"), beat("executor", 1001, 5.0))
    health = await health_when(client, lambda h: h["detail"]["executor"]["pid"] == 1001)
    assert health["services"]["executor"] == "up"

    await old.close()  # its session is gone: the router withdraws its token
    health = (await client.get("/health")).json()
    assert health["services"]["executor"] == "restarting"
    assert health["services"]["planner"] == "down"  # never seen

    new = MemoryBus(hub, "executor", "1002")
    new.declare_token(keys.service_token("executor", "1002"))
    await new.publish(keys.heartbeat("executor", "1002"), beat("executor", 1002, 9.0))
    health = await health_when(client, lambda h: h["detail"]["executor"]["pid"] == 1002)
    assert health["services"]["executor"] == "up" and health["detail"]["executor"]["restarts"] == 1
    await new.close()


async def test_a_garbled_heartbeat_is_reported_not_fatal(client: httpx.AsyncClient, hub: MemoryHub) -> None:
    await client.get("/health")
    junk = MemoryBus(hub, "prankster", "x")
    await junk.publish_raw(keys.heartbeat("executor", "1"), b'{"service": "executor"}', "fb.Heartbeat")
    await junk.publish_raw(keys.heartbeat("executor", "1"), b"\xff not json", "fb.Heartbeat")
    health = await client.get("/health")
    assert health.status_code == 200 and health.json()["services"]["executor"] == "down"
    await junk.close()


def test_how_long_restarting_lasts_is_a_setting(monkeypatch: pytest.MonkeyPatch) -> None:
    assert Settings().health_restarting_s == 60
    monkeypatch.setenv("FB_HEALTH_RESTARTING_S", "5")
    assert Settings().health_restarting_s == 5
