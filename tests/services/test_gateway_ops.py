"""The gateway's operations over an in-memory bus: task records in SQLite across a restart, tasks whose service dies
(from liveliness), cancelling a task, the robots and their e-stop, the API key, the OpenAPI document."""

from __future__ import annotations

from collections.abc import AsyncIterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import httpx
import pytest

from services.executor.skills import skill_specs
from services.gateway.__main__ import GatewayService
from services.gateway.app import create_app
from services.gateway.book import TaskBook, TaskRecord
from services.gateway.deps import GatewayState
from services.gateway.feed import subscribe
from services.gateway.lifelines import Lifelines
from services.gateway.store import TaskStore
from shared.bus import Envelope, MemoryBus, MemoryHub, Role, keys
from shared.errors import ConfigError
from shared.messages import (
    PRIMITIVE_KINDS,
    AnomalyLabel,
    EStop,
    PlanRequest,
    RobotInfo,
    RobotState,
    SetupReply,
    SetupRequest,
    SimInfo,
    TaskCancel,
    TaskEvent,
    TaskQuery,
    TaskRefereed,
    TaskRequest,
    TaskResult,
    TaskStanding,
    Verdict,
)
from shared.settings import Settings
from tests.services.util import OBJECTS, ROBOT, SEAL, Probe, eventually, simulator

KEY = "a-key-of-thirty-two-characters!!"


@dataclass
class Gw:
    state: GatewayState
    lifelines: Lifelines
    client: httpx.AsyncClient

    async def submit(self, **extra: Any) -> str:
        resp = await self.client.post("/tasks", json={"instruction": "pick up the red block", **extra})
        assert resp.status_code == 202, resp.text
        return str(resp.json()["id"])

    def record(self, task_id: str) -> Any:
        rec = self.state.book.get(task_id)
        assert rec is not None
        return rec


class Service:
    """A service's bus on the hub: its liveliness token, and what it publishes."""

    def __init__(self, hub: MemoryHub, name: str) -> None:
        self.bus = simulator(hub) if name == "robot-sim" else MemoryBus(hub, name)
        self.bus.declare_token(keys.service_token(name, self.bus.instance))

    async def event(self, task_id: str, status: str | None = None, kind: str = "status") -> None:
        ev = TaskEvent(task_id=task_id, kind=kind, status=status, message=f"{status or kind}")  # type: ignore[arg-type]
        await self.bus.publish(keys.task_event(task_id), ev)


class Gateways:
    """Gateways on one hub and one SQLite file, started and stopped like the service (without uvicorn)."""

    def __init__(self, hub: MemoryHub, path: Path, **settings: Any) -> None:
        self.hub, self.path = hub, path
        self.settings = Settings(robot_id=ROBOT, query_timeout_s=1.0, **settings)
        self.open: list[tuple[Gw, httpx.AsyncClient]] = []

    async def start(self) -> Gw:
        bus = MemoryBus(self.hub, "gateway", instance=f"g{len(self.open)}", role=Role.OBSERVER)
        state = GatewayState(bus=bus, settings=self.settings, book=TaskBook(TaskStore(self.path)), seal=SEAL)
        state.robot_wait_s = 0.2
        state.book.restore()
        lifelines = Lifelines(state)
        subscribe(state, lifelines)
        await lifelines.start()
        client = httpx.AsyncClient(transport=httpx.ASGITransport(app=create_app(state)), base_url="http://gateway")
        gw = Gw(state, lifelines, client)
        self.open.append((gw, client))
        return gw

    async def stop(self, gw: Gw) -> None:
        await gw.lifelines.stop()
        await gw.client.aclose()
        await gw.state.bus.close()
        gw.state.book.close()
        self.open = [(g, c) for g, c in self.open if g is not gw]


@pytest.fixture
async def gateways(hub: MemoryHub, tmp_path: Path) -> AsyncIterator[Gateways]:
    g = Gateways(hub, tmp_path / "gateway.sqlite3")
    yield g
    for gw, _ in list(g.open):
        await g.stop(gw)


class Sim(Service):
    """robot-sim: it announces the robot and its simulator, and keeps the setups it is given."""

    def __init__(self, hub: MemoryHub) -> None:
        super().__init__(hub, "robot-sim")
        self.setups: list[SetupRequest] = []
        self.bus.serve(keys.sim_setup(ROBOT), SetupRequest, self.on_setup)

    async def on_setup(self, req: SetupRequest) -> SetupReply:
        self.setups.append(req)
        return SetupReply(
            robot=ROBOT, task_id=req.task_id, scene=req.scene.name, seed=0, objects=OBJECTS, time_limit_s=9
        )

    async def announce(self) -> None:
        await self.bus.publish(keys.robot_info(ROBOT), RobotInfo(robot=ROBOT, primitives=list(PRIMITIVE_KINDS)))
        sim = SimInfo(robot=ROBOT, scenes=["block_picking"], anomalies=["gripper_slip"], scene="block_picking")
        await self.bus.publish(keys.sim_info(ROBOT), sim)


async def with_robot(gateways: Gateways, hub: MemoryHub) -> tuple[Gw, Sim]:
    gw = await gateways.start()
    sim = Sim(hub)
    await sim.announce()
    await eventually(lambda: ROBOT in gw.state.robots and ROBOT in gw.state.sims, what="the robot announced")
    return gw, sim


# ---------------------------------------------------------------- records in SQLite
async def test_records_and_events_are_served_after_a_restart(gateways: Gateways, hub: MemoryHub) -> None:
    gw, sim = await with_robot(gateways, hub)
    done = await gw.submit(scene={"name": "block_picking", "seed": 3})
    queued = await gw.submit()
    executor = Service(hub, "executor")
    await executor.event(done, "planning")
    await executor.event(done, "running")
    result = TaskResult(task_id=done, robot=ROBOT, instruction="pick up the red block", outcome="completed")
    await executor.bus.publish(keys.task_result(done), result)
    await eventually(lambda: gw.record(done).outcome is not None, what="the result in the book")
    before = (await gw.client.get(f"/tasks/{done}")).json()
    await gateways.stop(gw)

    again = await gateways.start()
    after = (await again.client.get(f"/tasks/{done}")).json()
    assert after == before and after["status"] == "running"  # still waiting for the referee's verdict
    assert [e["status"] for e in after["events"] if e["kind"] == "status"] == ["queued", "planning", "running"]
    assert (await again.client.get(f"/tasks/{queued}")).json()["status"] == "queued"
    assert [t["id"] for t in (await again.client.get("/tasks")).json()] == [done, queued]
    await sim.bus.publish(keys.sim_verdict(ROBOT), verdict(done))
    await eventually(lambda: again.record(done).final, what="the verdict completing the restored record")
    assert again.record(done).status == "succeeded"
    text = (await again.client.get(f"/tasks/{done}/events")).text
    assert text.count("event: status") == 4 and "event: result" in text
    for bus in (executor.bus, sim.bus):
        await bus.close()


def verdict(task_id: str) -> Verdict:
    return Verdict(robot=ROBOT, task_id=task_id, success=True)


async def test_a_result_labels_and_verdict_published_while_the_gateway_was_down_are_asked_for(
    gateways: Gateways, hub: MemoryHub
) -> None:
    gw, sim = await with_robot(gateways, hub)
    task_id = await gw.submit(scene={"name": "block_picking", "seed": 3})
    unknown = await gw.submit()
    executor = Service(hub, "executor")
    for t in (task_id, unknown):
        await executor.event(t, "running")
    await eventually(lambda: gw.record(unknown).status == "running", what="both picked up")
    await gateways.stop(gw)

    # While the gateway is down: the task ends, an anomaly was injected, the referee judges; nobody hears it.
    result = TaskResult(task_id=task_id, robot=ROBOT, instruction="pick up the red block", outcome="completed")
    label = AnomalyLabel(robot=ROBOT, task_id=task_id, type="gripper_slip", cls="recoverable", sim_time=4.0)
    asked: list[str] = []

    async def standing(q: TaskQuery) -> TaskStanding:
        asked.append(q.task_id)
        if q.task_id == task_id:
            return TaskStanding(task_id=q.task_id, standing="ended", result=result)
        return TaskStanding(task_id=q.task_id, standing="unknown")

    async def refereed(q: TaskQuery) -> TaskRefereed:
        return TaskRefereed(task_id=q.task_id, labels=[label], verdict=verdict(q.task_id))

    executor.bus.serve(keys.executor_tasks(ROBOT), TaskQuery, standing)
    sim.bus.serve(keys.sim_refereed(ROBOT), TaskQuery, refereed)
    again = await gateways.start()
    await eventually(lambda: again.record(task_id).final and again.record(unknown).final, what="both ended")
    rec = again.record(task_id)
    assert rec.status == "succeeded" and rec.outcome == {"outcome": "completed", "reason": ""}, rec
    assert [i["type"] for i in rec.injected] == ["gripper_slip"]
    assert sorted(asked) == sorted([task_id, unknown])
    assert again.record(unknown).status == "failed" and "does not know the task" in again.record(unknown).reason
    await again.state.book.on_label(label)  # the same label heard live as well: counted once
    assert len(again.state.book.track(task_id).labels) == 1  # type: ignore[union-attr]
    for bus in (executor.bus, sim.bus):
        await bus.close()


async def test_queued_tasks_are_sent_again_when_the_gateway_restarts(
    gateways: Gateways, hub: MemoryHub, probe: Probe
) -> None:
    gw, sim = await with_robot(gateways, hub)
    first, second = await gw.submit(), await gw.submit(scene={"name": "block_picking"})
    await gateways.stop(gw)
    executor = Service(hub, "executor")  # alive when the gateway comes back
    sim.setups.clear()
    await gateways.start()
    requests = lambda: [r.task_id for r in probe.of(TaskRequest)]  # noqa: E731
    # The robot's executor has one task at a time: the first was handed over, the second waits in the gateway.
    await eventually(lambda: requests() == [first, first], what="the task handed over sent again")
    await eventually(lambda: [s.task_id for s in sim.setups] == [second], what="the scene set up again")
    await executor.event(first, "planning")
    result = TaskResult(task_id=first, robot=ROBOT, instruction="pick up the red block", outcome="completed")
    await executor.bus.publish(keys.task_result(first), result)
    await eventually(lambda: requests() == [first, first, second], what="the second handed over once the first ended")
    for bus in (executor.bus, sim.bus):
        await bus.close()


async def test_queued_tasks_are_sent_when_an_executor_comes_back(
    gateways: Gateways, hub: MemoryHub, probe: Probe
) -> None:
    gw, sim = await with_robot(gateways, hub)
    task_id = await gw.submit()
    assert [r.task_id for r in probe.of(TaskRequest)] == [task_id]
    executor = Service(hub, "executor")
    await eventually(lambda: len(probe.of(TaskRequest)) == 2, what="the task sent to the executor that appeared")
    assert gw.record(task_id).status == "queued"
    for bus in (executor.bus, sim.bus):
        await bus.close()


# ---------------------------------------------------------------- a service dies under a task
async def test_a_task_whose_executor_dies_fails_naming_it(gateways: Gateways, hub: MemoryHub, probe: Probe) -> None:
    gw, sim = await with_robot(gateways, hub)
    running, waiting = await gw.submit(), await gw.submit()
    executor = Service(hub, "executor")
    await executor.event(running, "planning")
    await eventually(lambda: gw.record(running).status == "planning", what="picked up")
    await executor.bus.close()  # its token goes, as when the process is killed
    await eventually(lambda: gw.record(running).final, what="the task failed")
    rec = gw.record(running)
    assert rec.status == "failed" and "the executor (executor/mem) died" in rec.reason, rec.reason
    assert gw.record(waiting).status == "queued"  # it runs once an executor is back
    await eventually(lambda: probe.of(TaskCancel), what="the cancel sent")  # published after the record ended
    [cancel] = probe.of(TaskCancel)
    assert cancel.task_id == running and "executor" in cancel.reason
    await sim.bus.close()


async def test_a_task_waiting_for_its_program_fails_when_the_planner_dies(gateways: Gateways, hub: MemoryHub) -> None:
    gw, sim = await with_robot(gateways, hub)
    planner, executor = Service(hub, "planner"), Service(hub, "executor")
    task_id = await gw.submit()
    await executor.event(task_id, "planning")
    plan = PlanRequest(task_id=task_id, robot=ROBOT, instruction="pick up the red block", skills=[])
    await executor.bus.publish(keys.task_plan_request(task_id), plan)
    await eventually(lambda: gw.state.book.track(task_id).plans == {1}, what="the plan request seen")  # type: ignore[union-attr]
    await planner.bus.close()
    await eventually(lambda: gw.record(task_id).final, what="the task failed")
    assert "the planner (planner/mem) died while the task waited for its program" in gw.record(task_id).reason

    other = await gw.submit()  # no planner at all now: the program asked for would never come
    await executor.event(other, "planning")
    await executor.bus.publish(keys.task_plan_request(other), plan.model_copy(update={"task_id": other}))
    await eventually(lambda: gw.record(other).final, what="the second task failed")
    assert "no planner is alive" in gw.record(other).reason
    for bus in (executor.bus, sim.bus):
        await bus.close()


async def running_task(gateways: Gateways, hub: MemoryHub) -> tuple[Gw, Sim, Service, str]:
    """A gateway with a robot, an executor, and a task the executor reports running."""
    gw, sim = await with_robot(gateways, hub)
    executor = Service(hub, "executor")
    task_id = await gw.submit()
    await executor.event(task_id, "running")
    await eventually(lambda: gw.record(task_id).status == "running", what="running")
    return gw, sim, executor, task_id


async def test_a_running_task_fails_when_its_robot_sim_dies(gateways: Gateways, hub: MemoryHub) -> None:
    gw, sim, executor, task_id = await running_task(gateways, hub)
    await sim.bus.close()
    await eventually(lambda: gw.record(task_id).final, what="the task failed")
    assert f"robot-sim (robot-sim/mem), which drives {ROBOT}, died" in gw.record(task_id).reason
    await executor.bus.close()


async def test_a_task_whose_executor_went_while_the_gateway_was_down_fails(gateways: Gateways, hub: MemoryHub) -> None:
    gw, sim, executor, task_id = await running_task(gateways, hub)
    await gateways.stop(gw)
    await executor.bus.close()
    again = await gateways.start()
    await eventually(lambda: again.record(task_id).final, what="the task failed once its executor did not answer")
    rec = again.record(task_id)
    assert rec.status == "failed" and "executor/mem" in rec.reason and "while the gateway was down" in rec.reason
    await sim.bus.close()


async def test_a_task_that_waited_for_its_program_fails_if_no_planner_is_back(
    gateways: Gateways, hub: MemoryHub
) -> None:
    gw, sim = await with_robot(gateways, hub)
    planner, executor = Service(hub, "planner"), Service(hub, "executor")
    task_id = await gw.submit()
    await executor.event(task_id, "planning")
    plan = PlanRequest(task_id=task_id, robot=ROBOT, instruction="pick up the red block", skills=[])
    await executor.bus.publish(keys.task_plan_request(task_id), plan)
    await eventually(lambda: gw.state.book.track(task_id).plans == {1}, what="the plan request seen")  # type: ignore[union-attr]
    await gateways.stop(gw)
    await planner.bus.close()

    async def planning(q: TaskQuery) -> TaskStanding:
        return TaskStanding(task_id=q.task_id, standing="running")

    executor.bus.serve(keys.executor_tasks(ROBOT), TaskQuery, planning)
    again = await gateways.start()
    await eventually(lambda: again.record(task_id).final, what="the task failed")
    assert (
        "no planner is alive: the task waited for its program while the gateway was down"
        in again.record(task_id).reason
    )
    for bus in (executor.bus, sim.bus):
        await bus.close()


async def test_a_result_that_never_comes_fails_the_task(hub: MemoryHub, tmp_path: Path) -> None:
    book = TaskBook(TaskStore(tmp_path / "g.sqlite3"), result_wait_s=0.05, result_wait_is="FB_X")
    book.add(TaskRecord(id="t1", status="queued", instruction="x", robot=ROBOT))
    await book.on_event(TaskEvent(task_id="t1", kind="status", status="planning"), "executor/1")
    await eventually(lambda: book.get("t1").final, what="the task failed")  # type: ignore[union-attr]
    assert book.get("t1").reason == "no result from the executor within 0.05 s of its start (FB_X)"  # type: ignore[union-attr]
    book.close()


# ---------------------------------------------------------------- DELETE /tasks/{id}
async def test_cancelling_a_queued_task(gateways: Gateways, hub: MemoryHub, probe: Probe) -> None:
    gw, sim = await with_robot(gateways, hub)
    task_id = await gw.submit()
    resp = await gw.client.delete(f"/tasks/{task_id}")
    assert resp.status_code == 200, resp.text
    assert resp.json()["status"] == "cancelled" and "cancelled by an operator" in resp.json()["reason"]
    assert [c.task_id for c in probe.of(TaskCancel)] == [task_id]
    again = await gw.client.delete(f"/tasks/{task_id}")
    assert again.status_code == 409 and "already ended (cancelled)" in again.json()["error"]
    missing = await gw.client.delete("/tasks/nope")
    assert missing.status_code == 404 and "nope" in missing.json()["error"]
    executor = Service(hub, "executor")  # an executor coming back is not sent a cancelled task
    await eventually(lambda: gw.state.alive >= {"executor/mem"}, what="the executor seen")
    assert [r.task_id for r in probe.of(TaskRequest)] == [task_id]
    for bus in (executor.bus, sim.bus):
        await bus.close()


async def test_cancelling_a_running_task_waits_for_the_executor(gateways: Gateways, hub: MemoryHub) -> None:
    gw, sim, executor, task_id = await running_task(gateways, hub)

    async def on_cancel(env: Envelope) -> None:  # what the executor does: stop the skill, report the run cancelled
        cancel = env.decode(TaskCancel)
        result = TaskResult(
            task_id=cancel.task_id, robot=ROBOT, instruction="x", outcome="cancelled", reason=cancel.reason
        )
        await executor.bus.publish(keys.task_result(cancel.task_id), result)

    executor.bus.subscribe(keys.task_cancel(keys.ANY_TASK), on_cancel)
    resp = await gw.client.delete(f"/tasks/{task_id}")
    assert resp.status_code == 200, resp.text
    body = resp.json()
    assert body["status"] == "cancelled" and body["outcome"]["outcome"] == "cancelled"
    assert body["reason"] == "cancelled by an operator (DELETE /tasks/{id})"
    for bus in (executor.bus, sim.bus):
        await bus.close()


async def test_a_running_task_the_executor_does_not_confirm_is_cancelled_all_the_same(
    gateways: Gateways, hub: MemoryHub
) -> None:
    gw, sim, executor, task_id = await running_task(gateways, hub)
    resp = await gw.client.delete(f"/tasks/{task_id}")
    assert resp.status_code == 200 and resp.json()["status"] == "cancelled"
    assert "the executor did not confirm within 1 s" in resp.json()["reason"]
    for bus in (executor.bus, sim.bus):
        await bus.close()


# ---------------------------------------------------------------- robots
async def test_robots_list_what_each_robot_announced(gateways: Gateways, hub: MemoryHub) -> None:
    gw, sim = await with_robot(gateways, hub)
    state = RobotState(robot=ROBOT, sim_time=1.5, joints=[0.0] * 6, gripper=0.04, tcp=(0.1, 0.2, 0.3), skill="lift")
    await sim.bus.publish(keys.robot_state(ROBOT), state)
    await eventually(lambda: ROBOT in gw.state.states, what="the state seen")
    [robot] = (await gw.client.get("/robots")).json()
    assert robot["id"] == ROBOT and robot["connected"] is True
    assert [s["name"] for s in robot["skills"]] == [s.name for s in skill_specs()]  # the brain's, on its primitives
    assert robot["primitives"] == list(PRIMITIVE_KINDS)
    assert "objects" not in robot and robot["scene"] == "block_picking"  # the setup's name, from the simulator
    assert robot["simulator"]["scenes"] == ["block_picking"] and robot["simulator"]["anomalies"] == ["gripper_slip"]
    assert robot["state"]["skill"] == "lift" and robot["state"]["sim_time"] == 1.5
    assert robot["estop"] == {"engaged": False, "reason": ""} and robot["task"] is None
    await sim.bus.close()
    await eventually(lambda: "robot-sim/mem" not in gw.state.alive, what="robot-sim gone")
    assert (await gw.client.get("/robots")).json()[0]["connected"] is False


async def test_estop_and_release_go_to_the_robot(gateways: Gateways, hub: MemoryHub, probe: Probe) -> None:
    gw, sim = await with_robot(gateways, hub)
    resp = await gw.client.post(f"/robots/{ROBOT}/estop", json={"reason": "a person in the cell"})
    assert resp.status_code == 200, resp.text
    assert resp.json()["estop"] == {"engaged": True, "reason": "a person in the cell"}
    released = await gw.client.post(f"/robots/{ROBOT}/release")
    assert released.status_code == 200 and released.json()["estop"]["engaged"] is False
    stops = probe.of(EStop, keys.robot_estop(ROBOT))
    assert [(s.engaged, s.reason) for s in stops] == [(True, "a person in the cell"), (False, "released over HTTP")]
    missing = await gw.client.post("/robots/r9/estop")
    assert missing.status_code == 404 and ROBOT in missing.json()["error"]
    bad = await gw.client.post(f"/robots/{ROBOT}/estop", json={"why": "x"})
    assert bad.status_code == 422 and "why" in bad.json()["error"]
    await sim.bus.close()


# ---------------------------------------------------------------- the API key
async def test_with_a_key_every_change_needs_it(hub: MemoryHub, tmp_path: Path) -> None:
    gateways = Gateways(hub, tmp_path / "g.sqlite3", api_key=KEY)
    gw, sim = await with_robot(gateways, hub)
    body = {"instruction": "pick up the red block"}
    for headers in ({}, {"Authorization": "Bearer wrong"}, {"Authorization": KEY}, {"Authorization": f"Basic {KEY}"}):
        resp = await gw.client.post("/tasks", json=body, headers=headers)
        assert resp.status_code == 401 and "Authorization: Bearer" in resp.json()["error"], headers
        assert resp.headers["www-authenticate"] == "Bearer"
    for path in ("/tasks/x", f"/robots/{ROBOT}/estop"):
        assert (await gw.client.request("DELETE" if path == "/tasks/x" else "POST", path)).status_code == 401
    ok = await gw.client.post("/tasks", json=body, headers={"Authorization": f"Bearer {KEY}"})
    assert ok.status_code == 202
    assert (await gw.client.get(f"/tasks/{ok.json()['id']}")).status_code == 200  # reading needs no key
    doc = (await gw.client.get("/openapi.json")).json()
    assert doc["components"]["securitySchemes"] == {
        "bearer": {"type": "http", "scheme": "bearer", "description": "the gateway's FB_API_KEY"}
    }
    assert doc["paths"]["/tasks"]["post"]["security"] == [{"bearer": []}]
    assert "401" in doc["paths"]["/robots/{robot_id}/estop"]["post"]["responses"]
    assert "security" not in doc["paths"]["/tasks"]["get"]
    for gwx, _ in list(gateways.open):
        await gateways.stop(gwx)
    await sim.bus.close()


async def test_without_a_key_the_gateway_listens_on_loopback_only(hub: MemoryHub, tmp_path: Path) -> None:
    bus = MemoryBus(hub, "gateway", role=Role.OBSERVER)
    with pytest.raises(ConfigError, match="FB_API_KEY"):
        GatewayService(bus, Settings(http_host="0.0.0.0", data_dir=tmp_path))
    GatewayService(bus, Settings(http_host="0.0.0.0", data_dir=tmp_path, api_key=KEY)).state.book.close()
    GatewayService(bus, Settings(http_host="127.0.0.1", data_dir=tmp_path)).state.book.close()
    await bus.close()


def test_a_short_key_is_refused() -> None:
    with pytest.raises(ValueError, match="at least 16"):
        Settings(api_key="short")
    assert Settings(api_key="  ").api_key is None


# ---------------------------------------------------------------- the OpenAPI document
async def test_the_document_links_a_task_to_its_record_events_and_cancel(gateways: Gateways, hub: MemoryHub) -> None:
    gw, sim = await with_robot(gateways, hub)
    doc = (await gw.client.get("/openapi.json")).json()
    operations = {op["operationId"] for path in doc["paths"].values() for op in path.values()}
    links = doc["paths"]["/tasks"]["post"]["responses"]["202"]["links"]
    assert set(links) == {"GetTask", "TaskEvents", "CancelTask"}
    assert {link["operationId"] for link in links.values()} <= operations
    schemas = doc["components"]["schemas"]
    assert schemas["SceneSpec"]["properties"]["name"]["enum"] == ["block_picking"]  # what robot-sim announced
    assert schemas["InjectSpec"]["properties"]["type"]["enum"] == ["gripper_slip"]
    allow = (await gw.client.options("/tasks/abc")).headers["allow"]
    assert allow == "DELETE, GET, OPTIONS"
    await sim.bus.close()


async def test_an_event_stream_resumes_after_the_last_event_id(hub: MemoryHub, tmp_path: Path) -> None:
    gateways = Gateways(hub, tmp_path / "g.sqlite3", sse_max_s=0.2)
    gw, sim = await with_robot(gateways, hub)
    task_id = await gw.submit()
    executor = Service(hub, "executor")
    await executor.event(task_id, "planning")
    await eventually(lambda: len(gw.record(task_id).events) == 2, what="two events")
    first = (await gw.client.get(f"/tasks/{task_id}/events")).text  # ends after FB_SSE_MAX_S, the task running
    assert first.count("\nid: ") + first.startswith("id: ") == 2 and "id: 2\n" in first and "result" not in first
    await executor.event(task_id, "running")
    resumed = (await gw.client.get(f"/tasks/{task_id}/events", headers={"Last-Event-ID": "2"})).text
    assert "id: 3\n" in resumed and "id: 2\n" not in resumed and '"status":"running"' in resumed
    bad = await gw.client.get(f"/tasks/{task_id}/events", headers={"Last-Event-ID": "two"})
    assert bad.status_code == 422 and "Last-Event-ID" in bad.json()["error"]
    for g, _ in list(gateways.open):
        await gateways.stop(g)
    for bus in (executor.bus, sim.bus):
        await bus.close()
