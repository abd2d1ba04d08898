"""What robot-sim publishes for Foxglove, checked against Foxglove's published JSON schemas: the arm's frames, the
perceived objects as named boxes (robot keys), the true shapes (simulator keys), the camera's frames, calibration
and pose. The checker itself refuses messages that break a schema, and every Foxglove model has its schema here."""

from __future__ import annotations

import json
from collections.abc import AsyncIterator

import pytest

from services.robot_sim.core import RobotSim
from shared.arm.frames import LINKS, TOOL
from shared.bus import MemoryBus, MemoryHub, Role, keys
from shared.messages import (
    BeginTask,
    FrameTransform,
    SceneMetadata,
    SceneSpec,
    SceneUpdate,
    SetupReply,
    SetupRequest,
    SimTruth,
    TaskBegun,
    message_types,
)
from tests.foxglove import problems, vendored
from tests.services.test_robot_sim import running_robot_sim
from tests.services.util import ROBOT, BrainSkills, Probe, eventually

FOXGLOVE = sorted(name for name in message_types() if name.startswith("foxglove."))


def test_every_foxglove_model_has_foxgloves_schema_here() -> None:
    assert vendored() == FOXGLOVE
    assert set(FOXGLOVE) >= {"foxglove.FrameTransform", "foxglove.SceneUpdate", "foxglove.Log"}


def test_the_check_refuses_what_breaks_a_schema() -> None:
    good = {
        "timestamp": {"sec": 1, "nsec": 2},
        "parent_frame_id": "world",
        "child_frame_id": "base",
        "translation": {"x": 0, "y": 0, "z": 0},
        "rotation": {"x": 0, "y": 0, "z": 0, "w": 1},
    }
    assert problems("foxglove.FrameTransform", good) == []
    assert problems("foxglove.FrameTransform", {k: v for k, v in good.items() if k != "rotation"})
    assert problems("foxglove.FrameTransform", {**good, "timestamp": {"sec": -1, "nsec": 0}})
    log = {"timestamp": {"sec": 1, "nsec": 0}, "level": 2, "message": "m", "name": "n", "file": "f", "line": 1}
    assert problems("foxglove.Log", log) == []
    assert problems("foxglove.Log", {**log, "level": 7})
    assert problems("foxglove.SceneUpdate", {"deletions": [], "entities": [{"id": "red_block"}]})


@pytest.fixture
async def robot_sim(hub: MemoryHub) -> AsyncIterator[RobotSim]:
    async with running_robot_sim(hub, camera_hz=5.0) as sim:
        yield sim


@pytest.mark.sim
@pytest.mark.timeout(120)
async def test_a_pick_in_3d_conforms_to_foxgloves_schemas(robot_sim: RobotSim, hub: MemoryHub, probe: Probe) -> None:
    gateway, brain = MemoryBus(hub, "gateway", role=Role.OBSERVER), MemoryBus(hub, "executor")
    try:
        setup = SetupRequest(task_id="t1", scene=SceneSpec(name="block_picking", seed=1))
        await gateway.query(keys.sim_setup(ROBOT), setup, SetupReply, 30.0)
        await brain.query(keys.robot_begin(ROBOT), BeginTask(task_id="t1"), TaskBegun, 30.0)
        skills = BrainSkills(brain, ROBOT)
        for skill in ["locate", "move_above", "grasp", "lift"]:
            result = await skills.run(skill, {} if skill == "lift" else {"object": "red_block"})
            assert result.status == "succeeded", result.reason
        await eventually(lambda: probe.of(SceneUpdate, keys.sim_truth_3d(ROBOT)), 10.0, "the truth in 3-D")
        # The camera's calibration and pose come every few seconds of wall time (robot-sim's info loop): a pick run
        # faster than that, after the first ones went by before the probe listened, has not seen them yet.
        for key in (keys.camera_calibration(ROBOT), keys.camera_transform(ROBOT)):
            await eventually(lambda k=key: any(e.key == k for e in probe.samples), 30.0, key)
    finally:
        await gateway.close()
        await brain.close()

    # Every Foxglove message, whatever its key, conforms to Foxglove's own schema.
    checked: dict[str, int] = {}
    for env in probe.samples:
        name = env.meta.schema.partition("/")[0] if env.meta else ""
        if name.startswith("foxglove."):
            assert problems(name, json.loads(env.payload)) == [], (env.key, name)
            checked[env.key] = checked.get(env.key, 0) + 1
    assert set(checked) >= {
        keys.robot_transforms(ROBOT),
        keys.perception_scene_3d(ROBOT),
        keys.sim_truth_3d(ROBOT),
        keys.camera_rgb(ROBOT),
        keys.camera_depth(ROBOT),
        keys.camera_calibration(ROBOT),
        keys.camera_transform(ROBOT),
    }

    # The arm: one transform per link and the tool at each publication, chained from the world. (The probe may
    # have come in the middle of the first publication: from the first base on.)
    children = [f.child_frame_id for f in probe.of(FrameTransform, keys.robot_transforms(ROBOT))]
    children = children[children.index(LINKS[0]) :]
    whole = len(children) // (len(LINKS) + 1)
    assert whole > 10 and children[: whole * (len(LINKS) + 1)] == [*LINKS, TOOL] * whole

    # Perceived (robot key): a named box for each object perception reported in the same tick (sent just before).
    pairs: list[tuple[SceneMetadata, SceneUpdate]] = []
    scene: SceneMetadata | None = None
    for env in probe.samples:
        if env.key == keys.perception_scene(ROBOT):
            scene = env.decode(SceneMetadata)
        elif env.key == keys.perception_scene_3d(ROBOT) and scene is not None:
            pairs.append((scene, env.decode(SceneUpdate)))
    assert pairs and all(u.deletions[0].type == 1 for _, u in pairs)  # each update replaces the last
    seen, last = next(p for p in reversed(pairs) if p[0].objects)
    assert [e.id for e in last.entities] == [o.name for o in seen.objects]
    for obj, entity in zip(seen.objects, last.entities, strict=True):
        assert entity.texts[0].text == obj.name and entity.frame_id == "world"
        cube = entity.cubes[0]
        assert (cube.pose.position.x, cube.pose.position.y, cube.pose.position.z) == pytest.approx(obj.position)
        if obj.extent is not None:
            assert (cube.size.x, cube.size.y, cube.size.z) == pytest.approx([2 * h for h in obj.extent])

    # Truth (simulator key): each true pose drawn where SimTruth of the same tick (sent just before) says it is.
    truths: list[tuple[SimTruth, SceneUpdate]] = []
    truth: SimTruth | None = None
    for env in probe.samples:
        if env.key == keys.sim_truth(ROBOT):
            truth = env.decode(SimTruth)
        elif env.key == keys.sim_truth_3d(ROBOT) and truth is not None:
            truths.append((truth, env.decode(SceneUpdate)))
    truth, update = truths[-1]
    red = next(o for o in truth.objects if o.name == "red_block")
    cube = next(e for e in update.entities if e.id == "red_block").cubes[0]
    assert (cube.pose.position.x, cube.pose.position.y, cube.pose.position.z) == pytest.approx(red.pos)
    assert (cube.size.x, cube.size.y, cube.size.z) == pytest.approx((0.04, 0.04, 0.04))
    assert red.pos[2] > 0.06  # lifted: the true box is off the table
    assert {e.id for e in update.entities} == {o.name for o in truth.objects}
