"""pen_reorienting: the pen's perceived long axis, the upright-in-holder predicate, and place_upright."""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest

from sim import SkillRefused, skill_specs
from sim.scenes.pen_reorienting import HOLDER, PEN, UPRIGHT_TOL
from tests.sim.scripts import SCRIPTS
from tests.sim.util import cancel_after, step

SCENE = "pen_reorienting"
HALF_LEN = PEN.half_size[0]


def _quat_x_to(axis: np.ndarray) -> np.ndarray:
    """Quaternion turning body x onto the unit vector axis."""
    v = np.cross([1.0, 0.0, 0.0], axis)
    q = np.array([1.0, 0.0, 0.0, 0.0])
    if np.linalg.norm(v) > 1e-9:
        mujoco.mju_axisAngle2Quat(q, v / np.linalg.norm(v), math.atan2(np.linalg.norm(v), axis[0]))
    return q


def _stand(bs, foot: np.ndarray, tilt_deg: float, toward: float = 0.0, settle: int = 0) -> dict:
    """Put the pen with its lower end's centre at foot, its axis tilt_deg from vertical toward yaw `toward`."""
    t = math.radians(tilt_deg)
    axis = np.array([math.sin(t) * math.cos(toward), math.sin(t) * math.sin(toward), math.cos(t)])
    lift = np.array([0.0, 0.0, PEN.half_size[1] * math.sin(t)])  # the end face's low edge just clear below
    bs.world.set_free_pose("pen", foot + lift + HALF_LEN * axis, _quat_x_to(axis))
    for _ in range(settle):
        bs.tick()
    return bs.scene.check(bs.world)


def _holder_floor(bs) -> np.ndarray:
    return bs.world.object_pos("pen_holder") + np.array([0.0, 0.0, HOLDER.floor + 0.001])


def test_seeded_poses_are_deterministic(bs) -> None:
    poses = []
    for seed in (4, 4, 5):
        bs.reset(SCENE, seed)
        poses.append(np.concatenate([bs.world.object_pos("pen"), bs.world.object_quat("pen")]))
    assert np.array_equal(poses[0], poses[1])
    assert not np.allclose(poses[0], poses[2])


@pytest.mark.parametrize("seed", [0, 3, 8])
def test_perception_finds_the_pens_long_axis(bs, seed: int) -> None:
    bs.reset(SCENE, seed)
    assert bs.run_skill("locate", {"object": "pen"}).status == "succeeded"
    b = bs.beliefs["pen"]
    R = bs.world.object_xmat("pen")
    true_axis = math.atan2(R[1, 0], R[0, 0])
    seen = b.long_axis()
    assert seen is not None
    assert abs((seen - true_axis + math.pi / 2) % math.pi - math.pi / 2) < math.radians(3)
    assert max(b.extent) == pytest.approx(2 * HALF_LEN, abs=0.01)
    assert np.linalg.norm(np.array(b.position) - bs.world.object_pos("pen")) < 0.004


def test_not_done_at_start(bs) -> None:
    for seed in range(5):
        bs.reset(SCENE, seed)
        r = bs.scene.check(bs.world)
        assert not r.ok and "not inside pen_holder" in r.reason


def test_upright_in_the_holder_counts_even_leaning(bs) -> None:
    bs.reset(SCENE, 1)
    r = _stand(bs, _holder_floor(bs), 0.0, settle=40)
    assert r.ok, r.reason
    assert r.details["tilt_deg"] < 1.0
    bs.reset(SCENE, 1)
    r = _stand(bs, _holder_floor(bs), 14.0, toward=0.3, settle=100)  # past its 9° tipping point: onto the rim
    assert r.ok, r.reason
    assert 5.0 < r.details["tilt_deg"] < math.degrees(UPRIGHT_TOL)


def test_upright_beside_the_holder_does_not_count(bs) -> None:
    bs.reset(SCENE, 2)
    foot = bs.world.object_pos("pen_holder") + np.array([0.0, -0.08, 0.0])
    r = _stand(bs, foot, 0.0, settle=40)
    assert not r.ok and "not inside pen_holder" in r.reason
    assert r.details["tilt_deg"] < 1.0


def test_lying_across_the_holder_does_not_count(bs) -> None:
    bs.reset(SCENE, 2)
    top = bs.world.object_pos("pen_holder") + np.array([0.0, 0.0, HOLDER.height + PEN.half_size[2] + 0.002])
    bs.world.set_free_pose("pen", top, np.array([1.0, 0.0, 0.0, 0.0]))
    for _ in range(40):
        bs.tick()
    r = bs.scene.check(bs.world)
    assert not r.ok and r.details["tilt_deg"] > 80


def test_leaning_too_far_does_not_count(bs) -> None:
    # Foot in the cup, 40° over (a state, not physics): past the steepest lean the cup allows at rest.
    bs.reset(SCENE, 2)
    r = _stand(bs, _holder_floor(bs) + np.array([0.0, 0.0, 0.01]), 40.0)
    assert not r.ok and "leans 40 deg" in r.reason


def test_propped_against_the_holder_does_not_count(bs) -> None:
    # Dropped steeply onto the rim, the pen slides off and rests against the holder, one end on the table.
    bs.reset(SCENE, 2)
    R = bs.world.object_xmat("pen_holder")
    foot = bs.world.object_pos("pen_holder") + np.array([0.0, 0.0, HOLDER.height + 0.01])
    r = _stand(bs, foot, 45.0, toward=math.atan2(R[1, 0], R[0, 0]), settle=250)
    assert bs.world.object_speed("pen") < 0.01
    assert not r.ok and "not inside pen_holder" in r.reason and r.details["tilt_deg"] > 45


def test_the_scripted_episode_stands_it_up(bs) -> None:
    bs.reset(SCENE, 6)
    for name, params in SCRIPTS[SCENE]:
        out = step(bs, name, params)
        assert out.status == "succeeded", (name, out.reason)
    assert bs.success()["success"] is True
    assert bs.world.holding() is None
    r = bs.scene.check(bs.world)
    assert r.ok and r.details["tilt_deg"] < 10.0
    # Released with its lower end on the holder's floor, near its centre.
    assert np.all(np.abs(r.details["end_offset"][:2]) < 0.008)
    assert r.details["end_offset"][2] == pytest.approx(HOLDER.floor, abs=0.003)


def test_place_upright_is_registered() -> None:
    spec = {s.name: s for s in skill_specs()}["place_upright"]
    assert spec.description
    assert [(p.name, p.type, p.required) for p in spec.params] == [
        ("object", "object", True),
        ("container", "object", True),
    ]


def _holding_pen(bs, seed: int = 0) -> None:
    bs.reset(SCENE, seed)
    for name, params in SCRIPTS[SCENE][:4]:
        assert bs.run_skill(name, params).status == "succeeded", name


def test_place_upright_refuses_with_reasons(bs) -> None:
    bs.reset(SCENE, 0)
    assert bs.run_skill("locate", {"object": "pen_holder"}).status == "succeeded"
    with pytest.raises(SkillRefused, match="not holding pen"):
        bs.start_skill("place_upright", {"object": "pen", "container": "pen_holder"})
    with pytest.raises(SkillRefused, match="needs parameter 'container'"):
        bs.start_skill("place_upright", {"object": "pen"})
    with pytest.raises(SkillRefused, match="unknown object 'mug'"):
        bs.start_skill("place_upright", {"object": "pen", "container": "mug"})
    _holding_pen(bs)
    with pytest.raises(SkillRefused, match="not a container"):
        bs.start_skill("place_upright", {"object": "pen", "container": "pen"})
    bs.beliefs["pen_holder"].position[0] = 0.62  # as if seen beyond the workspace
    with pytest.raises(SkillRefused, match="outside the workspace"):
        bs.start_skill("place_upright", {"object": "pen", "container": "pen_holder"})
    assert bs.active_skill is None and bs.world.holding() == "pen"


def test_place_upright_refuses_without_a_long_axis_or_room(bs) -> None:
    # A cube-ish toy has no long axis to stand on.
    bs.reset("toy_storing", 0)
    for name, params in SCRIPTS["toy_storing"][:4]:
        assert bs.run_skill(name, params).status == "succeeded"
    with pytest.raises(SkillRefused, match="no long axis"):
        bs.start_skill("place_upright", {"object": "toy", "container": "storage_box"})
    # A 12 cm shoe held at its middle cannot reach the floor of a 6 cm deep box with the fingers over the rim.
    bs.reset("shoes_packing", 0)
    for name, params in SCRIPTS["shoes_packing"][:5]:
        assert bs.run_skill(name, params).status == "succeeded"
    with pytest.raises(SkillRefused, match="too deep"):
        bs.start_skill("place_upright", {"object": "left_shoe", "container": "shoebox"})


def test_place_upright_is_preemptible(bs) -> None:
    _holding_pen(bs, 2)
    cancel_after(bs, "place_upright", {"object": "pen", "container": "pen_holder"}, 60)
    assert bs.world.holding() == "pen"  # cancelled mid-turn: still held
    q = bs.world.arm_q()
    for _ in range(25):
        bs.tick()
    assert np.max(np.abs(bs.world.arm_q() - q)) < 0.02
