"""What the executor hears of its robot (services/executor/senses.py): the waits decided on simulated time."""

from __future__ import annotations

import asyncio

from services.executor.senses import Senses
from shared.bus import MemoryBus, MemoryHub, keys
from shared.messages import SceneMetadata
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
