"""Lessons through the real thing: a Zenoh router on loopback, the memory service over SQLite and the gateway over
HTTP, each its own process as `make up` starts them. A failed result published on the bus becomes a proposed
lesson; a person approves it over HTTP; the planner's context query then gets it."""

from __future__ import annotations

import asyncio
from pathlib import Path
from typing import Any

import httpx
import pytest

from services.cluster import Cluster
from shared.bus import ZenohBus, keys
from shared.messages import ContextRequest, MemoryContext, TaskResult
from tests.services.util import wait_alive

pytestmark = [pytest.mark.bus, pytest.mark.timeout(120)]

ROBOT = "ur5e-1"


async def published_until_listed(bus: ZenohBus, http: httpx.AsyncClient, result: TaskResult) -> list[dict[str, Any]]:
    """Publish the result until memory lists a lesson from it: the first sample may go out before the memory's
    subscription has reached this session through the router. Publishing it again changes nothing."""
    for _ in range(100):
        await bus.publish(keys.task_result(result.task_id), result)
        await asyncio.sleep(0.1)
        lessons: list[dict[str, Any]] = (await http.get("/memory/lessons")).json()
        if lessons:
            return lessons
    raise AssertionError("no lesson proposed from the failed result")


async def test_a_failed_run_becomes_a_lesson_a_person_approves_and_the_planner_gets(tmp_path: Path) -> None:
    cluster = Cluster(tmp_path, processes=("router", "memory", "gateway")).start()
    try:
        bus = await ZenohBus.connect("test", [cluster.endpoint], timeout_s=30, credentials=cluster.credentials)
        try:
            await wait_alive(bus, {"memory", "gateway"}, 60)
            async with httpx.AsyncClient(base_url=cluster.url, timeout=10) as http:
                await check_lessons(bus, http)
        finally:
            await bus.close()
    finally:
        cluster.stop()
    events = cluster.supervisor_log()  # it ran on after the bad requests, until the stop
    assert "stopped: memory (exit status 0)" in events and "exited: memory" not in events, events
    assert (cluster.data_dir / "memory.sqlite3").is_file()


async def check_lessons(bus: ZenohBus, http: httpx.AsyncClient) -> None:
    slip = {"detector": "postcondition", "name": "lift", "objects": ["red_block"], "tier": 2, "resolved": False}
    result = TaskResult(
        task_id="t-slip",
        robot=ROBOT,
        instruction="pick up the red block",
        outcome="failed",
        reason="red_block is no longer held (no local recovery, and no replans left)",
        detections=[{**slip, "reason": "red_block is no longer held"}],
    )
    [lesson] = await published_until_listed(bus, http, result)
    assert lesson["status"] == "proposed" and lesson["evidence"] == ["t-slip"], lesson
    assert "red_block is no longer held" in lesson["text"] and lesson["proposed_by"] == "memory"
    lesson_id = lesson["id"]
    ask = ContextRequest(instruction="pick up the red block", robot=ROBOT)
    assert (await bus.query(keys.memory_context(), ask, MemoryContext, 10)).lessons == []

    # What a person may not do: decide without a name, decide on no lesson, retire what was never approved.
    assert (await http.post(f"/memory/lessons/{lesson_id}/approve", json={})).status_code == 422
    assert (await http.post(f"/memory/lessons/{lesson_id}/approve", json={"approver": " "})).status_code == 422
    missing = await http.post(f"/memory/lessons/{lesson_id + 100}/approve", json={"approver": "ana"})
    assert missing.status_code == 404 and missing.json()["error"] == f"no lesson {lesson_id + 100}"
    early = await http.post(f"/memory/lessons/{lesson_id}/retire", json={"approver": "ana"})
    assert early.status_code == 409 and "is proposed" in early.json()["error"]

    resp = await http.post(f"/memory/lessons/{lesson_id}/approve", json={"approver": "ana", "note": "seen it too"})
    assert resp.status_code == 200, resp.text
    assert resp.json()["status"] == "approved" and resp.json()["decided_by"] == "ana"
    again = await http.post(f"/memory/lessons/{lesson_id}/approve", json={"approver": "ana"})
    assert again.status_code == 409

    ctx = await bus.query(keys.memory_context(), ask, MemoryContext, 10)
    [in_prompt] = ctx.lessons
    assert (in_prompt.id, in_prompt.status, in_prompt.decided_by, in_prompt.note) == (
        lesson_id,
        "approved",
        "ana",
        "seen it too",
    )
    assert in_prompt.decided_at is not None and in_prompt.evidence == ["t-slip"]
    assert [x["id"] for x in (await http.get("/memory/lessons", params={"status": "approved"})).json()] == [lesson_id]
