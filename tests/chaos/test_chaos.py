"""Chaos: kill -9 each process of a running cluster in the middle of a task, one at a time, and check that
supervisord brings it back, that /health calls it `restarting` (never `down`) until it is `up` again, that the task
under the kill keeps its record and ends failed naming what died (or goes on), that the recording the recorder's
kill cut reads, and that the next task succeeds; and that after the router's death every service reconnects by
itself and the next task succeeds. No timing is asserted: every wait polls with a generous deadline."""

from __future__ import annotations

import asyncio
import configparser
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import httpx
import pytest

from services.cluster import CONFIG, SERVICES, Cluster
from shared.bus import Role, ZenohBus, keys
from shared.messages import TaskQuery, TaskRefereed, TaskStanding
from shared.recording import summarize

pytestmark = [pytest.mark.chaos, pytest.mark.timeout(600)]

TASK = {"instruction": "pick up the red block", "scene": {"name": "block_picking", "seed": 1}}
# Long enough to be killed in the middle of: planned, then a dozen skills.
LONG_TASK = {"instruction": "stack the red block on the blue block", "scene": {"name": "block_stacking", "seed": 2}}
KILLS_THE_TASK = ("executor", "robot-sim")  # the task's runner and its robot: without them it cannot go on
# The gateway last: killing it resets what /health remembers (it is the gateway's memory).
KILL_ORDER = tuple(sorted(SERVICES, key=lambda s: s == "gateway"))


@pytest.fixture(scope="module")
def cluster(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Cluster]:
    cluster = Cluster(tmp_path_factory.mktemp("chaos")).start()
    try:
        cluster.wait_healthy(timeout_s=180)
        yield cluster
    finally:
        cluster.stop()


def health_until_back(cluster: Cluster, service: str, old_pid: int, timeout_s: float = 90.0) -> list[str]:
    """The service's /health status, polled from the kill until it is up as a new process; the statuses seen."""
    deadline = time.monotonic() + timeout_s
    seen: list[str] = []
    while time.monotonic() < deadline:
        try:
            health = cluster.health()
        except (httpx.HTTPError, ValueError):  # the gateway itself is restarting
            time.sleep(0.1)
            continue
        status, pid = health["services"][service], health["detail"][service]["pid"]
        seen.append(status)
        if status == "up" and pid not in (None, old_pid):
            return seen
        time.sleep(0.05)
    raise AssertionError(f"{service} not up again within {timeout_s} s; /health said {seen[-5:]}:\n{cluster.log()}")


def _running(cluster: Cluster, timeout_s: float = 120.0) -> str:
    """A task submitted and seen running (planned, its first skill under way): its id."""
    accepted = httpx.post(f"{cluster.url}/tasks", json=LONG_TASK, timeout=10)
    assert accepted.status_code == 202, accepted.text
    task_id: str = accepted.json()["id"]
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        rec = httpx.get(f"{cluster.url}/tasks/{task_id}", timeout=5).json()
        assert rec["status"] not in ("succeeded", "failed", "cancelled"), f"it ended before the kill: {rec}"
        if rec["status"] == "running" and any(e.get("kind") == "node" for e in rec.get("events", [])):
            return task_id
        time.sleep(0.05)
    raise AssertionError(f"task {task_id} not running within {timeout_s} s:\n{cluster.log()}")


def _record(cluster: Cluster, task_id: str, timeout_s: float = 90.0) -> dict[str, Any]:
    """The task's record, read as soon as the gateway answers (it may be the one restarting)."""
    deadline = time.monotonic() + timeout_s
    while True:
        try:
            return httpx.get(f"{cluster.url}/tasks/{task_id}", timeout=5).json()  # type: ignore[no-any-return]
        except httpx.HTTPError:
            assert time.monotonic() < deadline, f"no record of {task_id} within {timeout_s} s"
            time.sleep(0.1)


@pytest.mark.parametrize("service", KILL_ORDER)
def test_a_service_killed_mid_task_is_restarted_and_costs_that_task_at_most(cluster: Cluster, service: str) -> None:
    before = cluster.wait_healthy(timeout_s=120)["detail"][service]
    recordings = set(cluster.recordings())
    task_id = _running(cluster)
    old = cluster.kill(service)
    if service == "gateway":
        new = cluster.wait_up(service, not_pid=old, timeout_s=90)
    else:
        seen = health_until_back(cluster, service, old)
        assert set(seen) <= {"restarting", "up"}, seen  # it was up, so it is never `down` meanwhile
        new = cluster.wait_up(service, not_pid=old, timeout_s=30)
    after = cluster.wait_healthy(timeout_s=120)
    assert new != old
    events = cluster.supervisor_log()
    assert f"exited: {service} (terminated by SIGKILL; not expected)" in events, events
    assert f"spawned: '{service}' with pid {new}" in events, events
    if service == "gateway":  # a new gateway: it has seen every other service once, as they run now
        assert all(d["restarts"] == 0 for d in after["detail"].values()), after
    else:
        assert after["detail"][service]["restarts"] == before["restarts"] + 1, (before, after)
        assert after["detail"][service]["pid"] == new

    # The task under the kill: its record is there; it ended, failed naming what died, or it went on.
    record = _record(cluster, task_id)
    assert record["id"] == task_id and record["instruction"] == LONG_TASK["instruction"], record
    record = cluster.wait_task(task_id, timeout_s=240)
    if service == "gateway":  # it was back before the task ended, or asked how it ended (the next test)
        assert record["status"] == "succeeded", (record["reason"], record["verdict"], record["outcome"])
    else:
        if service in KILLS_THE_TASK:
            assert record["status"] == "failed" and service in record["reason"], record
        elif record["status"] != "succeeded":
            assert service in record["reason"], record
    if service == "recorder":  # the recording cut by the kill reads up to its last flushed chunk
        [cut] = [p for p in recordings if summarize(p)["cut"] is not None] or [None]
        assert cut is not None, [summarize(p) for p in recordings]
        assert summarize(cut)["messages"] > 0
    # The next task succeeds.
    accepted = httpx.post(f"{cluster.url}/tasks", json=TASK, timeout=10)
    assert accepted.status_code == 202, accepted.text
    nxt = cluster.wait_task(accepted.json()["id"], timeout_s=240)
    assert nxt["status"] == "succeeded", (nxt["reason"], nxt.get("verdict"), cluster.log())


async def _until_ended_and_judged(cluster: Cluster, robot: str, task_id: str, timeout_s: float = 240.0) -> None:
    """Ask the executor and the simulator, as the gateway would, until the task has ended and been judged."""
    bus = await ZenohBus.connect(
        "test", [cluster.endpoint], timeout_s=30, role=Role.OBSERVER, credentials=cluster.credentials
    )
    try:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            query = TaskQuery(task_id=task_id)
            standing = await bus.query(keys.executor_tasks(robot), query, TaskStanding, 10)
            refereed = await bus.query(keys.sim_refereed(robot), query, TaskRefereed, 10)
            if standing.standing == "ended" and refereed.verdict is not None:
                return
            await asyncio.sleep(0.2)
        raise AssertionError(f"task {task_id} not ended and judged within {timeout_s} s:\n{cluster.log()}")
    finally:
        await bus.close()


def test_a_gateway_down_when_its_task_ends_learns_the_result_when_it_is_back(cluster: Cluster) -> None:
    cluster.wait_healthy(timeout_s=120)
    task_id = _running(cluster)
    robot = httpx.get(f"{cluster.url}/tasks/{task_id}", timeout=5).json()["robot"]
    cluster.supervisor().stopProcess("gateway")  # down, and not restarted, until the task has ended and been judged
    try:
        asyncio.run(_until_ended_and_judged(cluster, robot, task_id))
    finally:
        cluster.supervisor().startProcess("gateway")
    cluster.wait_up("gateway", timeout_s=90)
    # Its own deadline for the result is minutes away: what it has now, it asked for.
    record = cluster.wait_task(task_id, timeout_s=30)
    assert record["status"] == "succeeded", record
    assert record["outcome"]["outcome"] == "completed" and record["verdict"]["success"] is True, record


def test_after_the_router_dies_every_service_reconnects_and_the_next_task_succeeds(cluster: Cluster) -> None:
    before = cluster.wait_healthy(timeout_s=120)
    pids = {name: cluster.info(name)["pid"] for name in SERVICES}
    old = cluster.kill("router")
    cluster.wait_up("router", not_pid=old, timeout_s=60)
    after = cluster.wait_healthy(timeout_s=60)
    # They reconnected: the same processes, not restarted ones, and /health counts no restart.
    assert {name: cluster.info(name)["pid"] for name in SERVICES} == pids, cluster.supervisor_log()
    assert {n: d["restarts"] for n, d in after["detail"].items()} == {
        n: d["restarts"] for n, d in before["detail"].items()
    }, (before, after)
    accepted = httpx.post(f"{cluster.url}/tasks", json=TASK, timeout=10)
    assert accepted.status_code == 202, accepted.text
    record = cluster.wait_task(accepted.json()["id"], timeout_s=240)
    assert record["status"] == "succeeded", (record, cluster.log())


def test_a_service_that_cannot_start_is_retried_with_backoff_then_given_up(tmp_path: Path) -> None:
    """A bad setting: memory exits 2 soon after it starts, every time. supervisord retries it startretries times,
    then gives up."""
    cluster = Cluster(tmp_path, processes=("memory",), env={"FB_MEMORY_LESSONS": "999"}).start()
    try:
        wait_state(cluster, "memory", "FATAL", timeout_s=300)
    finally:
        cluster.stop()
    events = cluster.supervisor_log()
    assert "gave up: memory entered FATAL state, too many start retries too quickly" in events, events
    conf = configparser.RawConfigParser()
    conf.read(CONFIG)
    retries = conf.getint("program:memory", "startretries")
    # At least: on a loaded machine a start that takes longer than startsecs to fail counts as a start, and the
    # retries begin again.
    assert events.count("spawned: 'memory'") >= 1 + retries, events
    assert events.count("exited: memory (exit status 2; not expected)") == events.count("spawned: 'memory'"), events
    assert "FB_MEMORY_LESSONS" in cluster.log()  # the reason, in the terminal


def wait_state(cluster: Cluster, process: str, state: str, timeout_s: float) -> dict[str, Any]:
    deadline = time.monotonic() + timeout_s
    info: dict[str, Any] = {}
    while time.monotonic() < deadline:
        try:
            info = cluster.info(process)
        except OSError:  # supervisord not listening yet
            info = {}
        if info.get("statename") == state:
            return info
        time.sleep(0.2)
    raise AssertionError(f"{process} not {state} within {timeout_s} s: {info}\n{cluster.log()}")
