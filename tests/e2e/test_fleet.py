"""A fleet of two robots through the whole cluster (each its robot-sim, perception and executor; one gateway, planner
and hippocampus): tasks with no robot allocated to idle robots, a program learned on one robot reused on the other
with no VLM call, and a robot lost while it runs a task: that task fails naming it, the task queued for it runs on
the other once that one can take it, and the robot takes tasks again once it is back."""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any

import httpx
import pytest

from services.cluster import Cluster
from tests.waits import until

pytestmark = pytest.mark.e2e

FIRST, SECOND = "ur5e-1", "ur5e-2"
PICK = {"instruction": "pick up the red block", "scene": {"name": "block_picking", "seed": 1}}
STACK = {"instruction": "put the red_block on the blue_block", "scene": {"name": "block_stacking", "seed": 1}}


@pytest.fixture(scope="module")
def cluster(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Cluster]:
    running = Cluster(tmp_path_factory.mktemp("fleet"), robots=(SECOND,)).start()
    try:
        running.wait_healthy(timeout_s=180)
        connected = lambda: {r["id"] for r in robots(running) if r["connected"]} == {FIRST, SECOND}  # noqa: E731
        until("both robots connected", connected, log=running.log)
        yield running
    finally:
        running.stop()


def robots(cluster: Cluster) -> list[dict[str, Any]]:
    return list(httpx.get(f"{cluster.url}/robots", timeout=10).json())


def post(cluster: Cluster, body: dict[str, Any]) -> str:
    resp = httpx.post(f"{cluster.url}/tasks", json=body, timeout=10)
    assert resp.status_code == 202, resp.text
    return str(resp.json()["id"])


def record(cluster: Cluster, task_id: str) -> dict[str, Any]:
    return dict(httpx.get(f"{cluster.url}/tasks/{task_id}", timeout=10).json())


def test_tasks_are_allocated_and_a_program_learned_on_one_robot_serves_the_other(cluster: Cluster) -> None:
    pick, stack = post(cluster, PICK), post(cluster, STACK)  # both idle: the lower id, then the other
    done = {t: cluster.wait_task(t, timeout_s=240) for t in (pick, stack)}
    assert done[pick]["robot"] == FIRST and done[stack]["robot"] == SECOND, [r["allocation"] for r in done.values()]
    for rec in done.values():
        assert rec["status"] == "succeeded", rec["result"]
        assert rec["allocation"]["by"] == "allocation" and "idle" in rec["allocation"]["reason"]
        assert rec["verdict"]["success"] is True  # the referee of that robot's own simulator judged it
    assert done[pick]["vlm_calls"] == 1

    # One hippocampus: the pick learned on the first robot costs the second no call.
    again = cluster.wait_task(post(cluster, {**PICK, "scene": {"name": "block_picking", "seed": 2}, "robot": SECOND}))
    assert again["status"] == "succeeded" and again["robot"] == SECOND, again["result"]
    assert again["vlm_calls"] == 0 and again["plan_source"]["kind"] == "memory"
    assert again["plan_source"]["source_task"] == pick


def test_a_lost_robots_task_fails_naming_it_and_its_queue_runs_elsewhere(cluster: Cluster) -> None:
    # The first robot is e-stopped: the allocation leaves it out, so both tasks go to the second.
    httpx.post(f"{cluster.url}/robots/{FIRST}/estop", json={"reason": "test: out of the allocation"}, timeout=10)
    running, queued = post(cluster, STACK), post(cluster, PICK)
    assert record(cluster, running)["robot"] == SECOND and record(cluster, queued)["robot"] == SECOND
    bids = {b["robot"]: b for b in record(cluster, running)["allocation"]["bids"]}
    assert bids[FIRST]["estopped"] and bids[FIRST]["cost_s"] > bids[SECOND]["cost_s"]
    until("the task running", lambda: record(cluster, running)["status"] == "running")
    assert record(cluster, queued)["status"] == "queued"

    cluster.supervisor().stopProcess(f"robot-sim-{SECOND}")  # the robot goes, and stays gone
    lost = cluster.wait_task(running, timeout_s=60)
    assert lost["status"] == "failed" and f"which drives {SECOND}" in lost["reason"], lost["reason"]
    view = {r["id"]: r for r in robots(cluster)}
    assert view[SECOND]["status"] == "lost" and view[SECOND]["queue"] == []
    waiting = record(cluster, queued)  # allocated again, to the first, where it waits for the e-stop's release
    assert waiting["robot"] == FIRST and waiting["status"] == "queued", waiting["allocation"]
    assert f"{SECOND} was lost" in waiting["allocation"]["reason"]
    assert waiting["allocation"]["history"][0]["robot"] == SECOND

    httpx.post(f"{cluster.url}/robots/{FIRST}/release", timeout=10)  # released: it runs the lost robot's task
    moved = cluster.wait_task(queued, timeout_s=240)
    assert moved["robot"] == FIRST and moved["status"] == "succeeded", (moved["allocation"], moved["result"])

    cluster.supervisor().startProcess(f"robot-sim-{SECOND}")  # back: it takes tasks again
    until("the robot back", lambda: {r["id"]: r for r in robots(cluster)}[SECOND]["status"] == "idle")
    back = cluster.wait_task(post(cluster, {**PICK, "robot": SECOND}), timeout_s=240)
    assert back["status"] == "succeeded" and back["robot"] == SECOND, back["result"]
