"""The executor's skill runner (services.executor.actions.ArmSkills) over an in-memory bus, against a scripted
controller that answers each primitive the way robot-sim's does; robot-sim itself is in tests/brainstem."""

from __future__ import annotations

import asyncio
from collections.abc import AsyncIterator
from typing import Any

import numpy as np
import pytest

from services.executor.actions import ArmSkills
from shared.arm.kinematics import IKSolver
from shared.arm.model import HOME_Q
from shared.arm.poses import rotvec_of
from shared.bus import Envelope, MemoryBus, MemoryHub, keys
from shared.messages import (
    ArmCancel,
    ArmGoal,
    ArmResult,
    Gripper,
    Observation,
    ObserveRequest,
    PerceivedObject,
    RobotState,
    SkillResult,
)
from tests.services.util import ROBOT, Probe, eventually

TCP, R = IKSolver().fk(np.array(HOME_Q))
BLOCK = PerceivedObject(
    name="red_block",
    position=(0.1, 0.45, 0.025),
    pixels=300,
    yaw=0.0,
    top=0.05,
    face=(0.05, 0.05),
    bbox=(0.075, 0.425, 0.125, 0.475),
)


def state(t: float, gripper: str = "at_position", opening: float = 0.09) -> RobotState:
    return RobotState(
        robot=ROBOT,
        sim_time=t,
        joints=list(HOME_Q),
        gripper=opening,
        gripper_status=gripper,  # type: ignore[arg-type]
        tcp=tuple(float(v) for v in TCP),
        tcp_rotvec=tuple(float(v) for v in rotvec_of(R)),
    )


class Controller:
    """Answers each ArmGoal after 0.5 s of its clock: arrived (or as `script` says); a closing gripper stops on an
    object while `object_between`; goals of the kinds in `hold` run until cancelled."""

    def __init__(self, hub: MemoryHub) -> None:
        self.bus = MemoryBus(hub, "robot-sim")
        self.clock = 0.0
        self.goals: list[ArmGoal] = []
        self.cancels: list[str] = []
        self.script: dict[str, tuple[str, str]] = {}  # kind -> (status, reason)
        self.hold: set[str] = set()
        self.silent = False  # no result at all (a robot gone)
        self.object_between = True
        self.state = state(0.0)  # what it streams

    def start(self) -> None:
        self.bus.subscribe(keys.arm_goal(ROBOT), self.on_goal)
        self.bus.subscribe(keys.arm_cancel(ROBOT), self.on_cancel)
        self.bus.serve(keys.perception_observe(ROBOT), ObserveRequest, self.on_observe)

    async def on_observe(self, req: ObserveRequest) -> Observation:
        return Observation(robot=ROBOT, sim_time=self.clock, objects=[BLOCK])

    async def on_goal(self, env: Envelope) -> None:
        goal = env.decode(ArmGoal)
        self.goals.append(goal)
        if self.silent or goal.primitive.kind in self.hold:
            return
        status, reason = self.script.get(goal.primitive.kind, ("arrived", ""))
        await self.answer(goal, status, reason)

    async def on_cancel(self, env: Envelope) -> None:
        cancel = env.decode(ArmCancel)
        self.cancels.append(cancel.goal_id)
        goal = next((g for g in self.goals if g.goal_id == cancel.goal_id), None)
        if goal is not None:
            await self.answer(goal, "cancelled", "cancelled by request")

    async def answer(self, goal: ArmGoal, status: str, reason: str) -> None:
        self.clock += 0.5
        p = goal.primitive
        closed = isinstance(p, Gripper) and p.opening < 0.01
        gripper = "object_detected" if closed and self.object_between else "at_position"
        opening = 0.05 if gripper == "object_detected" else (p.opening if isinstance(p, Gripper) else 0.09)
        self.state = state(self.clock, gripper, opening)
        result = ArmResult(
            robot=ROBOT,
            goal_id=goal.goal_id,
            kind=p.kind,
            status=status,  # type: ignore[arg-type]
            reason=reason,
            state=self.state,
        )
        await self.bus.publish(keys.arm_result(ROBOT), result)


@pytest.fixture
async def rig(hub: MemoryHub) -> AsyncIterator[tuple[ArmSkills, Controller]]:
    controller = Controller(hub)
    controller.start()
    brain = MemoryBus(hub, "executor")

    async def latest() -> RobotState:
        return controller.state

    skills = ArmSkills(brain, ROBOT, latest, lambda: ["red_block", "blue_block"], query_timeout_s=1.0)
    skills.start()
    yield skills, controller
    await brain.close()
    await controller.bus.close()


async def run(skills: ArmSkills, skill: str, params: dict[str, Any] | None = None, **kw: Any) -> SkillResult:
    return await skills.run(skill, params or {}, "t1", kw.pop("timeout_s", 5.0), **kw)


async def test_a_grasp_runs_on_primitives_and_decides_from_the_gripper(
    rig: tuple[ArmSkills, Controller], probe: Probe
) -> None:
    skills, controller = rig
    located = await run(skills, "locate", {"object": "red_block"})
    assert located.status == "succeeded" and located.data["position"] == list(BLOCK.position)
    assert controller.goals == []  # a locate only looks
    grasped = await run(skills, "grasp", {"object": "red_block"})
    assert grasped.status == "succeeded", grasped.reason
    kinds = [g.primitive.kind for g in controller.goals]
    assert kinds == ["gripper", "moveJ", "moveJ", "gripper"]  # open, above, down, close
    assert {g.task_id for g in controller.goals} == {"t1"}
    assert grasped.sim_time == controller.clock and grasped.sim_duration == pytest.approx(2.0)
    assert skills.arm.grasped is not None and skills.arm.grasped.object == "red_block"
    # Every skill's result is published for whoever records them.
    await eventually(lambda: len(probe.of(SkillResult, keys.skill_result(ROBOT))) == 2, what="the results")

    controller.object_between = False
    again = await run(skills, "grasp", {"object": "red_block"})
    assert again.status == "refused" and "holds red_block" in again.reason  # the gripper still reports it
    await run(skills, "release")
    missed = await run(skills, "grasp", {"object": "red_block"})
    assert missed.status == "failed" and "nothing grasped" in missed.reason


async def test_a_skill_is_refused_before_it_moves(rig: tuple[ArmSkills, Controller]) -> None:
    skills, controller = rig
    for skill, params, why in (
        ("fly", {}, "unknown skill"),
        ("locate", {"object": "unicorn"}, "unicorn"),
        ("grasp", {"object": "red_block"}, "has not been located"),
        ("move_to", {"x": 3.0, "y": 0.0, "z": 0.3}, "x=3"),
    ):
        result = await run(skills, skill, params)
        assert result.status == "refused" and why in result.reason, (skill, result.reason)
    assert controller.goals == []


async def test_a_preempted_skill_cancels_its_primitive(rig: tuple[ArmSkills, Controller]) -> None:
    skills, controller = rig
    controller.hold = {"moveJ"}
    task = asyncio.create_task(run(skills, "home"))
    await eventually(lambda: controller.goals, what="the joint move")
    task.cancel()
    with pytest.raises(asyncio.CancelledError):
        await task
    assert controller.cancels == [controller.goals[0].goal_id]


async def test_a_primitive_the_robot_refuses_or_never_answers_fails_the_skill(
    rig: tuple[ArmSkills, Controller],
) -> None:
    skills, controller = rig
    controller.script["moveJ"] = ("refused", "emergency stop engaged: operator")
    refused = await run(skills, "home")
    assert refused.status == "failed" and "refused its moveJ: emergency stop" in refused.reason
    controller.silent = True
    silent = await run(skills, "home", timeout_s=0.2)
    assert silent.status == "failed" and "no result within 0.2 s" in silent.reason
    assert controller.cancels == [controller.goals[-1].goal_id]  # the motion is stopped all the same
