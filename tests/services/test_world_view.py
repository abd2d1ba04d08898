"""The executor's world view: predicates over what the robot's messages say, and what each locate learnt."""

from __future__ import annotations

from services.executor.postconditions import Grip
from services.executor.world import MIN_VISIBLE_FRACTION, Beliefs, scene_view, world_view
from shared.messages import PerceivedObject, RobotState, SceneMetadata, SkillResult
from shared.program import evaluate
from tests.shared.test_predicates import cond


def test_a_scene_view_from_bus_messages() -> None:
    scene = SceneMetadata(
        robot="r1",
        sim_time=1.0,
        objects=[PerceivedObject(name="red_block", position=(0.5, 0.1, 0.02), pixels=120)],
    )
    state = RobotState(robot="r1", sim_time=1.0, joints=[0.0] * 6, gripper=0.09, tcp=(0.4, 0.0, 0.3))
    view = scene_view(scene, state, expected={"red_block": (0.5, 0.1, 0.02)})
    assert view.positions == {"red_block": (0.5, 0.1, 0.02)}
    assert (view.holding, view.gripper) == (None, 0.09)
    assert evaluate(cond('visible("red_block") and not moved("red_block") and gripper_open()'), view) is True
    assert scene_view(scene).gripper is None


def _scene(t: float, **objects: tuple[tuple[float, float, float], int]) -> SceneMetadata:
    seen = [PerceivedObject(name=n, position=p, pixels=px) for n, (p, px) in objects.items()]
    return SceneMetadata(robot="r1", sim_time=t, objects=seen)


def _located(position: tuple[float, float, float], pixels: int) -> SkillResult:
    return SkillResult(
        goal_id="g", skill="locate", status="succeeded", data={"position": list(position), "pixels": pixels}
    )


def test_a_locate_is_remembered_with_what_else_was_where() -> None:
    beliefs = Beliefs()
    before = _scene(1.0, red_block=((0.5, 0.1, 0.02), 100), blue_block=((0.4, 0.2, 0.02), 80))
    beliefs.learn("locate", {"object": "red_block"}, _located((0.51, 0.1, 0.02), 120), 1.5, before)
    found = beliefs.located["red_block"]
    assert (found.position, found.pixels, found.at) == ((0.51, 0.1, 0.02), 120, 1.5)
    # the locate is newer than the scene metadata: its position is the one trusted for red_block
    assert found.scene == {"blue_block": (0.4, 0.2, 0.02), "red_block": (0.51, 0.1, 0.02)}
    assert beliefs.expected() == {"red_block": (0.51, 0.1, 0.02)}
    assert beliefs.located_scene() == {"red_block": found.scene}


def test_only_a_successful_locate_with_a_position_teaches_anything() -> None:
    beliefs = Beliefs()
    scene = _scene(1.0)
    failed = SkillResult(goal_id="g", skill="locate", status="failed", data={"position": [0.5, 0.1, 0.02]})
    beliefs.learn("locate", {"object": "red_block"}, failed, 1.0, scene)
    no_position = SkillResult(goal_id="g", skill="locate", status="succeeded")
    beliefs.learn("locate", {"object": "red_block"}, no_position, 1.0, scene)
    beliefs.learn("grasp", {"object": "red_block"}, _located((0.5, 0.1, 0.02), 100), 1.0, scene)
    assert beliefs.located == {}


def test_a_partly_hidden_object_is_not_trusted_and_a_fresher_locate_wins() -> None:
    beliefs = Beliefs()
    beliefs.learn("locate", {"object": "red_block"}, _located((0.5, 0.1, 0.02), 100), 2.0, _scene(1.0))
    state = RobotState(robot="r1", sim_time=1.0, joints=[0.0] * 6, gripper=0.02, tcp=(0.5, 0.1, 0.1))
    # perception from before the locate: the locate's position stands in for it
    assert world_view(_scene(1.9, red_block=((0.6, 0.1, 0.02), 100)), state, beliefs).positions == {
        "red_block": (0.5, 0.1, 0.02)
    }
    # later perception, with fewer than MIN_VISIBLE_FRACTION of the pixels seen at locate: unknown, not wrong
    hidden = world_view(_scene(2.1, red_block=((0.6, 0.1, 0.02), 59)), state, beliefs)
    assert hidden.positions == {} and hidden.expected == {"red_block": (0.5, 0.1, 0.02)}
    assert MIN_VISIBLE_FRACTION == 0.6
    seen = world_view(_scene(2.1, red_block=((0.6, 0.1, 0.02), 60), cup=((0.1, 0.1, 0.05), 3)), state, beliefs)
    assert seen.positions == {"red_block": (0.6, 0.1, 0.02), "cup": (0.1, 0.1, 0.05)}  # never located: trusted
    assert (seen.gripper, seen.tcp, seen.located_scene) == (0.02, (0.5, 0.1, 0.1), beliefs.located_scene())
    assert evaluate(cond('moved("red_block", 0.05)'), seen) is True


def test_holding_comes_from_the_gripper_signals_and_the_brains_own_grasp() -> None:
    """What a 2F-85 says (fingers stopped on something while closing), with what the last grasp closed on."""

    def state(status: str) -> RobotState:
        return RobotState(
            robot="r1", sim_time=1.0, joints=[0.0] * 6, gripper=0.03, gripper_status=status, tcp=(0, 0, 0)
        )  # type: ignore[arg-type]

    grip = Grip()
    assert grip.holding(state("object_detected")) is None  # no grasp: the brain does not know what it is
    grip.to_check("grasp", {"object": "red_block"})
    assert grip.holding(state("object_detected")) == "red_block"
    assert grip.holding(state("moving")) == "red_block"  # the fingers settle: the last word stands
    assert grip.holding(state("at_position")) is None  # closed all the way: nothing between them
    assert grip.holding(state("stopped_opening")) is None
    assert grip.holding(None) is None
    grip.to_check("release", {})
    assert grip.holding(state("object_detected")) is None


def test_sizes_come_from_perception_now_or_at_the_last_locate() -> None:
    beliefs = Beliefs()
    located = SkillResult(
        goal_id="g",
        skill="locate",
        status="succeeded",
        data={"position": [0.5, 0.1, 0.02], "pixels": 100, "half_extents": [0.021, 0.02, 0.02]},
    )
    beliefs.learn("locate", {"object": "red_block"}, located, 1.0, _scene(0.9))
    box = PerceivedObject(name="bin", position=(0.2, 0.4, 0.1), pixels=900, extent=(0.1, 0.08, 0.09))
    scene = SceneMetadata(robot="r1", sim_time=2.0, objects=[box])
    view = world_view(scene, None, beliefs)
    assert view.extents == {"red_block": (0.021, 0.02, 0.02), "bin": (0.1, 0.08, 0.09)}
