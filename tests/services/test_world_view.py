"""The executor's world view: predicates over what the robot's messages say."""

from __future__ import annotations

from services.executor.world import scene_view
from shared.messages import PerceivedObject, RobotState, SceneMetadata
from shared.program import evaluate
from tests.shared.test_predicates import cond


def test_a_scene_view_from_bus_messages() -> None:
    scene = SceneMetadata(
        robot="r1",
        sim_time=1.0,
        scene="stack",
        objects=[PerceivedObject(name="red_block", position=(0.5, 0.1, 0.02), pixels=120)],
    )
    state = RobotState(robot="r1", sim_time=1.0, joints=[0.0] * 6, gripper=0.09, tcp=(0.4, 0.0, 0.3), holding=None)
    view = scene_view(scene, state, expected={"red_block": (0.5, 0.1, 0.02)})
    assert view.positions == {"red_block": (0.5, 0.1, 0.02)}
    assert (view.holding, view.gripper) == (None, 0.09)
    assert evaluate(cond('visible("red_block") and not moved("red_block") and gripper_open()'), view) is True
    assert scene_view(scene).gripper is None
