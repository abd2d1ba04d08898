"""What the executor hears of its robot (services/executor/senses.py): the waits decided on simulated time."""

from __future__ import annotations

import asyncio

from services.executor.senses import Senses
from shared.bus import MemoryBus, MemoryHub, keys
from shared.messages import RobotState, SceneMetadata
from tests.services.util import ROBOT


async def _scenes(bus: MemoryBus, *noise: tuple[float, float | None]) -> None:
    for t, n in noise:
        scene = SceneMetadata(robot=ROBOT, sim_time=t, objects=[], depth_noise=n)
        await bus.publish(keys.perception_scene(ROBOT), scene)


async def test_a_replan_waits_for_a_clean_view_a_while(hub: MemoryHub) -> None:
    """Before the cortex is shown the scene, a noisy camera is waited out, on the robot's clock: until a clean frame,
    or for `within_s` simulated seconds, whichever first."""
    senses = Senses(MemoryBus(hub, "executor"), ROBOT)
    senses.start()
    camera = MemoryBus(hub, "perception")
    await _scenes(camera, (1.0, 0.004))
    await asyncio.sleep(0.01)
    waiting = asyncio.create_task(senses.clean_view(2.0))
    await _scenes(camera, (1.1, 0.004), (1.2, 0.003), (1.3, 0.0003))
    assert await asyncio.wait_for(waiting, 5.0) is True and senses.scene is not None
    assert senses.scene.sim_time == 1.3

    await _scenes(camera, (1.4, 0.004))
    await asyncio.sleep(0.01)
    waiting = asyncio.create_task(senses.clean_view(0.4))
    await _scenes(camera, (1.6, 0.004), (1.8, 0.005))
    assert await asyncio.wait_for(waiting, 5.0) is False  # 0.4 s of noisy frames: the cortex sees them as they are
    assert senses.scene.sim_time == 1.8
    await _scenes(camera, (2.0, None))  # perception could not tell: nothing to wait for
    await asyncio.sleep(0.01)
    assert await asyncio.wait_for(senses.clean_view(1.0), 5.0) is True
    await camera.close()
    await senses.bus.close()


async def test_what_the_robot_said_before_the_task_began_and_comes_after_its_beginning_is_left_out(
    hub: MemoryHub,
) -> None:
    """A subscription's queue can be behind a query's reply: the last episode's state (its clock far ahead of the new
    one's) and its frames' scenes may come after TaskBegun. They are left out by the state's number (RobotState.seq)
    and the scene's lock-step point or frame number; what follows the beginning is taken."""
    senses = Senses(MemoryBus(hub, "executor"), ROBOT)
    senses.start()
    robot, camera = MemoryBus(hub, "robot-sim"), MemoryBus(hub, "perception")

    def state(t: float, seq: int, status: str = "at_position") -> RobotState:
        return RobotState(
            robot=ROBOT, sim_time=t, joints=[0.0] * 6, gripper=0.08, tcp=(0, 0, 0), seq=seq, gripper_status=status
        )  # type: ignore[arg-type]

    senses.forget(state(0.0, 100), sync=50, frame=300)
    await robot.publish(keys.robot_state(ROBOT), state(5.64, 99, "object_detected"))  # the last episode's
    await camera.publish(keys.perception_scene(ROBOT), SceneMetadata(robot=ROBOT, sim_time=5.6, objects=[], sync=49))
    # A frame taken at rest, after the last run: nobody waited on it (no lock-step point), but its number tells.
    await camera.publish(keys.perception_scene(ROBOT), SceneMetadata(robot=ROBOT, sim_time=6.1, objects=[], frame=299))
    await asyncio.sleep(0.02)
    assert senses.state is not None and (senses.state.sim_time, senses.state.seq) == (0.0, 100)
    assert senses.scene is None and senses.sim_time() == 0.0
    await senses.point(None, state(5.7, 98, "object_detected"))  # a late result's state
    assert senses.state.seq == 100
    await robot.publish(keys.robot_state(ROBOT), state(0.02, 101))
    await asyncio.sleep(0.02)
    assert senses.state.seq == 101 and senses.state.sim_time == 0.02
    await camera.publish(keys.perception_scene(ROBOT), SceneMetadata(robot=ROBOT, sim_time=0.05, objects=[], frame=300))
    await asyncio.sleep(0.02)
    assert senses.scene is not None and senses.scene.frame == 300
    for bus in (robot, camera, senses.bus):
        await bus.close()
