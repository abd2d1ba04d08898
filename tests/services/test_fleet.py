"""A fleet on the gateway, over an in-memory bus: tasks with no robot allocated on bids, each robot's queue held by
the gateway and handed over one task at a time, the decision kept in the record, and a lost robot's tasks."""

from __future__ import annotations

from collections.abc import AsyncIterator
from pathlib import Path

import pytest

from services.gateway.fleet import DEFAULT_TASK_S, RESEND_S
from shared.bus import MemoryBus, MemoryHub, keys
from shared.messages import (
    PRIMITIVE_KINDS,
    EStop,
    RobotInfo,
    SetupReply,
    SetupRequest,
    SimInfo,
    TaskQuery,
    TaskRequest,
    TaskResult,
    TaskStanding,
)
from tests.services.test_gateway_ops import Gateways, Gw, Service
from tests.services.util import OBJECTS, Probe, eventually, simulator

A, B = "arm-a", "arm-b"
PICK = "pick up the red block"


@pytest.fixture
async def gateways(hub: MemoryHub, tmp_path: Path) -> AsyncIterator[Gateways]:
    g = Gateways(hub, tmp_path / "gateway.sqlite3")
    yield g
    for gw, _ in list(g.open):
        await g.stop(gw)


class Robot:
    """One robot's robot-sim (announcing it and its simulator, keeping its setups) and its executor's bus."""

    def __init__(self, hub: MemoryHub, robot: str, scenes: tuple[str, ...] = ("block_picking",)) -> None:
        self.robot, self.scenes = robot, scenes
        self.bus = simulator(hub, instance=robot)
        self.bus.declare_token(keys.service_token("robot-sim", robot))
        self.executor = Service(hub, "executor")
        self.setups: list[str] = []
        self.bus.serve(keys.sim_setup(robot), SetupRequest, self.on_setup)

    async def on_setup(self, req: SetupRequest) -> SetupReply:
        self.setups.append(req.task_id)
        return SetupReply(
            robot=self.robot, task_id=req.task_id, scene=req.scene.name, seed=0, objects=OBJECTS, time_limit_s=9
        )

    async def announce(self) -> None:
        await self.bus.publish(
            keys.robot_info(self.robot), RobotInfo(robot=self.robot, primitives=list(PRIMITIVE_KINDS))
        )
        sim = SimInfo(robot=self.robot, scenes=list(self.scenes), anomalies=["gripper_slip"], scene=self.scenes[0])
        await self.bus.publish(keys.sim_info(self.robot), sim)

    async def run(self, task_id: str, total_s: float = 10.0) -> None:
        """Its executor picks the task up and ends its run, taking `total_s`."""
        await self.executor.event(task_id, "planning")
        result = TaskResult(
            task_id=task_id, robot=self.robot, instruction=PICK, outcome="completed", timings={"total_s": total_s}
        )
        await self.executor.bus.publish(keys.task_result(task_id), result)

    async def close(self) -> None:
        await self.executor.bus.close()
        await self.bus.close()


async def fleet(gateways: Gateways, hub: MemoryHub, *robots: Robot) -> Gw:
    gw = await gateways.start()
    for r in robots:
        await r.announce()
    await eventually(lambda: all(r.robot in gw.state.sims for r in robots), what="the robots announced")
    await eventually(lambda: all(gw.state.robot_connected(r.robot) for r in robots), what="their tokens seen")
    return gw


async def both_running(gateways: Gateways, hub: MemoryHub) -> tuple[Robot, Robot, Gw, str, str]:
    """Two robots, A and B, each running a task it picked up: (a, b, the gateway, A's task, B's task)."""
    a, b = Robot(hub, A), Robot(hub, B)
    gw = await fleet(gateways, hub, a, b)
    on_a, on_b = await gw.submit(), await gw.submit()
    await a.executor.event(on_a, "planning")
    await b.executor.event(on_b, "planning")
    return a, b, gw, on_a, on_b


def handed(probe: Probe) -> list[tuple[str, str]]:
    return [(r.task_id, r.robot) for r in probe.of(TaskRequest)]


async def test_tasks_go_to_idle_robots_then_to_the_one_free_soonest(
    gateways: Gateways, hub: MemoryHub, probe: Probe
) -> None:
    a, b = Robot(hub, A), Robot(hub, B)
    gw = await fleet(gateways, hub, a, b)
    first, second = await gw.submit(), await gw.submit()
    assert (gw.record(first).robot, gw.record(second).robot) == (A, B)  # both idle: the lower id, then the other
    alloc = gw.record(first).allocation
    assert alloc["by"] == "allocation" and alloc["robot"] == A and "idle" in alloc["reason"]
    assert [bid["robot"] for bid in alloc["bids"]] == [A, B] and all(bid["capable"] for bid in alloc["bids"])
    assert alloc["expected_s"] == DEFAULT_TASK_S  # nothing has ended yet
    await eventually(lambda: sorted(handed(probe)) == sorted([(first, A), (second, B)]), what="each handed over")

    await a.run(first, total_s=4.0)  # A's run ended: tasks like it take 4 s now
    await eventually(lambda: gw.record(first).final, what="the first ended")
    await b.executor.event(second, "planning")  # B picked its task up
    third = await gw.submit()
    alloc = gw.record(third).allocation
    assert gw.record(third).robot == A and alloc["expected_s"] == 4.0, alloc
    bids = {bid["robot"]: bid for bid in alloc["bids"]}
    assert bids[A]["idle"] and not bids[B]["idle"] and bids[B]["wait_s"] > 0

    fourth = await gw.submit()  # nobody is idle: the one that finishes soonest, and it waits in the gateway
    rec = gw.record(fourth)
    assert "no capable robot is idle" in rec.allocation["reason"]
    robot = rec.robot
    assert (fourth, robot) not in handed(probe)
    listed = {r["id"]: r for r in (await gw.client.get("/robots")).json()}
    assert listed[robot]["status"] == "busy" and listed[robot]["queue"] == [fourth]
    await (a if robot == A else b).run(third if robot == A else second)
    await eventually(lambda: (fourth, robot) in handed(probe), what="the queued task handed over once the run ended")
    for r in (a, b):
        await r.close()


async def test_a_robot_that_cannot_do_it_does_not_bid(gateways: Gateways, hub: MemoryHub) -> None:
    a, b = Robot(hub, A, scenes=("block_picking",)), Robot(hub, B, scenes=("block_picking", "tea_pouring"))
    gw = await fleet(gateways, hub, a, b)
    task_id = await gw.submit(scene={"name": "tea_pouring"})
    rec = gw.record(task_id)
    assert rec.robot == B and b.setups == [task_id] and a.setups == []
    bids = {bid["robot"]: bid for bid in rec.allocation["bids"]}
    assert not bids[A]["capable"] and "unknown scene 'tea_pouring'" in bids[A]["why_not"]
    gw.state.estops[B] = EStop(engaged=True, reason="test")  # e-stopped, it still takes tasks: they wait for it
    waits = await gw.submit(scene={"name": "tea_pouring"})
    rec = gw.record(waits)
    assert rec.robot == B and "once its e-stop is released" in rec.allocation["reason"]
    assert {bid["robot"]: bid for bid in rec.allocation["bids"]}[B]["estopped"]
    resp = await gw.client.post("/tasks", json={"instruction": PICK, "scene": {"name": "kitchen"}})
    assert resp.status_code == 422
    assert "arm-a: unknown scene 'kitchen'" in resp.json()["error"] and "arm-b: unknown scene" in resp.json()["error"]
    for r in (a, b):
        await r.close()


async def test_a_lost_robots_task_fails_and_its_queue_moves_on(
    gateways: Gateways, hub: MemoryHub, probe: Probe
) -> None:
    a, b, gw, on_a, _on_b = await both_running(gateways, hub)
    queued = [await gw.submit() for _ in range(2)]  # one waits for each robot
    named = await gw.submit(robot=A)
    waiting_for_a = [t for t in queued if gw.record(t).robot == A]
    assert len(waiting_for_a) == 1, [gw.record(t).robot for t in queued]

    await a.bus.close()  # A's robot-sim is gone, as when its host's link is cut
    await eventually(lambda: gw.record(on_a).final, what="its running task failed")
    rec = gw.record(on_a)
    assert rec.status == "failed" and f"which drives {A}, died" in rec.reason, rec.reason
    moved = gw.record(waiting_for_a[0])
    assert moved.robot == B and f"{A} was lost" in moved.allocation["reason"]
    assert moved.allocation["history"][0]["robot"] == A
    assert gw.record(named).robot == A and gw.record(named).status == "queued"  # it named A: it waits for A
    listed = {r["id"]: r for r in (await gw.client.get("/robots")).json()}
    assert listed[A]["status"] == "lost" and listed[A]["queue"] == [named]
    handed_over: dict[str, list[str]] = {}
    for task_id, robot in handed(probe):
        handed_over.setdefault(task_id, []).append(robot)
    assert all(len(set(robots)) == 1 for robots in handed_over.values()), handed_over  # never to two robots
    assert named not in handed_over

    back = Robot(hub, A)  # A comes back: what waits for it is handed over
    await back.announce()
    await eventually(lambda: (named, A) in handed(probe), what="the task that named A handed over on its return")
    for r in (back, b):
        await r.close()
    await a.executor.bus.close()


async def test_a_robot_idle_first_takes_over_a_task_queued_for_a_busy_one(
    gateways: Gateways, hub: MemoryHub, probe: Probe
) -> None:
    a, b, gw, _on_a, on_b = await both_running(gateways, hub)
    queued = await gw.submit(scene={"name": "block_picking"})
    named = await gw.submit(robot=A)
    assert gw.record(queued).robot == A  # both busy, alike: the lower id
    await b.run(on_b)  # B is free first, with nothing queued for it: it takes A's allocated task over
    await eventually(lambda: (queued, B) in handed(probe), what="the queued task taken over")
    rec = gw.record(queued)
    assert rec.robot == B and "takes the task over" in rec.allocation["reason"]
    assert rec.allocation["history"][-1]["robot"] == A
    assert b.setups[-1] == queued  # its scene set up on the robot that takes it
    assert gw.record(named).robot == A and (named, A) not in handed(probe)  # one that names its robot stays
    for r in (a, b):
        await r.close()


async def test_an_e_stopped_robot_is_handed_nothing_until_its_release(
    gateways: Gateways, hub: MemoryHub, probe: Probe
) -> None:
    a = Robot(hub, A)
    gw = await fleet(gateways, hub, a)
    first = await gw.submit(robot=A)
    await a.executor.event(first, "planning")
    waiting = await gw.submit(robot=A)
    gw.state.estops[A] = EStop(engaged=True, reason="test")
    await a.run(first)  # its run ended under the e-stop: the next is not handed over (a skill would be refused)
    await eventually(lambda: gw.record(first).final, what="the first ended")
    assert (waiting, A) not in handed(probe) and gw.record(waiting).status == "queued"
    assert {r["id"]: r for r in (await gw.client.get("/robots")).json()}[A]["status"] == "estopped"
    await a.bus.publish(keys.robot_estop(A), EStop(engaged=False, reason="released at the cell"))
    await eventually(lambda: (waiting, A) in handed(probe), what="handed over on the release")
    await a.close()


async def test_a_robot_that_joins_takes_over_what_waits_behind_a_busy_one(
    gateways: Gateways, hub: MemoryHub, probe: Probe
) -> None:
    a = Robot(hub, A)
    gw = await fleet(gateways, hub, a)
    running, queued = await gw.submit(), await gw.submit()
    await a.executor.event(running, "planning")
    assert gw.record(queued).robot == A
    b = Robot(hub, B)  # a second robot joins, idle
    await b.announce()
    await eventually(lambda: (queued, B) in handed(probe), what="the queued task taken over by the robot that joined")
    for r in (a, b):
        await r.close()


async def test_a_task_handed_over_that_ended_while_the_gateway_was_down_is_caught_up(
    gateways: Gateways, hub: MemoryHub, probe: Probe
) -> None:
    a = Robot(hub, A)
    gw = await fleet(gateways, hub, a)
    first, second = await gw.submit(robot=A), await gw.submit(robot=A)
    await eventually(lambda: (first, A) in handed(probe), what="handed over")
    await gateways.stop(gw)  # down before the executor said a word about it; the executor ran it to its end

    result = TaskResult(task_id=first, robot=A, instruction=PICK, outcome="completed", timings={"total_s": 3.0})

    async def standing(req: TaskQuery) -> TaskStanding:
        return TaskStanding(task_id=req.task_id, standing="ended", result=result)

    a.executor.bus.serve(keys.executor_tasks(A), TaskQuery, standing)
    gw = await gateways.start()
    await eventually(lambda: gw.record(first).final, what="the result caught up")
    await eventually(lambda: (second, A) in handed(probe), what="the next handed over")
    await a.close()


async def test_a_gateway_that_loses_its_own_router_fails_nothing_and_catches_up_once_linked(
    gateways: Gateways, hub: MemoryHub, probe: Probe
) -> None:
    """The hub's router died: every token is withdrawn from the gateway at once, though the robots run on."""
    a, b, gw, on_a, on_b = await both_running(gateways, hub)
    bus = gw.state.bus
    assert isinstance(bus, MemoryBus)
    bus.lose_link()
    await eventually(lambda: not gw.state.alive, what="every service unseen")
    assert gw.lifelines.unseen and not gw.record(on_a).final and not gw.record(on_b).final
    assert {r["id"]: r["status"] for r in (await gw.client.get("/robots")).json()} == {A: "lost", B: "lost"}

    # A's run ended while the gateway saw nothing: its result was published into the void.
    result = TaskResult(task_id=on_a, robot=A, instruction=PICK, outcome="completed", timings={"total_s": 3.0})

    async def standing(req: TaskQuery) -> TaskStanding:
        if req.task_id == on_a:
            return TaskStanding(task_id=req.task_id, standing="ended", result=result)
        return TaskStanding(task_id=req.task_id, standing="running")

    a.executor.bus.serve(keys.executor_tasks(A), TaskQuery, standing)
    b.executor.bus.serve(keys.executor_tasks(B), TaskQuery, standing)
    bus.relink()
    await eventually(lambda: gw.record(on_a).final, what="the result caught up")
    assert gw.record(on_a).status == "succeeded", gw.record(on_a).reason
    await eventually(lambda: not gw.lifelines.unseen, what="every service seen again")
    assert not gw.record(on_b).final and not gw.state.fleet.lost
    for r in (a, b):
        await r.close()


async def test_a_robot_not_seen_again_after_the_gateways_relink_is_lost(gateways: Gateways, hub: MemoryHub) -> None:
    a, b, gw, on_a, on_b = await both_running(gateways, hub)
    gw.lifelines.relink_grace_s = 0.5
    bus = gw.state.bus
    assert isinstance(bus, MemoryBus)
    bus.lose_link()
    await eventually(lambda: not gw.state.alive, what="every service unseen")
    await b.bus.close()  # B's robot-sim died meanwhile: nothing of it reaches the gateway
    bus.relink()
    await eventually(lambda: gw.record(on_b).final, what="B's task failed once B was not seen again")
    rec = gw.record(on_b)
    assert rec.status == "failed" and f"which drives {B}, died" in rec.reason, rec.reason
    assert gw.state.fleet.lost == {B: "robot-sim"} and not gw.record(on_a).final
    await a.close()
    await b.executor.bus.close()


async def test_a_task_handed_over_and_not_picked_up_is_sent_again(
    gateways: Gateways, hub: MemoryHub, probe: Probe
) -> None:
    a = Robot(hub, A)
    gw = await fleet(gateways, hub, a)
    task_id = await gw.submit(robot=A)
    await eventually(lambda: handed(probe) == [(task_id, A)], what="handed over")
    fleet_ = gw.state.fleet
    await fleet_.resend_stale()
    assert handed(probe) == [(task_id, A)]  # sent just now: not yet
    fleet_._sent[task_id] -= RESEND_S  # as if sent RESEND_S ago, into a link that was down
    await fleet_.resend_stale()
    await eventually(lambda: handed(probe) == [(task_id, A), (task_id, A)], what="sent again")
    await a.executor.event(task_id, "planning")  # picked up: never sent again
    fleet_._sent[task_id] = 0.0
    await eventually(lambda: getattr(gw.state.book.track(task_id), "picked_up_at", None) is not None, what="picked up")
    await fleet_.resend_stale()
    assert task_id not in fleet_._sent
    await a.executor.event(task_id, "planning")  # one more message through: a late sending would be seen by now
    assert len(handed(probe)) == 2
    await a.close()


async def test_a_robots_perception_that_dies_fails_its_task_alone(gateways: Gateways, hub: MemoryHub) -> None:
    a, b = Robot(hub, A), Robot(hub, B)
    eyes = {}
    for robot in (A, B):  # a fleet's perceptions are named after their robots
        eyes[robot] = MemoryBus(hub, "perception", instance=robot)
        eyes[robot].declare_token(keys.service_token("perception", robot))
    gw = await fleet(gateways, hub, a, b)
    on_a, on_b = await gw.submit(), await gw.submit()
    await a.executor.event(on_a, "planning")
    await b.executor.event(on_b, "planning")
    await eyes[A].close()
    await eventually(lambda: gw.record(on_a).final, what="A's task failed")
    assert "perception (perception/arm-a) died" in gw.record(on_a).reason
    assert not gw.record(on_b).final
    for r in (a, b):
        await r.close()
    await eyes[B].close()
