"""The brainstem's service core on an in-memory bus, with the real MuJoCo brainstem behind it."""

from __future__ import annotations

from collections.abc import AsyncIterator

import pytest

from services.robot_sim.core import RobotSim, RobotSimConfig
from shared.bus import MemoryBus, MemoryHub, keys
from shared.errors import RemoteError
from shared.messages import (
    ResetReply,
    ResetRequest,
    RobotInfo,
    RobotState,
    SceneMetadata,
    SceneSpec,
    SkillGoal,
    SkillResult,
)
from tests.services.util import ROBOT, Probe, eventually

pytestmark = [pytest.mark.sim, pytest.mark.timeout(120)]


@pytest.fixture
async def robot_sim(hub: MemoryHub) -> AsyncIterator[RobotSim]:
    config = RobotSimConfig(
        robot=ROBOT, width=320, height=240, realtime=False, state_hz=50.0, camera_hz=0.0, scene_hz=20.0
    )
    sim = RobotSim(MemoryBus(hub, "robot-sim"), config)
    await sim.start()
    yield sim
    await sim.stop()
    await sim.bus.close()


async def test_a_reset_loads_the_scene_and_a_skill_goal_gets_its_result(
    robot_sim: RobotSim, hub: MemoryHub, probe: Probe
) -> None:
    executor = MemoryBus(hub, "executor")
    try:
        req = ResetRequest(scene=SceneSpec(name="block_picking", seed=1), task_id="t1")
        reply = await executor.query(keys.robot_reset(ROBOT), req, ResetReply, 30.0)
        assert (reply.robot, reply.scene, reply.seed) == (ROBOT, "block_picking", 1)
        assert "red_block" in reply.objects and reply.time_limit_s > 0
        goal = SkillGoal(goal_id="g1", skill="locate", params={"object": "red_block"}, task_id="t1")
        await executor.publish(keys.skill_goal(ROBOT), goal)
        await eventually(lambda: probe.of(SkillResult, keys.skill_result(ROBOT)), 60.0, "the locate's result")
        [result] = probe.of(SkillResult, keys.skill_result(ROBOT))
        assert (result.goal_id, result.skill, result.status) == ("g1", "locate", "succeeded"), result.reason
        assert len(result.data["position"]) == 3
        assert any(info.scene == "block_picking" and info.seed == 1 for info in probe.of(RobotInfo))
        assert probe.of(RobotState, keys.robot_state(ROBOT))
        assert any(o.name == "red_block" for s in probe.of(SceneMetadata) for o in s.objects)
    finally:
        await executor.close()


async def test_a_scene_it_does_not_have_is_refused_with_the_reason(robot_sim: RobotSim, hub: MemoryHub) -> None:
    executor = MemoryBus(hub, "executor")
    try:
        with pytest.raises(RemoteError, match="no_such_scene"):
            await executor.query(
                keys.robot_reset(ROBOT), ResetRequest(scene=SceneSpec(name="no_such_scene")), ResetReply, 30.0
            )
    finally:
        await executor.close()
