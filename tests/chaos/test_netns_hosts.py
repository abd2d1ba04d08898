"""A brain host and three robot hosts as network namespaces on this machine (tests/netns.py), each running its
supervised configuration (deploy/hosts.py's roles, as `make up` runs them), the robot hosts' routers joined to the
brain host's: one robot's link slow and lossy all along, a robot's link cut while it runs a task and restored, and
the brain host's router killed. Root only (network namespaces), with nftables (`make netns-tools`)."""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass
from typing import Any

import httpx
import pytest

from deploy.netns import Hosts, OnHosts, why_not
from services.cluster import Cluster
from tests.waits import until

pytestmark = [pytest.mark.chaos, pytest.mark.skipif(bool(why_not()), reason=why_not() or "-")]

ROBOTS = 3
KEY = "a-key-for-the-hosts-test-0123456789"
PICK = {"instruction": "pick up the red block", "scene": {"name": "block_picking", "seed": 5}}
STACK = {"instruction": "put the red_block on the blue_block", "scene": {"name": "block_stacking", "seed": 5}}


@dataclass
class Cell:
    net: Hosts
    brain: Cluster
    robots: dict[str, Cluster]
    http: httpx.Client

    def post(self, body: dict[str, Any]) -> str:
        resp = self.http.post("/tasks", json=body)
        assert resp.status_code == 202, resp.text
        return str(resp.json()["id"])

    def record(self, task_id: str) -> dict[str, Any]:
        return dict(self.http.get(f"/tasks/{task_id}").json())

    def view(self) -> dict[str, dict[str, Any]]:
        return {r["id"]: r for r in self.http.get("/robots").json()}

    def until(self, what: str, cond: Any, timeout_s: float = 120.0) -> Any:
        return until(what, cond, timeout_s, self.brain.log)

    def done(self, task_id: str, timeout_s: float = 240.0) -> dict[str, Any]:
        return dict(self.until(f"task {task_id} ended", lambda: (r := self.record(task_id))["result"] and r, timeout_s))


def robot_id(n: int) -> str:
    return f"ur5e-{n}"


@pytest.fixture(scope="module")
def cell(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Cell]:
    # Robot host 1's link is slow and lossy all along: 100 ms each way, 5 % of its packets dropped either way.
    hosts = OnHosts(tmp_path_factory.mktemp("hosts"), ROBOTS, KEY, slow=1)
    hosts.start()
    try:
        assert hosts.brain is not None
        http = httpx.Client(base_url=hosts.brain.url, headers={"Authorization": f"Bearer {KEY}"}, timeout=15)
        c = Cell(hosts.net, hosts.brain, hosts.robot_hosts, http)
        c.until(
            "every robot connected", lambda: len(c.view()) == ROBOTS and all(r["connected"] for r in c.view().values())
        )
        yield c
        http.close()
    finally:
        hosts.stop()


def test_each_robot_host_runs_its_tasks_the_one_on_a_slow_lossy_link_too(cell: Cell) -> None:
    tasks = {robot_id(n): cell.post({**PICK, "robot": robot_id(n)}) for n in range(1, ROBOTS + 1)}
    for robot, task_id in tasks.items():
        rec = cell.done(task_id)
        assert rec["status"] == "succeeded" and rec["robot"] == robot, rec["result"]
    rec = cell.done(cell.post({**STACK, "robot": robot_id(1)}))  # 100 ms each way, 5 % loss
    assert rec["status"] == "succeeded", rec["result"]


def test_a_cut_link_loses_its_robot_and_nothing_else_and_it_rejoins(cell: Cell) -> None:
    lost, others = robot_id(2), [robot_id(1), robot_id(3)]
    for robot in others:  # out of the allocation for now: both tasks go to the robot whose link is cut
        cell.http.post(f"/robots/{robot}/estop", json={"reason": "test: out of the allocation"})
    running, queued = cell.post(STACK), cell.post(PICK)
    assert cell.record(running)["robot"] == lost and cell.record(queued)["robot"] == lost
    cell.until("the task running", lambda: cell.record(running)["status"] == "running")

    cell.net.cut(2)
    rec = cell.done(running, timeout_s=60)
    assert rec["status"] == "failed" and lost in rec["reason"], rec["reason"]
    assert cell.view()[lost]["status"] == "lost"
    for robot in others:
        cell.http.post(f"/robots/{robot}/release")
    moved = cell.done(queued)
    assert moved["status"] == "succeeded" and moved["robot"] in others, (moved["allocation"], moved["result"])

    cell.net.restore(2)
    cell.until("the robot back", lambda: cell.view()[lost]["status"] == "idle", timeout_s=60)
    back = cell.done(cell.post({**PICK, "robot": lost}))
    assert back["status"] == "succeeded", back["result"]


def test_every_robot_is_back_after_the_brain_hosts_router_restarts_and_its_task_ran_on(cell: Cell) -> None:
    """A robot host keeps its router, its robot and its task while the hub's router is away: the gateway sees its
    robots again when the hub is back and learns what happened meanwhile (lifelines.py)."""
    running = cell.post({**STACK, "robot": robot_id(3)})
    cell.until("the task running", lambda: cell.record(running)["status"] == "running")
    old = cell.brain.kill("router")
    cell.until("the hub's router back", lambda: cell.brain.info("router")["pid"] not in (0, old), timeout_s=60)
    cell.brain.wait_healthy(timeout_s=60)
    cell.until("every robot connected again", lambda: all(r["connected"] for r in cell.view().values()))
    rec = cell.done(running)
    assert rec["status"] == "succeeded", (rec["reason"], rec["result"])
    tasks = [cell.post(PICK) for _ in range(ROBOTS)]
    recs = [cell.done(t) for t in tasks]
    assert all(r["status"] == "succeeded" for r in recs), [r["result"] for r in recs]
    assert len({r["robot"] for r in recs}) == ROBOTS  # each idle robot took one
