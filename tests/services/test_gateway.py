"""The gateway's HTTP API over an in-memory bus: submitting tasks, bad input, the task record, SSE and health."""

from __future__ import annotations

import asyncio
import json
from collections.abc import AsyncIterator
from dataclasses import dataclass
from typing import Any

import httpx
import pytest

from services.gateway.app import create_app
from services.gateway.deps import GatewayState
from services.gateway.routes.health import SERVICES
from shared.bus import Envelope, MemoryBus, MemoryHub, Role, keys
from shared.errors import Refused
from shared.messages import (
    PRIMITIVE_KINDS,
    AnomalyLabel,
    ProgramMessage,
    RobotInfo,
    SetupReply,
    SetupRequest,
    SimInfo,
    TaskEvent,
    TaskRequest,
    TaskResult,
    Verdict,
)
from shared.program import parse_het
from shared.settings import Settings
from tests.services.util import OBJECTS, ROBOT, SEAL, SKILLS, Probe, eventually, simulator

PROGRAM = 'def main():\n    locate("red_block")\n    grasp("red_block")\n'


class FakeSim:
    """The simulator's side of robot-sim: it keeps each task's setup, refusing a target its scene lacks."""

    def __init__(self, hub: MemoryHub) -> None:
        self.bus = simulator(hub)
        self.setups: list[SetupRequest] = []
        self.bus.serve(keys.sim_setup(ROBOT), SetupRequest, self.on_setup)

    async def on_setup(self, req: SetupRequest) -> SetupReply:
        if req.scene.target not in (None, *OBJECTS):
            raise Refused(f"scene {req.scene.name!r} has no {req.scene.target!r}")
        self.setups.append(req)
        return SetupReply(
            robot=ROBOT,
            task_id=req.task_id,
            scene=req.scene.name,
            seed=req.scene.seed,
            objects=OBJECTS,
            time_limit_s=30,
        )


@dataclass
class Gateway:
    state: GatewayState
    client: httpx.AsyncClient
    sim: FakeSim


@pytest.fixture
async def gw(hub: MemoryHub) -> AsyncIterator[Gateway]:
    bus = MemoryBus(hub, "gateway", role=Role.OBSERVER)
    state = GatewayState(bus=bus, settings=Settings(robot_id=ROBOT, query_timeout_s=1.0), seal=SEAL)
    state.robots[ROBOT] = RobotInfo(robot=ROBOT, primitives=list(PRIMITIVE_KINDS))
    state.sims[ROBOT] = SimInfo(robot=ROBOT, scenes=["block_picking"], anomalies=["gripper_slip"])
    sim = FakeSim(hub)
    transport = httpx.ASGITransport(app=create_app(state))
    async with httpx.AsyncClient(transport=transport, base_url="http://gateway") as client:
        yield Gateway(state, client, sim)
    await bus.close()
    await sim.bus.close()


async def submit(gw: Gateway, instruction: str = "pick up the red block", **extra: Any) -> str:
    resp = await gw.client.post("/tasks", json={"instruction": instruction, **extra})
    assert resp.status_code == 202, resp.text
    return str(resp.json()["id"])


# ---------------------------------------------------------------- POST /tasks
async def test_post_task_is_accepted_and_published(gw: Gateway, probe: Probe) -> None:
    body = {"instruction": "  pick up the red block ", "scene": {"name": "block_picking", "seed": 7}}
    resp = await gw.client.post("/tasks", json=body)
    assert resp.status_code == 202
    data = resp.json()
    assert set(data) == {"id", "status"} and data["status"] == "queued"
    task_id = data["id"]
    keys.chunk(task_id)  # usable in a key

    await eventually(lambda: probe.of(TaskRequest) and probe.of(TaskEvent), what="request and event on the bus")
    [req] = probe.of(TaskRequest, keys.task_request(task_id))
    assert req.instruction == "pick up the red block"  # stripped
    assert req.robot == ROBOT
    assert not {"scene", "inject"} & set(req.model_dump())  # the brain gets the instruction alone
    [setup] = gw.sim.setups  # the scene went to the simulator, before the task was published
    assert (setup.task_id, setup.scene.name, setup.scene.seed) == (task_id, "block_picking", 7)
    assert setup.instruction == "pick up the red block"
    [ev] = probe.of(TaskEvent, keys.task_event(task_id))
    assert (ev.kind, ev.status) == ("status", "queued")

    rec = (await gw.client.get(f"/tasks/{task_id}")).json()
    assert rec["status"] == "queued" and rec["robot"] == ROBOT and rec["instruction"] == "pick up the red block"
    assert "submitted_at" in rec["timings"]
    listed = (await gw.client.get("/tasks")).json()
    assert [t["id"] for t in listed] == [task_id]


async def test_two_tasks_get_distinct_ids(gw: Gateway) -> None:
    assert await submit(gw) != await submit(gw)


BAD_BODIES = {
    "missing instruction": ({"robot": ROBOT}, 422, ["instruction", "required"]),
    "empty instruction": ({"instruction": ""}, 422, ["instruction", "empty"]),
    "blank instruction": ({"instruction": " \t\n "}, 422, ["instruction", "empty"]),
    "instruction not a string": ({"instruction": 123}, 422, ["instruction", "string"]),
    "instruction too long": ({"instruction": "x" * 2001}, 422, ["instruction", "2000"]),
    "scene not an object": ({"instruction": "pick", "scene": "block_picking"}, 422, ["scene"]),
    "scene without name": ({"instruction": "pick", "scene": {"seed": 1}}, 422, ["scene.name", "required"]),
    "negative seed": ({"instruction": "pick", "scene": {"name": "block_picking", "seed": -1}}, 422, ["seed"]),
    "seed a word": ({"instruction": "pick", "scene": {"name": "block_picking", "seed": "three"}}, 422, ["seed"]),
    "seed a fraction": ({"instruction": "pick", "scene": {"name": "block_picking", "seed": 1.5}}, 422, ["seed"]),
    "unknown scene": ({"instruction": "pick", "scene": {"name": "tea_party"}}, 422, ["tea_party", "block_picking"]),
    "unknown robot": ({"instruction": "pick", "robot": "ur10-9"}, 422, ["ur10-9", ROBOT]),
    "lighting out of range": (
        {"instruction": "pick", "scene": {"name": "block_picking", "perturb": {"lighting": 5}}},
        422,
        ["scene.perturb.lighting", "less than or equal to 2"],
    ),
    "an unknown perturbation": (
        {"instruction": "pick", "scene": {"name": "block_picking", "perturb": {"gravity": 2}}},
        422,
        ["scene.perturb.gravity", "not a field"],
    ),
    "a perturbation given as true or false": (
        {"instruction": "pick", "scene": {"name": "block_picking", "perturb": {"camera_error_deg": False}}},
        422,
        ["scene.perturb.camera_error_deg", "not true or false"],
    ),
    "a table colour of two channels": (
        {"instruction": "pick", "scene": {"name": "block_picking", "perturb": {"table_rgb": [0.5, 0.5]}}},
        422,
        ["scene.perturb.table_rgb"],
    ),
    "robot not a string": ({"instruction": "pick", "robot": 5}, 422, ["robot"]),
    "unknown field": ({"instruction": "pick", "colour": "red"}, 422, ["colour", "not a field"]),
    "inject of a wrong shape": ({"instruction": "pick", "inject": [{"kind": "slip"}]}, 422, ["inject.0", "type"]),
    "inject with two triggers": (
        {
            "instruction": "pick",
            "scene": {"name": "block_picking"},
            "inject": [{"type": "gripper_slip", "on": "lifted", "at_s": 1}],
        },
        422,
        ["exactly one of 'on'"],
    ),
    "inject after a skill": (
        {
            "instruction": "pick",
            "scene": {"name": "block_picking"},
            "inject": [{"type": "gripper_slip", "after": "lift"}],
        },
        422,
        ["'after' (a skill's name) is no trigger", "'on'"],
    ),
    "inject with a delay but no event": (
        {
            "instruction": "pick",
            "scene": {"name": "block_picking"},
            "inject": [{"type": "gripper_slip", "at_s": 1.0, "delay_s": 0.5}],
        },
        422,
        ["'delay_s' goes with an 'on' trigger"],
    ),
    "inject of an unknown type": (
        {"instruction": "pick", "scene": {"name": "block_picking"}, "inject": [{"type": "meteor", "at_s": 1.0}]},
        422,
        ["cannot inject 'meteor'", "gripper_slip"],
    ),
    "a target the scene lacks": (
        {"instruction": "pick", "scene": {"name": "block_picking", "target": "moon"}},
        409,
        ["simulator refuses", "moon"],
    ),
    "inject without a scene": (
        {"instruction": "pick", "inject": [{"type": "gripper_slip", "on": "lifted"}]},
        422,
        ["inject needs a scene"],
    ),
    "inject at a NaN time": (
        {
            "instruction": "pick",
            "scene": {"name": "block_picking"},
            "inject": [{"type": "gripper_slip", "at_s": "nan"}],
        },
        422,
        ["at_s"],
    ),
    "JSON array": ([{"instruction": "pick"}], 422, ["JSON object"]),
    "JSON string": ("pick up the red block", 422, ["JSON object"]),
    "JSON null": (None, 422, ["JSON object"]),
}


@pytest.mark.parametrize("case", list(BAD_BODIES))
async def test_bad_task_bodies_are_4xx_with_a_readable_error(gw: Gateway, probe: Probe, case: str) -> None:
    body, status, words = BAD_BODIES[case]
    resp = await gw.client.post("/tasks", content=json.dumps(body), headers={"content-type": "application/json"})
    assert resp.status_code == status, resp.text
    error = resp.json()["error"]
    assert isinstance(error, str) and error.strip()
    for word in words:
        assert word in error, f"{word!r} not in {error!r}"
    await asyncio.sleep(0.01)
    assert not probe.of(TaskRequest), "a refused task must not reach the bus"
    assert gw.state.book.all() == []


@pytest.mark.parametrize("seed", ["3", True, 2.5, None])
async def test_seed_must_be_a_json_integer(gw: Gateway, seed: object) -> None:
    resp = await gw.client.post(
        "/tasks", json={"instruction": "pick", "scene": {"name": "block_picking", "seed": seed}}
    )
    assert resp.status_code == 422, resp.text
    assert "seed" in resp.json()["error"]


async def test_a_seed_written_with_a_point_zero_is_that_integer(gw: Gateway) -> None:
    await submit(gw, scene={"name": "block_picking", "seed": 2.0})
    assert gw.sim.setups[-1].scene.seed == 2


@pytest.mark.parametrize(
    "raw",
    [b"{not json", b'{"instruction": "pick"', b"", b"\xff\xfe{}", b'{"instruction": "pick"} trailing'],
    ids=["garbage", "unclosed", "empty", "not utf-8", "trailing"],
)
async def test_body_not_json_is_400(gw: Gateway, raw: bytes) -> None:
    resp = await gw.client.post("/tasks", content=raw, headers={"content-type": "application/json"})
    assert resp.status_code == 400, resp.text
    assert "not JSON" in resp.json()["error"]


async def test_deeply_nested_json_is_4xx(gw: Gateway) -> None:
    transport = httpx.ASGITransport(app=create_app(gw.state), raise_app_exceptions=False)  # see a 500 as a client
    async with httpx.AsyncClient(transport=transport, base_url="http://gateway") as client:
        resp = await client.post("/tasks", content=b"[" * 50_000, headers={"content-type": "application/json"})
    assert 400 <= resp.status_code < 500, resp.text
    assert "nested" in resp.json()["error"]


async def test_body_over_64_kib_is_413(gw: Gateway) -> None:
    big = json.dumps({"instruction": "pick", "robot": "x" * (64 * 1024)}).encode()
    resp = await gw.client.post("/tasks", content=big, headers={"content-type": "application/json"})
    assert resp.status_code == 413
    assert "64" in resp.json()["error"] or "65536" in resp.json()["error"]


async def test_chunked_body_over_64_kib_is_413(gw: Gateway) -> None:
    async def chunks() -> AsyncIterator[bytes]:
        yield b'{"instruction": "'
        for _ in range(80):
            yield b"x" * 1024
        yield b'"}'

    resp = await gw.client.post("/tasks", content=chunks(), headers={"content-type": "application/json"})
    assert resp.status_code == 413
    assert "bytes" in resp.json()["error"]


@pytest.mark.parametrize("ctype", ["text/plain", "application/x-www-form-urlencoded", "multipart/form-data; b=x"])
async def test_wrong_content_type_is_415(gw: Gateway, ctype: str) -> None:
    resp = await gw.client.post("/tasks", content=b'{"instruction": "pick"}', headers={"content-type": ctype})
    assert resp.status_code == 415
    assert "application/json" in resp.json()["error"]


async def test_json_content_type_with_charset_is_accepted(gw: Gateway) -> None:
    resp = await gw.client.post(
        "/tasks", content=b'{"instruction": "pick"}', headers={"content-type": "application/json; charset=utf-8"}
    )
    assert resp.status_code == 202


@pytest.fixture
def short_robot_wait(gw: Gateway) -> None:
    """The gateway waits ROBOT_INFO_WAIT_S (3 s) for a first announcement; 0.2 s here."""
    gw.state.robot_wait_s = 0.2


async def test_no_robot_announced_is_a_readable_4xx(gw: Gateway, probe: Probe, short_robot_wait: None) -> None:
    gw.state.robots.clear()
    resp = await gw.client.post("/tasks", json={"instruction": "pick"})
    assert 400 <= resp.status_code < 500
    error = resp.json()["error"]
    assert "no robot is connected" in error
    assert not probe.of(TaskRequest)


async def test_a_robot_announcing_itself_during_the_wait_is_used(gw: Gateway, short_robot_wait: None) -> None:
    info = gw.state.robots.pop(ROBOT)

    async def announce() -> None:
        await asyncio.sleep(0.05)
        gw.state.announce(info)

    announcer = asyncio.create_task(announce())
    resp = await gw.client.post("/tasks", json={"instruction": "pick"})
    await announcer
    assert resp.status_code == 202, resp.text


async def test_a_scene_for_a_robot_with_no_simulator_is_refused(gw: Gateway, short_robot_wait: None) -> None:
    gw.state.sims.clear()
    resp = await gw.client.post("/tasks", json={"instruction": "pick", "scene": {"name": "block_picking"}})
    assert resp.status_code == 422 and "not simulated" in resp.json()["error"]
    assert (await gw.client.post("/tasks", json={"instruction": "pick"})).status_code == 202  # a real robot's task


async def test_a_simulator_not_answering_the_setup_is_503(gw: Gateway, probe: Probe) -> None:
    await gw.sim.bus.close()
    resp = await gw.client.post("/tasks", json={"instruction": "pick", "scene": {"name": "block_picking"}})
    assert resp.status_code == 503 and "did not answer" in resp.json()["error"], resp.text
    assert not probe.of(TaskRequest) and gw.state.book.all() == []


async def test_unknown_task_is_404(gw: Gateway) -> None:
    for path in ("/tasks/nope", "/tasks/nope/events"):
        resp = await gw.client.get(path)
        assert resp.status_code == 404
        assert "nope" in resp.json()["error"]


# ---------------------------------------------------------------- the task record
def _wire_book(bus: MemoryBus, state: GatewayState) -> None:
    """What GatewayService.start subscribes, without uvicorn."""

    async def on_event(env: Envelope) -> None:
        await state.book.on_event(env.decode(TaskEvent))

    async def on_program(env: Envelope) -> None:
        await state.book.on_program(env.decode(ProgramMessage))

    async def on_result(env: Envelope) -> None:
        await state.book.on_result(env.decode(TaskResult))

    async def on_label(env: Envelope) -> None:
        await state.book.on_label(env.decode(AnomalyLabel))

    async def on_verdict(env: Envelope) -> None:
        await state.book.on_verdict(env.decode(Verdict))

    bus.subscribe(keys.task_event(keys.ANY_TASK), on_event)
    bus.subscribe(keys.task_program(keys.ANY_TASK), on_program)
    bus.subscribe(keys.task_result(keys.ANY_TASK), on_result)
    bus.subscribe(keys.sim_anomaly(keys.ANY), on_label)
    bus.subscribe(keys.sim_verdict(keys.ANY), on_verdict)


GRASP_FAILED = {
    "detector": "skill_failure",
    "name": "grasp",
    "objects": ["red_block"],
    "node": "n3",
    "tier": 2,
    "resolved": True,
    "detected_sim_s": 2.5,
    "detected_at": 100.5,
}


def _result(task_id: str, outcome: str = "completed", reason: str = "") -> TaskResult:
    return TaskResult(
        task_id=task_id,
        robot=ROBOT,
        instruction="pick up the red block",
        outcome=outcome,  # type: ignore[arg-type]
        reason=reason,
        program=PROGRAM,
        vlm_calls=1,
        timings={"planning_s": 0.5, "execution_s": 2.0, "total_s": 2.6},
        detections=[GRASP_FAILED],
    )


async def _lifecycle(pub: MemoryBus, task_id: str, final: str = "completed", reason: str = "") -> None:
    """What the executor and the planner publish for one task."""

    async def ev(kind: str, status: str | None = None, message: str = "", **data: Any) -> None:
        await pub.publish(
            keys.task_event(task_id),
            TaskEvent(task_id=task_id, kind=kind, status=status, message=message, data=data),  # type: ignore[arg-type]
        )

    await ev("status", "planning", "asking the cortex for a program")
    program = parse_het(PROGRAM, SKILLS, OBJECTS)
    await pub.publish(
        keys.task_program(task_id),
        ProgramMessage(task_id=task_id, ok=True, text=PROGRAM, program=program, vlm_calls=1, generation_s=0.4),
    )
    await ev("program", message="2 steps", text=PROGRAM, lines_of_code=3, vlm_calls=1)
    await ev("status", "running", "running the program")
    await ev("node", message="0:locate('red_block') succeeded")
    await pub.publish(keys.task_result(task_id), _result(task_id, final, reason))
    await ev("info", None, f"the brain's run {final}: {reason}", outcome=final)


async def test_lifecycle_from_bus_events(gw: Gateway, hub: MemoryHub) -> None:
    _wire_book(gw.state.bus, gw.state)  # type: ignore[arg-type]
    task_id = await submit(gw)
    pub = MemoryBus(hub, "executor")
    await _lifecycle(pub, task_id)
    await eventually(lambda: gw.state.book.get(task_id).result is not None, what="the result in the book")  # type: ignore[union-attr]
    await eventually(lambda: gw.state.book.get(task_id).status == "succeeded", what="succeeded")  # type: ignore[union-attr]

    rec = (await gw.client.get(f"/tasks/{task_id}")).json()
    assert rec["status"] == "succeeded"
    assert rec["vlm_calls"] == 1
    assert rec["program"] == PROGRAM and rec["lines_of_code"] == 3
    outcome = {"outcome": "completed", "reason": ""}
    assert rec["result"] == {"status": "succeeded", "reason": "", "outcome": outcome, "verdict": None}
    assert rec["outcome"] == outcome and rec["verdict"] is None  # no scene: no referee, the outcome decides
    assert rec["anomalies"] == [GRASP_FAILED] and rec["injected"] == []
    for k in ("submitted_at", "queued_at", "planning_at", "running_at", "succeeded_at", "generation_s", "planning_s"):
        assert k in rec["timings"], k
    assert rec["timings"]["execution_s"] == 2.0 and rec["timings"]["generation_s"] == 0.4
    assert [e["status"] for e in rec["events"] if e["kind"] == "status"] == [
        "queued",
        "planning",
        "running",
        "succeeded",
    ]
    await pub.close()


async def test_failed_task_keeps_its_reason(gw: Gateway, hub: MemoryHub) -> None:
    _wire_book(gw.state.bus, gw.state)  # type: ignore[arg-type]
    task_id = await submit(gw)
    pub = MemoryBus(hub, "executor")
    await _lifecycle(pub, task_id, final="failed", reason="red_block is not held after lift")
    await eventually(lambda: gw.state.book.get(task_id).status == "failed", what="failed")  # type: ignore[union-attr]
    rec = (await gw.client.get(f"/tasks/{task_id}")).json()
    assert rec["reason"] == "red_block is not held after lift"
    assert rec["result"]["status"] == "failed" and rec["outcome"]["outcome"] == "failed"
    await pub.close()


async def test_status_never_goes_backwards(gw: Gateway) -> None:
    task_id = await submit(gw)
    book = gw.state.book

    async def status(s: str) -> None:
        await book.on_event(TaskEvent(task_id=task_id, kind="status", status=s))  # type: ignore[arg-type]

    await status("planning")
    await status("queued")  # the gateway's own queued event, overtaken by the executor's
    assert book.get(task_id).status == "planning"  # type: ignore[union-attr]
    await status("running")
    await status("planning")
    assert book.get(task_id).status == "running"  # type: ignore[union-attr]
    await status("succeeded")
    await status("running")
    await status("failed")
    rec = book.get(task_id)
    assert rec is not None and rec.status == "succeeded"
    assert len(rec.events) == 7  # every event is kept, even those that do not change the status


async def test_events_of_unknown_tasks_are_ignored(gw: Gateway) -> None:
    await gw.state.book.on_event(TaskEvent(task_id="other", kind="status", status="running"))
    await gw.state.book.on_program(ProgramMessage(task_id="other", ok=False, error="x"))
    await gw.state.book.on_result(_result("other"))
    assert gw.state.book.get("other") is None


async def test_result_alone_makes_the_status_terminal(gw: Gateway) -> None:
    task_id = await submit(gw)
    await gw.state.book.on_event(TaskEvent(task_id=task_id, kind="status", status="running"))
    await gw.state.book.on_result(_result(task_id, "completed"))
    rec = gw.state.book.get(task_id)
    assert rec is not None and rec.status == "succeeded" and "succeeded_at" in rec.timings
    async with asyncio.timeout(2):  # the stream ends on the result, without the late status event
        events = parse_sse((await gw.client.get(f"/tasks/{task_id}/events")).text)
    assert events[-1]["event"] == "result"


# ---------------------------------------------------------------- SSE
def parse_sse(text: str) -> list[dict[str, Any]]:
    out = []
    for block in text.replace("\r\n", "\n").split("\n\n"):
        fields: dict[str, Any] = {}
        for line in block.split("\n"):
            if not line or line.startswith(":"):
                continue
            name, _, value = line.partition(":")
            value = value.removeprefix(" ")
            fields[name] = fields[name] + "\n" + value if name in fields else value
        if "data" in fields:
            fields["data"] = json.loads(fields["data"])
            out.append(fields)
    return out


async def test_sse_streams_the_events_then_the_result(gw: Gateway, hub: MemoryHub) -> None:
    _wire_book(gw.state.bus, gw.state)  # type: ignore[arg-type]
    task_id = await submit(gw)
    pub = MemoryBus(hub, "executor")

    async def later() -> None:
        await asyncio.sleep(0.05)  # the stream is open and waiting by now
        await _lifecycle(pub, task_id)

    feeder = asyncio.create_task(later())
    async with asyncio.timeout(5):
        resp = await gw.client.get(f"/tasks/{task_id}/events")
    await feeder
    assert resp.status_code == 200
    assert resp.headers["content-type"].startswith("text/event-stream")
    events = parse_sse(resp.text)
    names = [e.get("event") for e in events]
    assert names[-1] == "result", names
    assert events[-1]["data"]["status"] == "succeeded"
    statuses = [e["data"]["status"] for e in events[:-1] if e.get("event") == "status"]
    assert statuses == ["queued", "planning", "running", "succeeded"]
    assert "program" in names and "node" in names
    assert names.index("program") < names.index("node")
    ids = [int(e["id"]) for e in events]
    assert ids == sorted(ids) and len(set(ids)) == len(ids)
    await pub.close()


async def test_sse_of_a_finished_task_replays_and_ends(gw: Gateway, hub: MemoryHub) -> None:
    task_id = await submit(gw)
    for s in ("planning", "running", "failed"):
        await gw.state.book.on_event(TaskEvent(task_id=task_id, kind="status", status=s, message="m"))  # type: ignore[arg-type]
    await gw.state.book.on_result(_result(task_id, "failed", "m"))
    async with asyncio.timeout(5):
        resp = await gw.client.get(f"/tasks/{task_id}/events")
    events = parse_sse(resp.text)
    assert [e["event"] for e in events] == ["status", "status", "status", "status", "result"]
    outcome = {"outcome": "failed", "reason": "m"}
    assert events[-1]["data"] == {"status": "failed", "reason": "m", "outcome": outcome, "verdict": None}


# ---------------------------------------------------------------- health
async def test_health_from_liveliness(gw: Gateway, hub: MemoryHub) -> None:
    planner = MemoryBus(hub, "planner", "p1")
    planner.declare_token(keys.service_token("planner", "p1"))
    hub.tokens[keys.service_token("executor", "e1")] = 1
    hub.tokens[keys.service_token("memory", "m1")] = 0  # a token that was undeclared
    hub.tokens["fb/svc/recorder"] = 1  # not a service token key: must not count or crash
    resp = await gw.client.get("/health")
    assert resp.status_code == 200
    services = resp.json()["services"]
    assert set(services) == set(SERVICES) and len(SERVICES) == 8
    assert {k for k, v in services.items() if v == "up"} == {"planner", "executor"}
    assert {v for v in services.values()} == {"up", "down"}
    await planner.close()
    services = (await gw.client.get("/health")).json()["services"]
    assert services["planner"] == "restarting"  # it was up and is gone (tests/services/test_health.py)


async def test_injections_go_to_the_simulator_never_to_the_brain(gw: Gateway, probe: Probe) -> None:
    body = {
        "instruction": "pick up the red block",
        "scene": {"name": "block_picking", "seed": 2},
        "inject": [{"type": "gripper_slip", "on": "lifted", "params": {"drop_height": 0.1}}],
    }
    resp = await gw.client.post("/tasks", json=body)
    assert resp.status_code == 202, resp.text
    await eventually(lambda: probe.of(TaskRequest), what="the request on the bus")
    [setup] = gw.sim.setups
    assert [(i.type, i.on, i.at_s, i.params) for i in setup.inject] == [
        ("gripper_slip", "lifted", None, {"drop_height": 0.1})
    ]
    assert all("inject" not in env.payload.decode() for env in probe.samples if not keys.is_sim_key(env.key))
    rec = (await gw.client.get(f"/tasks/{resp.json()['id']}")).json()
    assert rec["inject"][0]["type"] == "gripper_slip"  # the record keeps what was asked


# ---------------------------------------------------------------- a referee's verdict, injections paired
async def _simulated(gw: Gateway) -> str:
    _wire_book(gw.state.bus, gw.state)  # type: ignore[arg-type]
    return await submit(gw, scene={"name": "block_picking", "seed": 1})


def _label(task_id: str, kind: str, objects: list[str], at: float = 2.0, applied: bool = True) -> AnomalyLabel:
    cls = "predictable" if kind == "sensor_noise" else "recoverable"
    return AnomalyLabel(
        robot=ROBOT, task_id=task_id, type=kind, cls=cls, sim_time=at, objects=objects, applied=applied, wall_time=100.0
    )  # type: ignore[arg-type]


async def test_a_simulated_task_is_decided_by_the_referees_verdict(gw: Gateway, hub: MemoryHub) -> None:
    task_id = await _simulated(gw)
    pub, sim = MemoryBus(hub, "executor"), simulator(hub)
    await _lifecycle(pub, task_id)  # the brain's run completed ...
    await asyncio.sleep(0.02)
    rec = gw.state.book.get(task_id)
    assert rec is not None and rec.result is None and rec.status == "running"  # ... the referee has not spoken
    verdict = Verdict(robot=ROBOT, task_id=task_id, success=False, reason="red_block is 0.01 m above the table")
    await sim.publish(keys.sim_verdict(ROBOT), verdict)
    await eventually(lambda: rec.result is not None, what="the record complete")
    assert rec.status == "failed" and rec.reason == "red_block is 0.01 m above the table"
    assert rec.outcome == {"outcome": "completed", "reason": ""} and rec.verdict is not None
    assert rec.verdict["success"] is False and rec.events[-1]["status"] == "failed"
    await pub.close()
    await sim.close()


async def test_the_world_succeeding_decides_even_when_the_brain_gave_up(gw: Gateway, hub: MemoryHub) -> None:
    task_id = await _simulated(gw)
    sim = simulator(hub)
    await sim.publish(keys.sim_verdict(ROBOT), Verdict(robot=ROBOT, task_id=task_id, success=True, reason="lifted"))
    await gw.state.book.on_result(_result(task_id, "failed", "stack check failed"))
    rec = gw.state.book.get(task_id)
    await eventually(lambda: rec is not None and rec.result is not None, what="the record complete")
    assert (
        rec is not None
        and rec.status == "succeeded"
        and rec.outcome == {"outcome": "failed", "reason": "stack check failed"}
    )
    await sim.close()


async def test_no_verdict_in_time_fails_the_task_with_that_reason(gw: Gateway) -> None:
    gw.state.book.verdict_wait_s = 0.05
    task_id = await _simulated(gw)
    await gw.state.book.on_result(_result(task_id))
    rec = gw.state.book.get(task_id)
    await eventually(lambda: rec is not None and rec.result is not None, what="the record complete")
    assert rec is not None and rec.status == "failed" and "no verdict from the referee within 0.05 s" in rec.reason


async def test_each_injection_is_paired_with_the_detection_about_it(gw: Gateway, hub: MemoryHub) -> None:
    task_id = await _simulated(gw)
    sim = simulator(hub)
    for label in (
        _label(task_id, "gripper_slip", ["red_block"], at=2.0),  # the grasp failure at 2.5 s is about it
        _label(task_id, "object_displacement", ["blue_block"], at=1.0),  # nothing detected about blue_block
        _label(task_id, "partial_drop", [], at=0.5, applied=False),  # nothing was held: it did nothing
    ):
        await sim.publish(keys.sim_anomaly(ROBOT), label)
    await gw.state.book.on_result(_result(task_id))
    await sim.publish(keys.sim_verdict(ROBOT), Verdict(robot=ROBOT, task_id=task_id, success=True))
    rec = gw.state.book.get(task_id)
    await eventually(lambda: rec is not None and rec.result is not None, what="the record complete")
    assert rec is not None
    drop, moved, slip = rec.injected
    assert (drop["type"], drop["status"]) == ("partial_drop", "not_applied")
    assert (moved["type"], moved["status"]) == ("object_displacement", "undetected")  # even though it succeeded
    assert (slip["type"], slip["status"], slip["tier"], slip["detector"]) == (
        "gripper_slip",
        "detected",
        2,
        "skill_failure",
    )
    assert slip["latency_sim_s"] == pytest.approx(0.5) and slip["latency_s"] == pytest.approx(0.5)
    await sim.close()
