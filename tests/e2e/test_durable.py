"""End to end, with real processes killed: a task whose executor, planner or robot-sim dies under it fails naming the
service; the tasks still queued run once the executor is back; a running task is cancelled and the arm stops; the
e-stop; every record and its events are served again by a gateway that was killed and started again.

The router, memory and the anomaly expert run under the cluster; the services killed here run as processes of
their own, so that killing one stops nothing else.
"""

from __future__ import annotations

import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import httpx
import pytest

from services.cluster import REPO, Cluster
from tests.waits import until

pytestmark = [pytest.mark.e2e, pytest.mark.timeout(600)]

TASK = {"instruction": "pick up the red block", "scene": {"name": "block_picking", "seed": 1}}
ROBOT = "ur5e-1"


class Proc:
    """One service as its own process, with the cluster's settings; killed with SIGKILL, started again."""

    def __init__(self, cluster: Cluster, module: str) -> None:
        self.cluster, self.module = cluster, module
        self.proc: subprocess.Popen[bytes] | None = None
        self.log = (cluster.tmp / f"{module}.log").open("ab")

    def start(self) -> Proc:
        self.proc = subprocess.Popen(
            [sys.executable, "-m", f"services.{self.module}"],
            cwd=REPO,
            env={**self.cluster.env, "PYTHONPATH": str(REPO)},
            stdout=self.log,
            stderr=subprocess.STDOUT,
        )
        return self

    def kill(self) -> None:
        assert self.proc is not None
        self.proc.kill()
        self.proc.wait(timeout=10)

    def stop(self) -> None:
        if self.proc is not None and self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)
            try:
                self.proc.wait(timeout=20)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(timeout=5)
        self.log.close()


@pytest.fixture
def rig(tmp_path: Path) -> Iterator[tuple[Cluster, dict[str, Proc]]]:
    cluster = Cluster(tmp_path, processes=("router", "memory", "anomaly-expert", "perception", "recorder")).start()
    procs = {name: Proc(cluster, module) for name, module in (("robot-sim", "robot_sim"), ("planner", "planner"))}
    procs |= {name: Proc(cluster, name) for name in ("executor", "gateway")}
    try:
        for p in procs.values():
            p.start()
        yield cluster, procs
    finally:
        for p in procs.values():
            p.stop()
        cluster.stop()


def test_tasks_survive_what_dies_under_them(rig: tuple[Cluster, dict[str, Proc]]) -> None:
    cluster, procs = rig
    http = httpx.Client(base_url=cluster.url, timeout=30)

    def record(task_id: str) -> dict[str, Any]:
        return http.get(f"/tasks/{task_id}").json()  # type: ignore[no-any-return]

    def submit() -> str:
        resp = http.post("/tasks", json=TASK)
        assert resp.status_code == 202, resp.text
        return str(resp.json()["id"])

    def running(task_id: str) -> dict[str, Any]:
        return until(f"{task_id} running", lambda: (r := record(task_id))["status"] == "running" and r)  # type: ignore[no-any-return]

    def ended(task_id: str, timeout_s: float = 120.0) -> dict[str, Any]:
        return until(f"{task_id} ended", lambda: (r := record(task_id))["result"] is not None and r, timeout_s)  # type: ignore[no-any-return]

    def killed_under(task_id: str, service: str) -> dict[str, Any]:
        procs[service].kill()
        t0 = time.monotonic()
        rec = ended(task_id)
        print(f"{service} killed: task failed {time.monotonic() - t0:.2f} s later: {rec['reason']}")
        assert rec["status"] == "failed" and service in rec["reason"], rec["reason"]
        return rec

    cluster.wait_healthy()

    # The executor dies in the middle of a task: that task fails naming it, the one queued behind it waits and
    # runs once the executor is back.
    first, second = submit(), submit()
    running(first)
    killed_under(first, "executor")
    assert record(second)["status"] == "queued"
    procs["executor"].start()
    assert ended(second)["status"] == "succeeded", record(second)["reason"]

    # Cancelling a running task: the skill goal is cancelled (the arm stops), the task ends cancelled.
    third = submit()
    running(third)
    until("a skill running", lambda: (get := http.get("/robots").json()[0])["state"] and get["state"]["skill"])
    resp = http.delete(f"/tasks/{third}")
    assert resp.status_code == 200 and resp.json()["status"] == "cancelled", resp.text
    until("the arm stopped", lambda: http.get("/robots").json()[0]["state"]["skill"] is None, 10)
    assert http.delete(f"/tasks/{third}").status_code == 409

    # The e-stop goes to the robot and back.
    engaged = http.post(f"/robots/{ROBOT}/estop", json={"reason": "test"}).json()
    assert engaged["estop"] == {"engaged": True, "reason": "test"}
    assert http.post(f"/robots/{ROBOT}/release").json()["estop"]["engaged"] is False

    # The gateway is killed and started again: every record and its events are still there.
    before = {t: record(t) for t in (first, second, third)}
    procs["gateway"].kill()
    procs["gateway"].start()
    until("the gateway back", lambda: _up(cluster.url))
    for task_id, rec in before.items():
        again = record(task_id)
        assert (again["status"], again["reason"], again["events"]) == (rec["status"], rec["reason"], rec["events"])
    assert [t["id"] for t in http.get("/tasks").json()] == [first, second, third]

    # The planner is gone when a task asks for its program; robot-sim dies under a running task.
    procs["planner"].kill()
    killed = ended(submit())
    # Which of the two the reason says depends on whether the gateway had acted on the planner's withdrawal (0.25 s
    # after it came: lifelines.py) when the task asked for its program.
    said = killed["reason"]
    assert killed["status"] == "failed" and ("no planner is alive" in said or "the planner (" in said), said
    procs["planner"].start()
    until("the planner back", lambda: http.get("/health").json()["services"]["planner"] == "up")
    fourth = submit()
    running(fourth)
    killed_under(fourth, "robot-sim")


def _up(url: str) -> bool:
    try:
        return httpx.get(f"{url}/health", timeout=2).status_code == 200
    except httpx.HTTPError:
        return False
