"""The manipulation skills: registry, refusals with reasons, preemption, and what each really does."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sim import SkillRefused, skill_specs
from sim.anomalies.objects import move_entity
from tests.sim.scripts import SCRIPTS
from tests.sim.util import assert_arm_stops, cancel_after, referee

NEW = ("place_on", "place_in", "push", "press", "insert", "rotate", "tilt")


def test_new_skills_registered_with_typed_parameters() -> None:
    specs = {s.name: s for s in skill_specs()}
    for name in NEW:
        assert specs[name].description
        for p in specs[name].params:
            assert p.type in ("object", "str", "float", "int", "bool") and isinstance(p.description, str)
    assert [p.name for p in specs["place_in"].params] == ["object", "container", "dx", "dy"]


def _holding_red(bs) -> None:
    bs.reset("block_stacking", 0)
    for name, params in SCRIPTS["block_stacking"][:5]:
        assert bs.run_skill(name, params).status == "succeeded"


@pytest.mark.parametrize(
    "scene, name, params, expect",
    [
        ("block_stacking", "place_on", {"object": "red_block", "target": "blue_block"}, "not holding red_block"),
        ("block_stacking", "place_on", {"object": "red_block", "target": "purple"}, "unknown object 'purple'"),
        ("block_stacking", "push", {"object": "red_block", "dx": math.nan, "dy": 0.0}, "finite"),
        ("block_stacking", "push", {"object": "red_block", "dx": 0.0, "dy": 0.0}, "out of range"),
        ("block_stacking", "push", {"object": "red_block", "dx": 0.1}, "call locate('red_block') first"),
        ("block_stacking", "rotate", {"angle": 7.0}, "out of range"),
        ("block_stacking", "tilt", {}, "needs parameter 'angle'"),
        ("block_stacking", "insert", {"object": "red_block"}, "not holding red_block"),
        ("button_pressing", "press", {"object": "button", "depth": 0.2}, "out of range"),
        ("button_pressing", "grasp", {"object": "button"}, "not graspable"),
        ("drawer_closing", "push", {"object": "drawer", "dx": 2.0, "dy": 0.0}, "out of range"),
    ],
)
def test_refusals_have_reasons(bs, scene: str, name: str, params: dict, expect: str) -> None:
    bs.reset(scene, 0)
    with pytest.raises(SkillRefused) as exc:
        bs.start_skill(name, params)
    assert expect in exc.value.reason
    assert bs.active_skill is None


def test_place_in_refuses_a_non_container(bs) -> None:
    _holding_red(bs)
    with pytest.raises(SkillRefused, match="not a container"):
        bs.start_skill("place_in", {"object": "red_block", "container": "blue_block"})


def test_push_far_out_of_reach_refused(bs) -> None:
    bs.reset("drawer_closing", 0)
    assert bs.run_skill("locate", {"object": "drawer"}).status == "succeeded"
    b = bs.beliefs["drawer"]
    b.position[0] += 0.35 - b.position[0]  # as if it had been seen at x = 0.35 m
    b.bbox = [0.31, b.bbox[1], 0.39, b.bbox[3]]
    with pytest.raises(SkillRefused, match="outside the workspace"):
        bs.start_skill("push", {"object": "drawer", "dx": 0.3, "dy": 0.0})


def test_push_is_preemptible(bs) -> None:
    bs.reset("drawer_closing", 1)
    q0 = bs.world.joint_pos("drawer_joint")
    assert bs.run_skill("locate", {"object": "drawer"}).status == "succeeded"
    cancel_after(bs, "push", {"object": "drawer", "dy": 0.2}, 60)
    assert_arm_stops(bs)
    assert bs.world.joint_pos("drawer_joint") == pytest.approx(q0, abs=0.01)  # not closed yet


def test_place_on_fails_without_support(bs) -> None:
    _holding_red(bs)
    # The base block is taken away after it was seen: lowering meets nothing and keeps holding.
    w = bs.world
    a = w.obj_qadr["blue_block"]
    w.data.qpos[a : a + 3] = [0.4, 0.2, 0.02]
    out = bs.run_skill("place_on", {"object": "red_block", "target": "blue_block"})
    assert out.status == "failed" and "no support" in out.reason
    assert bs.state()["holding"] == "red_block"


def test_insert_stops_on_contact(bs) -> None:
    _holding_red(bs)
    z_table_contact = 0.04 + bs.grasped.tcp_above_centre - 0.02  # tcp when the block meets the table
    x, y, _ = bs.world.tcp_pos()
    assert bs.run_skill("move_to", {"x": x, "y": y, "z": 0.1}).status == "succeeded"
    out = bs.run_skill("insert", {"object": "red_block", "depth": 0.08, "force": 5.0})
    assert out.status == "succeeded" and out.data["stopped_by"] == "force"
    assert bs.world.tcp_pos()[2] == pytest.approx(z_table_contact, abs=0.006)
    assert bs.state()["holding"] == "red_block"


def test_rotate_and_tilt(bs) -> None:
    _holding_red(bs)
    w = bs.world
    yaw0 = math.atan2(w.tcp_mat()[1, 0], w.tcp_mat()[0, 0])
    p0 = w.tcp_pos()
    assert bs.run_skill("rotate", {"angle": 0.5}).status == "succeeded"
    yaw1 = math.atan2(w.tcp_mat()[1, 0], w.tcp_mat()[0, 0])
    assert (yaw1 - yaw0 - 0.5 + math.pi) % (2 * math.pi) - math.pi == pytest.approx(0.0, abs=0.02)
    assert np.linalg.norm(w.tcp_pos() - p0) < 0.006
    assert bs.run_skill("tilt", {"angle": 1.0}).status == "succeeded"
    tool_z = w.tcp_mat()[:, 2]
    assert math.acos(-tool_z[2]) == pytest.approx(1.0, abs=0.03)  # tool axis 1 rad off vertical
    assert np.linalg.norm(w.tcp_pos() - p0) < 0.008
    assert bs.state()["holding"] == "red_block"
    assert bs.run_skill("tilt", {"angle": -1.0}).status == "succeeded"
    assert -w.tcp_mat()[2, 2] > 0.999


def test_press_reports_depth(bs) -> None:
    bs.reset("button_pressing", 4)
    assert bs.run_skill("locate", {"object": "button"}).status == "succeeded"
    out = bs.run_skill("press", {"object": "button", "depth": 0.006})
    assert out.status == "succeeded" and out.data["pressed_depth"] == pytest.approx(0.006, abs=0.002)
    assert bs.scene.max_depth == pytest.approx(0.006, abs=0.002)
    assert referee(bs, 0.5).status == "failed"  # not past 2/3 of the travel


def test_press_where_the_button_no_longer_is_fails_for_feeling_nothing(bs) -> None:
    bs.reset("button_pressing", 4)
    assert bs.run_skill("locate", {"object": "button"}).status == "succeeded"
    move_entity(bs, "button", bs.world.object_pos("button")[:2] + np.array([0.06, 0.0]))  # since it was located
    out = bs.run_skill("press", {"object": "button"})
    assert out.status == "failed" and "pressed nothing" in out.reason, out.reason
    assert bs.scene.max_depth == pytest.approx(0.0, abs=0.001)
    assert bs.run_skill("home", {}).status == "succeeded"  # out of the camera's way, as a replan begins
    assert bs.run_skill("locate", {"object": "button"}).status == "succeeded"  # where it is now: pressed there
    assert bs.run_skill("press", {"object": "button"}).status == "succeeded"


def test_place_at_sets_the_held_object_down_standing_where_asked(bs) -> None:
    bs.reset("trash_sorting", 2)
    for name, params in (("locate", {"object": "can_1"}), ("grasp", {"object": "can_1"}), ("lift", {})):
        assert bs.run_skill(name, params).status == "succeeded"
    r = bs.run_skill("place_at", {"object": "can_1", "x": 0.25, "y": 0.45})
    assert r.status == "succeeded", r.reason
    assert r.data["placed"] == "can_1" and bs.world.welded is None
    for _ in range(100):
        bs.tick()
    w = bs.world
    pos = w.data.xpos[w.model.body("can_1").id]
    assert np.hypot(pos[0] - 0.25, pos[1] - 0.45) < 0.01 and abs(pos[2] - 0.035) < 0.003  # standing, not lying
    _, _, status = bs.gripper_signals()
    assert status != "object_detected"
    with pytest.raises(SkillRefused, match="not holding"):
        bs.start_skill("place_at", {"object": "can_1", "x": 0.25, "y": 0.45})
