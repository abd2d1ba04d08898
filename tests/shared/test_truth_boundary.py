"""The truth boundary: a brain's bus refuses every way to the simulator's answer key, fb/sim/**.

Which key expressions reach it is decided here by Zenoh's own `KeyExpr.intersects`, not by the project's
`keys.is_sim_key`, so a matcher of ours that missed a wildcard (as `key_intersects` misses `$*` chunks) would
show. On a real router, a raw Zenoh session watches fb/** and the liveliness of fb/**: after each refusal the brain
publishes (or declares) an allowed marker, and when the marker arrives nothing under fb/sim/** has come before it.
"""

from __future__ import annotations

import asyncio
import contextlib
import threading
from collections.abc import AsyncIterator, Awaitable, Callable
from typing import Any

import pytest
import zenoh

from services.anomaly_expert.__main__ import AnomalyExpertService
from services.executor.core import Executor
from services.gateway.__main__ import GatewayService
from services.memory.__main__ import MemoryService
from services.planner.__main__ import PlannerService
from services.recorder.__main__ import RecorderService
from services.robot_sim.core import RobotSim
from shared.bus import Bus, MemoryBus, MemoryHub, Role, ZenohBus, keys
from shared.bus.roles import role_of
from shared.bus.service import serve_forever
from shared.errors import BoundaryError, ConfigError
from shared.messages import Observation, ObserveRequest, TaskEvent
from shared.settings import Settings
from tests.sessions import raw_session

SIM = zenoh.KeyExpr("fb/sim/**")
R = "robot_1"
REFUSED = ["fb/sim/**", "fb/s$*/**", "fb/**", "**", "*/sim/**", f"fb/*/{R}/truth", "fb/sim", keys.sim_verdict(R)]
ALLOWED = [keys.robot_state(R), "fb/task/**", keys.task_result(keys.ANY_TASK), keys.robot_begin(R), "fb/svc/*/*"]


def zenoh_says_sim(key_expr: str) -> bool:
    return bool(zenoh.KeyExpr(key_expr).intersects(SIM))


def test_the_cases_are_what_zenoh_says_they_are() -> None:
    """The oracle of every test below: Zenoh's intersection, with the key expressions as Zenoh reads them."""
    assert all(zenoh_says_sim(k) for k in REFUSED)
    assert not any(zenoh_says_sim(k) for k in ALLOWED)
    for k in REFUSED + ALLOWED:  # and the project's own check agrees
        assert keys.is_sim_key(k) == zenoh_says_sim(k), k


async def _never(req: ObserveRequest) -> Observation:
    raise AssertionError("not called")


def ways(bus: Bus, key_expr: str) -> dict[str, Callable[[], Awaitable[Any] | Any]]:
    """Every way a bus has to the bus, on `key_expr`."""
    return {
        "subscribe to": lambda: bus.subscribe(key_expr, lambda env: None),
        "query": lambda: bus.query(key_expr, ObserveRequest(), Observation, 0.1),
        "serve": lambda: bus.serve(key_expr, ObserveRequest, _never),
        "publish on": lambda: bus.publish(key_expr, TaskEvent(task_id="t", kind="info")),
        "declare a liveliness token on": lambda: bus.declare_token(key_expr),
        "watch the liveliness of": lambda: bus.watch_alive(key_expr, lambda key, alive: None),
        "ask the liveliness of": lambda: bus.alive(key_expr, 0.1),
    }


async def attempt(call: Callable[[], Awaitable[Any] | Any]) -> None:
    result = call()
    if asyncio.iscoroutine(result):
        await result


@pytest.mark.parametrize("key_expr", REFUSED)
async def test_a_brain_bus_refuses_every_way_to_the_answer_key(key_expr: str) -> None:
    bus = MemoryBus(MemoryHub(), "planner-renamed", role=PlannerService.ROLE)  # the class's role, not the name's
    try:
        for what, call in ways(bus, key_expr).items():
            with pytest.raises(BoundaryError) as refused:
                await attempt(call)
            message = str(refused.value)
            assert "planner-renamed" in message and repr(key_expr) in message and what in message, message
            assert "intersects fb/sim/**" in message, message
        assert bus.subscribed == [] and bus.queried == [] and bus.served == [] and bus.stats.published == 0
    finally:
        await bus.close()


async def test_a_bus_opened_without_a_role_is_a_brains() -> None:
    bus = MemoryBus(MemoryHub(), "gateway")  # a name is no role
    try:
        assert bus.role is Role.BRAIN
        with pytest.raises(BoundaryError):
            bus.subscribe(keys.SIM_ALL, lambda env: None)
    finally:
        await bus.close()


@pytest.mark.parametrize("key_expr", ALLOWED)
async def test_what_the_brain_reads_it_may(key_expr: str) -> None:
    hub = MemoryHub()
    bus = MemoryBus(hub, "executor", role=Role.BRAIN)
    try:
        bus.subscribe(key_expr, lambda env: None)
        bus.serve(key_expr, ObserveRequest, _never)
        bus.declare_token(key_expr)
        bus.watch_alive(key_expr, lambda key, alive: None)
        assert await bus.alive(key_expr) == [key_expr]
        if "*" not in key_expr:
            await bus.publish(key_expr, TaskEvent(task_id="t", kind="info"))
        assert bus.subscribed == [key_expr] and bus.served == [key_expr]
    finally:
        await bus.close()


@pytest.mark.parametrize("role", [Role.SIMULATOR, Role.OBSERVER])
async def test_the_simulator_and_the_observers_may_touch_it(role: Role) -> None:
    bus = MemoryBus(MemoryHub(), "anything", role=role)
    try:
        bus.subscribe(keys.SIM_ALL, lambda env: None)
        bus.subscribe(keys.ALL, lambda env: None)
        await bus.publish(keys.sim_verdict(R), TaskEvent(task_id="t", kind="info"))
        bus.declare_token(keys.sim_info(R))
        assert bus.subscribed == [keys.SIM_ALL, keys.ALL]
    finally:
        await bus.close()


def test_each_service_class_declares_its_role() -> None:
    brain = [PlannerService, Executor, AnomalyExpertService, MemoryService]
    assert [role_of(c) for c in brain] == [Role.BRAIN] * 4
    assert role_of(RobotSim) is Role.SIMULATOR
    assert role_of(GatewayService) is Role.OBSERVER and role_of(RecorderService) is Role.OBSERVER


async def test_the_shell_refuses_a_service_that_declares_no_role() -> None:
    class Roleless:
        def __init__(self, bus: Bus, settings: Settings) -> None:
            raise AssertionError("never built")

    with pytest.raises(ConfigError, match=r"roleless: .*Roleless declares no role"):
        # refused before the bus is opened: no router is needed, none is reached
        await serve_forever("roleless", Roleless, Settings(zenoh_connect="tcp/127.0.0.1:9"), asyncio.Event())


# ---------------------------------------------------------------- on a real router, seen by a raw Zenoh session
class Watcher:
    """A raw Zenoh session that sees every sample on fb/** and every liveliness token on fb/**, in order: an
    observer's, which the router lets see the answer key too (a brain's would see nothing there whatever the bus
    sent: tests/shared/test_router_acl.py)."""

    def __init__(self, endpoint: str) -> None:
        self.session = raw_session(endpoint, Role.OBSERVER)
        self.seen: list[str] = []
        self.lock = threading.Lock()
        self.loop = asyncio.get_running_loop()
        self.arrived: dict[str, asyncio.Event] = {}
        self.subs = [
            self.session.declare_subscriber("**", self._on),
            self.session.liveliness().declare_subscriber("**", self._on, history=True),
        ]

    def _on(self, sample: Any) -> None:
        key = str(sample.key_expr)
        with self.lock:
            self.seen.append(key)
        event = self.arrived.get(key)
        if event is not None:
            self.loop.call_soon_threadsafe(event.set)

    def expect(self, key: str) -> asyncio.Event:
        self.arrived[key] = asyncio.Event()
        return self.arrived[key]

    def sim_keys(self) -> list[str]:
        with self.lock:
            return [k for k in self.seen if zenoh_says_sim(k)]

    def close(self) -> None:
        for sub in self.subs:
            sub.undeclare()
        self.session.close()


@pytest.fixture
async def watched(zenoh_router: str) -> AsyncIterator[tuple[ZenohBus, Watcher]]:
    watcher = Watcher(zenoh_router)
    bus = await ZenohBus.connect("memory", [zenoh_router], 10, role=MemoryService.ROLE)
    try:
        yield bus, watcher
    finally:
        await bus.close()
        watcher.close()


@pytest.mark.bus
async def test_on_zenoh_nothing_of_a_brain_reaches_the_answer_key(watched: tuple[ZenohBus, Watcher]) -> None:
    bus, watcher = watched
    for key_expr in REFUSED:
        for call in ways(bus, key_expr).values():
            with pytest.raises(BoundaryError):
                await attempt(call)
    # The markers go out after every refusal, from the same session: had any refused put or token left, the
    # watcher would have seen it first.
    token, marker = keys.service_token("memory", "marker"), keys.task_event("marker")
    token_seen, marker_seen = watcher.expect(token), watcher.expect(marker)
    bus.declare_token(token)
    await asyncio.wait_for(token_seen.wait(), 10)
    while not marker_seen.is_set():  # until the watcher's subscription has reached the router
        await bus.publish(marker, TaskEvent(task_id="marker", kind="info"))
        with contextlib.suppress(TimeoutError):
            await asyncio.wait_for(marker_seen.wait(), 0.2)
    assert watcher.sim_keys() == []
    assert bus.subscribed == [] and bus.queried == [] and bus.served == []
