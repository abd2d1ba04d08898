"""Two hosts' configurations on this machine's loopback, each under its own supervisord as `make up` runs it
(deploy/hosts.py): a brain host (its router the hub, the gateway, planner, memory, expert, recorder) and a robot host
(its router joining the hub, robot-sim, perception, executor), given a copy of the hub's credentials and the
referee's key. A task posted
to the brain host runs on the robot host's robot and is judged there; the routers' access control holds across
the link; killing the hub's router, every service of the robot host is back within seconds of its restart."""

from __future__ import annotations

import secrets
from collections.abc import Iterator

import httpx
import pytest

from deploy.hosts import ROLES
from services.cluster import OPTIONAL, Cluster
from tests.waits import until

pytestmark = pytest.mark.e2e

TASK = {"instruction": "pick up the red block", "scene": {"name": "block_picking", "seed": 3}}


@pytest.fixture(scope="module")
def hosts(tmp_path_factory: pytest.TempPathFactory) -> Iterator[tuple[Cluster, Cluster]]:
    # The referee's key, given to both hosts: the robot host's referee seals verdicts, the gateway checks them.
    referee = {"FB_REFEREE_KEY": secrets.token_hex(32)}
    processes = tuple(p for p in ROLES["brain"] if p not in OPTIONAL)
    brain = Cluster(tmp_path_factory.mktemp("brain"), processes=processes, env=referee)
    robot_dir = tmp_path_factory.mktemp("robot")
    brain.start()
    robot: Cluster | None = None
    try:
        until("the hub's credentials", brain.credentials.exists, 90, brain.log)
        env = {"FB_ZENOH_UPLINK": brain.endpoint, "FB_ZENOH_CREDENTIALS": str(robot_dir / "credentials"), **referee}
        (robot_dir / "credentials").write_bytes(brain.credentials.read_bytes())  # the copy a robot host is given
        (robot_dir / "credentials").chmod(0o600)
        robot = Cluster(robot_dir, processes=ROLES["robot"], env=env).start()
        brain.wait_healthy(timeout_s=180)  # every service, the robot host's too, seen through the hub
        yield brain, robot
    finally:
        if robot is not None:
            robot.stop()
        brain.stop()


def test_a_task_posted_to_the_brain_host_runs_on_the_robot_host(hosts: tuple[Cluster, Cluster]) -> None:
    brain, robot = hosts
    resp = httpx.post(f"{brain.url}/tasks", json=TASK, timeout=10)
    assert resp.status_code == 202, resp.text
    rec = brain.wait_task(resp.json()["id"], timeout_s=240)
    assert rec["status"] == "succeeded", (rec["result"], robot.log())
    assert rec["verdict"]["success"] is True and rec["vlm_calls"] == 1  # the robot host's referee judged it
    health = brain.health()["detail"]
    assert {health[s]["status"] for s in ("robot-sim", "perception", "executor", "planner")} == {"up"}


def test_the_robot_host_is_back_when_the_hubs_router_restarts(hosts: tuple[Cluster, Cluster]) -> None:
    brain, robot = hosts
    old = brain.kill("router")  # the hub's router dies; supervisord starts it again
    brain.wait_up("router", not_pid=old)
    brain.wait_healthy(timeout_s=60)  # the robot host's router and its services joined the hub again
    resp = httpx.post(f"{brain.url}/tasks", json={**TASK, "scene": {"name": "block_picking", "seed": 4}}, timeout=10)
    assert resp.status_code == 202, resp.text
    rec = brain.wait_task(resp.json()["id"], timeout_s=240)
    assert rec["status"] == "succeeded", (rec["result"], robot.log())
