"""GET /metrics over an in-memory bus: what the gateway sees on the bus, in Prometheus text, read back with
prometheus_client's own parser. The cluster test (tests/e2e/test_garbage.py) reads it from the real processes."""

from __future__ import annotations

from collections.abc import AsyncIterator

import httpx
import pytest
from prometheus_client.parser import text_string_to_metric_families

from services.gateway.app import create_app
from services.gateway.book import TaskRecord
from services.gateway.deps import GatewayState
from shared.bus import MemoryBus, MemoryHub, Role, keys
from shared.messages import Heartbeat, SkillResult, TaskResult, VLMResponse
from shared.settings import Settings
from tests.services.util import ROBOT, eventually


def samples(text: str) -> dict[tuple[str, tuple[tuple[str, str], ...]], float]:
    """Every sample of the exposition: (name, sorted labels) -> value."""
    return {
        (s.name, tuple(sorted(s.labels.items()))): s.value
        for family in text_string_to_metric_families(text)
        for s in family.samples
    }


@pytest.fixture
async def gateway(hub: MemoryHub) -> AsyncIterator[tuple[GatewayState, httpx.AsyncClient, MemoryBus]]:
    state = GatewayState(bus=MemoryBus(hub, "gateway", role=Role.OBSERVER), settings=Settings(robot_id=ROBOT))
    others = MemoryBus(hub, "others")
    transport = httpx.ASGITransport(app=create_app(state))
    async with httpx.AsyncClient(transport=transport, base_url="http://gateway") as client:
        yield state, client, others
    await state.bus.close()
    await others.close()


def beat(service: str, pid: int, started_at: float, malformed: dict[str, int], dropped: dict[str, int]) -> Heartbeat:
    return Heartbeat(
        service=service,
        instance=str(pid),
        pid=pid,
        started_at=started_at,
        uptime_s=1.0,
        counters={"malformed": sum(malformed.values()), "dropped": sum(dropped.values())},
        malformed=malformed,
        dropped=dropped,
    )


async def test_metrics_count_what_the_gateway_sees(gateway: tuple[GatewayState, httpx.AsyncClient, MemoryBus]) -> None:
    state, client, bus = gateway
    for i, status in enumerate(["succeeded", "succeeded", "failed", "running"]):
        state.book.add(TaskRecord(id=f"t{i}", status=status, instruction="pick up the red block", robot=ROBOT))

    # The executor ran twice (a restart), the recorder once; counts of an incarnation only grow.
    ev = "fb/task/*/event"
    await bus.publish(keys.heartbeat("executor", "10"), beat("executor", 10, 1.0, {ev: 1}, {}))
    await bus.publish(keys.heartbeat("executor", "10"), beat("executor", 10, 1.0, {ev: 3}, {"fb/robot/r/state": 2}))
    await bus.publish(keys.heartbeat("executor", "11"), beat("executor", 11, 9.0, {ev: 2}, {}))
    await bus.publish(keys.heartbeat("recorder", "12"), beat("recorder", 12, 1.0, {}, {}))
    for i, ok in enumerate([True, True, False]):
        usage = {"prompt_tokens": 100, "completion_tokens": 20, "total_tokens": 120} if ok else {}
        await bus.publish(
            keys.vlm_response("t0"),
            VLMResponse(task_id="t0", call_index=i, backend="offline", model="m", ok=ok, usage=usage),
        )
    detections = [{"tier": 1, "resolved": True}, {"tier": 1, "resolved": True}, {"tier": 3, "resolved": False}]
    await bus.publish(
        keys.task_result("t0"),
        TaskResult(task_id="t0", robot=ROBOT, instruction="x", outcome="completed", detections=detections),
    )
    for wall in (0.2, 0.4, 3.0):
        result = SkillResult(goal_id="g", skill="grasp", status="succeeded", wall_duration=wall, sim_duration=wall / 2)
        await bus.publish(keys.skill_result(ROBOT), result)

    async def scrape() -> dict[tuple[str, tuple[tuple[str, str], ...]], float]:
        resp = await client.get("/metrics")
        assert resp.status_code == 200 and resp.headers["content-type"].startswith("text/plain")
        return samples(resp.text)

    await eventually(lambda: state.bus.stats.received >= 11, what="the gateway to take it all in")
    got = await scrape()
    assert got[("fb_tasks", (("status", "succeeded"),))] == 2
    assert got[("fb_tasks", (("status", "failed"),))] == 1
    assert got[("fb_tasks", (("status", "running"),))] == 1
    assert got[("fb_tasks", (("status", "queued"),))] == 0
    assert got[("fb_vlm_calls_total", (("backend", "offline"), ("model", "m"), ("ok", "true")))] == 2
    assert got[("fb_vlm_calls_total", (("backend", "offline"), ("model", "m"), ("ok", "false")))] == 1
    assert got[("fb_vlm_tokens_total", (("backend", "offline"), ("kind", "prompt"), ("model", "m")))] == 200
    assert got[("fb_vlm_tokens_total", (("backend", "offline"), ("kind", "completion"), ("model", "m")))] == 40
    assert ("fb_vlm_tokens_total", (("backend", "offline"), ("kind", "total"), ("model", "m"))) not in got
    assert got[("fb_anomalies_total", (("resolved", "true"), ("tier", "1")))] == 2
    assert got[("fb_anomalies_total", (("resolved", "false"), ("tier", "3")))] == 1
    grasp = (("skill", "grasp"), ("status", "succeeded"))
    assert got[("fb_skill_duration_seconds_count", grasp)] == 3
    assert got[("fb_skill_duration_seconds_sum", grasp)] == pytest.approx(3.6)
    assert got[("fb_skill_duration_seconds_bucket", (("le", "0.5"), *grasp))] == 2
    assert got[("fb_skill_sim_duration_seconds_sum", grasp)] == pytest.approx(1.8)
    # 3 from the first incarnation's last beat, 2 from the second's.
    assert got[("fb_bus_malformed_total", (("key", ev), ("service", "executor")))] == 5
    assert got[("fb_bus_dropped_total", (("key", "fb/robot/r/state"), ("service", "executor")))] == 2
    assert got[("fb_service_restarts_total", (("service", "executor"),))] == 1
    assert got[("fb_service_restarts_total", (("service", "recorder"),))] == 0


async def test_garbage_on_the_metrics_keys_is_counted_not_fatal(
    gateway: tuple[GatewayState, httpx.AsyncClient, MemoryBus], hub: MemoryHub
) -> None:
    state, client, _ = gateway
    for key in (keys.heartbeat("x", "1"), keys.vlm_response("t"), keys.task_result("t"), keys.skill_result(ROBOT)):
        hub.put_raw(key, b"{not json")
    await eventually(lambda: sum(state.bus.malformed.values()) >= 4, what="the garbage counted")
    assert state.bus.malformed[keys.ALL_HEARTBEATS] == 1
    resp = await client.get("/metrics")
    assert resp.status_code == 200
    assert not [s for s in samples(resp.text) if s[0] == "fb_service_restarts_total"]
