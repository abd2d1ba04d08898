"""The lessons over HTTP and the bus: the gateway's /memory/lessons routes in front of the memory service, on an
in-memory bus (the same over a real router and real HTTP: test_lessons_cluster.py)."""

from __future__ import annotations

import json
from collections.abc import AsyncIterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import httpx
import pytest

from services.gateway.app import create_app
from services.gateway.deps import GatewayState
from services.memory.__main__ import MemoryService
from shared.bus import MemoryBus, MemoryHub, Role, keys
from shared.errors import RemoteError
from shared.messages import ContextRequest, LessonDecision, LessonQuery, MemoryContext, TaskResult
from shared.settings import Settings
from tests.services.util import ROBOT, Probe, eventually


@dataclass
class Stack:
    client: httpx.AsyncClient
    memory: MemoryService


def failed_result(task_id: str) -> TaskResult:
    slip = {"detector": "postcondition", "name": "lift", "objects": ["red_block"], "tier": 2, "resolved": False}
    return TaskResult(
        task_id=task_id,
        robot=ROBOT,
        instruction="pick up the red block",
        outcome="failed",
        reason="red_block is no longer held (no local recovery, and no replans left)",
        detections=[{**slip, "reason": "red_block is no longer held"}],
    )


async def client_for(bus: MemoryBus, timeout_s: float) -> httpx.AsyncClient:
    state = GatewayState(bus=bus, settings=Settings(robot_id=ROBOT, query_timeout_s=timeout_s))
    return httpx.AsyncClient(transport=httpx.ASGITransport(app=create_app(state)), base_url="http://gateway")


@pytest.fixture
async def stack(hub: MemoryHub, tmp_path: Path) -> AsyncIterator[Stack]:
    memory = MemoryService(MemoryBus(hub, "memory"), Settings(robot_id=ROBOT, data_dir=tmp_path))
    await memory.start()
    bus = MemoryBus(hub, "gateway", role=Role.OBSERVER)
    async with await client_for(bus, 1.0) as client:
        yield Stack(client, memory)
    await bus.close()
    await memory.stop()
    await memory.bus.close()


async def listed(stack: Stack, **params: str) -> list[dict[str, Any]]:
    resp = await stack.client.get("/memory/lessons", params=params)
    assert resp.status_code == 200, resp.text
    return resp.json()  # type: ignore[no-any-return]


async def test_a_failed_result_on_the_bus_becomes_a_proposed_lesson_a_person_approves(
    stack: Stack, probe: Probe
) -> None:
    await probe.bus.publish(keys.task_result("t1"), failed_result("t1"))
    await probe.bus.publish(keys.task_result("t2"), failed_result("t2"))
    await eventually(lambda: stack.memory.lessons.count() and stack.memory.memory.count() == 2, what="a lesson")
    await eventually(lambda: len(stack.memory.lessons.find()[0].evidence) == 2, what="the second task as evidence")
    [lesson] = await listed(stack)
    assert lesson["status"] == "proposed" and lesson["evidence"] == ["t1", "t2"] and lesson["kind"] == "failure"
    assert "red_block is no longer held" in lesson["text"]
    assert await listed(stack, status="approved") == []

    ctx = await probe.bus.query(keys.memory_context(), ContextRequest(instruction="x", robot=ROBOT), MemoryContext, 1)
    assert ctx.lessons == []  # proposed: not in a prompt

    resp = await stack.client.post(
        f"/memory/lessons/{lesson['id']}/approve", json={"approver": "Ana", "note": "it slips on the lift"}
    )
    assert resp.status_code == 200, resp.text
    approved = resp.json()
    assert approved["status"] == "approved" and approved["decided_by"] == "Ana" and approved["decided_at"] > 0
    assert approved["note"] == "it slips on the lift"
    assert [x["id"] for x in await listed(stack, status="approved")] == [lesson["id"]]

    ctx = await probe.bus.query(keys.memory_context(), ContextRequest(instruction="x", robot=ROBOT), MemoryContext, 1)
    [in_prompt] = ctx.lessons
    assert (in_prompt.id, in_prompt.decided_by, in_prompt.status) == (lesson["id"], "Ana", "approved")


async def test_a_person_adds_lessons_proposed_or_approved_at_once(stack: Stack) -> None:
    resp = await stack.client.post("/memory/lessons", json={"text": "Grasp mugs by the handle.", "author": "ana"})
    assert resp.status_code == 201, resp.text
    assert resp.json()["status"] == "proposed" and resp.json()["proposed_by"] == "ana"
    resp = await stack.client.post(
        "/memory/lessons",
        json={"text": "Lift cups slowly.", "author": "ana", "approver": "bo", "robot": ROBOT, "evidence": ["t1"]},
    )
    assert resp.status_code == 201, resp.text
    body = resp.json()
    assert (body["status"], body["decided_by"], body["robot"], body["evidence"]) == ("approved", "bo", ROBOT, ["t1"])
    assert [x["text"] for x in await listed(stack)] == ["Lift cups slowly.", "Grasp mugs by the handle."]


async def test_retire_and_reject(stack: Stack) -> None:
    lesson = (await stack.client.post("/memory/lessons", json={"text": "a", "author": "ana", "approver": "bo"})).json()
    resp = await stack.client.post(f"/memory/lessons/{lesson['id']}/retire", json={"approver": "bo", "note": "old"})
    assert resp.status_code == 200 and resp.json()["status"] == "retired"
    other = (await stack.client.post("/memory/lessons", json={"text": "b", "author": "ana"})).json()
    resp = await stack.client.post(f"/memory/lessons/{other['id']}/reject", json={"approver": "bo"})
    assert resp.status_code == 200 and resp.json()["status"] == "rejected"
    assert [x["id"] for x in await listed(stack, status="retired")] == [lesson["id"]]


BAD = {
    "no body": ("/memory/lessons/{id}/approve", None, ["body"]),
    "no approver": ("/memory/lessons/{id}/approve", {"note": "fine"}, ["approver", "required"]),
    "empty approver": ("/memory/lessons/{id}/reject", {"approver": ""}, ["approver", "empty"]),
    "blank approver": ("/memory/lessons/{id}/retire", {"approver": "  "}, ["approver", "empty"]),
    "approver not a string": ("/memory/lessons/{id}/approve", {"approver": 3}, ["approver"]),
    "unknown field": ("/memory/lessons/{id}/approve", {"approver": "a", "by": "b"}, ["by"]),
    "id not a number": ("/memory/lessons/first/approve", {"approver": "a"}, ["lesson_id"]),
    "lesson without text": ("/memory/lessons", {"author": "ana"}, ["text", "required"]),
    "lesson with blank text": ("/memory/lessons", {"text": " ", "author": "ana"}, ["text", "empty"]),
    "lesson without author": ("/memory/lessons", {"text": "x"}, ["author", "required"]),
    "lesson with blank approver": ("/memory/lessons", {"text": "x", "author": "a", "approver": ""}, ["approver"]),
}


@pytest.mark.parametrize(("path", "body", "words"), BAD.values(), ids=BAD.keys())
async def test_bad_requests_are_422_with_a_reason(
    stack: Stack, path: str, body: dict[str, Any] | None, words: list[str]
) -> None:
    lesson = (await stack.client.post("/memory/lessons", json={"text": "a", "author": "ana"})).json()
    resp = await stack.client.post(path.format(id=lesson["id"]), json=body)
    assert resp.status_code == 422, resp.text
    assert all(w in resp.json()["error"] for w in words), resp.json()
    assert (await listed(stack))[0]["status"] == "proposed"


async def test_an_unknown_status_filter_is_422(stack: Stack) -> None:
    resp = await stack.client.get("/memory/lessons", params={"status": "pending"})
    assert resp.status_code == 422 and "status" in resp.json()["error"]


async def test_an_unknown_lesson_is_404(stack: Stack) -> None:
    resp = await stack.client.post("/memory/lessons/42/approve", json={"approver": "ana"})
    assert resp.status_code == 404 and resp.json() == {"error": "no lesson 42"}


async def test_a_decision_its_status_does_not_allow_is_409(stack: Stack) -> None:
    lesson = (await stack.client.post("/memory/lessons", json={"text": "a", "author": "ana"})).json()
    resp = await stack.client.post(f"/memory/lessons/{lesson['id']}/retire", json={"approver": "bo"})
    assert resp.status_code == 409
    why = "it cannot be retired (retire takes a lesson that is approved)"
    assert resp.json()["error"] == f"lesson {lesson['id']} is proposed: {why}"
    await stack.client.post(f"/memory/lessons/{lesson['id']}/approve", json={"approver": "bo"})
    resp = await stack.client.post(f"/memory/lessons/{lesson['id']}/approve", json={"approver": "bo"})
    assert resp.status_code == 409 and "is approved" in resp.json()["error"]


async def test_no_memory_service_is_503(hub: MemoryHub) -> None:
    bus = MemoryBus(hub, "gateway", role=Role.OBSERVER)
    try:
        async with await client_for(bus, 0.2) as client:
            resp = await client.get("/memory/lessons")
            assert resp.status_code == 503 and "memory service" in resp.json()["error"]
            resp = await client.post("/memory/lessons/1/approve", json={"approver": "ana"})
            assert resp.status_code == 503
    finally:
        await bus.close()


async def test_a_bad_request_on_the_bus_is_answered_and_the_service_goes_on(stack: Stack, probe: Probe) -> None:
    with pytest.raises(RemoteError) as refused:  # a LessonQuery where a LessonDecision is expected
        await probe.bus.query(keys.memory_lessons_decide(), LessonQuery(), LessonQuery, 1)
    assert refused.value.code == "bad_request" and "fb.LessonDecision" in refused.value.message
    with pytest.raises(RemoteError) as unknown:
        await probe.bus.query(
            keys.memory_lessons_decide(), LessonDecision(lesson_id=7, action="approve", approver="a"), LessonQuery, 1
        )
    assert (unknown.value.code, unknown.value.message) == ("LessonNotFound", "no lesson 7")
    assert await listed(stack) == []


async def test_the_openapi_document_shows_the_bodies(stack: Stack) -> None:
    doc = (await stack.client.get("/openapi.json")).json()
    schemas = doc["components"]["schemas"]
    assert {"approver", "note"} <= set(schemas["LessonVerdict"]["properties"])
    assert schemas["LessonVerdict"]["required"] == ["approver"]
    assert set(schemas["LessonCreate"]["required"]) == {"text", "author"}
    for action in ("approve", "reject", "retire"):
        assert f"/memory/lessons/{{lesson_id}}/{action}" in doc["paths"]


async def test_the_skill_pool_over_http(stack: Stack, probe: Probe) -> None:
    """GET /memory/skills: the templates and, once one is promoted, its skill with every statistic."""
    program = 'def main():\n    locate(object="red_block")\n    pick(object="red_block")\n'
    base = {"robot": ROBOT, "instruction": "pick up the red block", "outcome": "completed", "attempts": 1}
    first = TaskResult(task_id="p0", first_program=program, objects=["red_block", "blue_block"], **base)
    await probe.bus.publish(keys.task_result("p0"), first)
    await eventually(lambda: stack.memory.memory.templates.all(), what="a template")
    resp = await stack.client.get("/memory/skills")
    assert resp.status_code == 200, resp.text
    assert resp.json()["skills"] == [] and [t["shape"] for t in resp.json()["templates"]] == ["pick(object)"]
    tid = resp.json()["templates"][0]["template"]
    for i in range(1, 6):
        used = first.model_copy(update={"task_id": f"p{i}", "plan_source": {"kind": "memory", "template": tid}})
        await probe.bus.publish(keys.task_result(f"p{i}"), used)
    await eventually(lambda: stack.memory.memory.pool.all(), what="a promotion")
    [skill] = (await stack.client.get("/memory/skills", params={"templates": "false"})).json()["skills"]
    assert skill["name"] == "learned_pick_v1" and skill["version"] == 1 and skill["status"] == "active"
    assert skill["source_tasks"] == [f"p{i}" for i in range(6)] and skill["params"] == ["object"]
    assert (await stack.client.get("/memory/skills", params={"templates": "false"})).json()["templates"] == []


async def test_the_openapi_document_resolves_every_reference_and_options_names_every_method(stack: Stack) -> None:
    import re

    doc = (await stack.client.get("/openapi.json")).json()
    refs = set(re.findall(r'"\$ref": ?"([^"]+)"', json.dumps(doc)))
    schemas = doc["components"]["schemas"]
    assert refs and all(r.startswith("#/components/schemas/") and r.rsplit("/", 1)[1] in schemas for r in refs)
    assert {"TaskCreate", "SceneSpec", "InjectSpec"} <= set(schemas)
    body = doc["paths"]["/tasks"]["post"]["requestBody"]["content"]["application/json"]["schema"]
    assert body == {"$ref": "#/components/schemas/TaskCreate"}
    operations = {o["operationId"] for ops in doc["paths"].values() for o in ops.values()}
    links = doc["paths"]["/tasks"]["post"]["responses"]["202"]["links"]
    assert set(links) == {"GetTask", "TaskEvents", "CancelTask"} and all(
        v["operationId"] in operations for v in links.values()
    )
    assert all(v["parameters"] == {"task_id": "$response.body#/id"} for v in links.values())
    for path, methods in {
        "/tasks": "GET, OPTIONS, POST",
        "/tasks/x1": "DELETE, GET, OPTIONS",
        "/memory/lessons/1/approve": "OPTIONS, POST",
    }.items():
        resp = await stack.client.options(path)
        assert (resp.status_code, resp.headers["allow"]) == (204, methods), path
    assert (await stack.client.options("/nowhere")).status_code == 404
