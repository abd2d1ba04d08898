"""The composite skills (pick, pull), the wait skill and the grasp that avoids a neighbour: refusals, what
each really does to the simulated world, preemption."""

from __future__ import annotations

import math
import re

import numpy as np
import pytest

from sim import SkillRefused, skill_specs
from tests.sim.util import assert_arm_stops, cancel_after


def test_registered_with_descriptions_and_typed_parameters() -> None:
    specs = {s.name: s for s in skill_specs()}
    assert [p.name for p in specs["pick"].params] == ["object", "height"]
    assert [p.name for p in specs["pull"].params] == ["object", "dx", "dy"]
    assert [p.name for p in specs["wait"].params] == ["seconds"]
    assert all(specs[n].description for n in ("pick", "pull", "wait"))


def test_pick_locates_grasps_and_lifts_in_one_skill(bs) -> None:
    bs.reset("block_picking", 3)
    z0 = bs.world.object_pos("red_block")[2]
    out = bs.run_skill("pick", {"object": "red_block"})
    assert out.status == "succeeded", out.reason
    assert bs.world.holding() == "red_block"
    assert bs.world.object_pos("red_block")[2] > z0 + 0.1  # ground truth: really up in the air
    assert "red_block" in bs.beliefs  # it located the block itself


def test_pick_ends_with_the_failing_stage_reason(bs) -> None:
    bs.reset("block_picking", 3)
    bs.inject_now("temporary_occlusion", {"object": "red_block", "duration": 5.0})
    out = bs.run_skill("pick", {"object": "red_block"})
    assert out.status == "failed" and out.reason.startswith("pick: locate failed: object not visible")
    assert bs.world.holding() is None


@pytest.mark.parametrize(
    ("scene", "skill", "params", "expect"),
    [
        ("block_picking", "pick", {"object": "red_block", "height": 0.9}, "out of range"),
        ("drawer_closing", "pick", {"object": "drawer"}, "not graspable"),
        ("drawer_closing", "pull", {"object": "drawer", "dy": -0.05}, "call locate('drawer') first"),
        ("drawer_closing", "pull", {"object": "drawer", "dy": -0.5}, "out of range"),
        ("drawer_closing", "pull", {"object": "drawer", "dx": math.inf}, "finite"),
        ("block_picking", "wait", {"seconds": -1.0}, "out of range"),
        ("block_picking", "wait", {"seconds": 11.0}, "out of range"),
    ],
)
def test_bad_parameters_are_refused(bs, scene: str, skill: str, params: dict, expect: str) -> None:
    bs.reset(scene, 0)
    with pytest.raises(SkillRefused, match=re.escape(expect)):
        bs.run_skill(skill, params)


def test_pull_refuses_what_is_too_wide_to_pinch_and_while_holding(bs) -> None:
    bs.reset("toy_storing", 0)
    assert bs.run_skill("locate", {"object": "storage_box"}).status == "succeeded"
    with pytest.raises(SkillRefused, match="too wide to pinch"):
        bs.run_skill("pull", {"object": "storage_box", "dy": -0.05})
    bs.reset("block_picking", 0)
    assert bs.run_skill("pick", {"object": "red_block"}).status == "succeeded"
    with pytest.raises(SkillRefused, match="release it before pulling"):
        bs.run_skill("pull", {"object": "red_block", "dx": 0.05})


@pytest.mark.parametrize("seed", [0, 1])
def test_pull_opens_a_drawer_by_its_handle(bs, seed: int) -> None:
    bs.reset("drawer_closing", seed)
    q0 = bs.world.joint_pos("drawer_joint")
    assert bs.run_skill("locate", {"object": "drawer"}).status == "succeeded"
    out = bs.run_skill("pull", {"object": "drawer", "dx": 0.0, "dy": -0.05})
    assert out.status == "succeeded", out.reason
    assert bs.world.joint_pos("drawer_joint") - q0 > 0.04  # ground truth: the drawer came out
    assert out.data["held_to_the_end"] is True
    assert not bs.world.touching("drawer")  # let go and rose clear


def test_pull_is_preemptible(bs) -> None:
    bs.reset("drawer_closing", 0)
    assert bs.run_skill("locate", {"object": "drawer"}).status == "succeeded"
    cancel_after(bs, "pull", {"object": "drawer", "dy": -0.05}, 40)
    assert_arm_stops(bs)


def test_wait_holds_still_for_its_time(bs) -> None:
    bs.reset("block_picking", 0)
    t0, tcp0 = bs.world.time, np.array(bs.state()["tcp_position"])
    out = bs.run_skill("wait", {"seconds": 0.4})
    assert out.status == "succeeded"
    assert bs.world.time - t0 == pytest.approx(0.4, abs=0.03)
    assert np.linalg.norm(np.array(bs.state()["tcp_position"]) - tcp0) < 0.002


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_grasp_comes_down_across_the_side_no_neighbour_stands_on(bs, seed: int) -> None:
    bs.reset("block_picking", seed)
    assert bs.run_skill("locate", {"object": "red_block"}).status == "succeeded"
    # The obstacle appears on the finger line the fingers would come down on; a locate sees it there (the
    # arm above the block hides it later).
    label = bs.inject_now("expected_collision", {"object": "red_block"})
    assert label["applied"] and label["details"]["side"] == "finger axis", label
    assert bs.run_skill("locate", {"object": "red_block"}).status == "succeeded"
    assert bs.run_skill("move_above", {"object": "red_block"}).status == "succeeded"
    obstacle0 = bs.world.object_pos("obstacle_1").copy()
    out = bs.run_skill("grasp", {"object": "red_block"})
    assert out.status == "succeeded", out.reason
    assert out.data["avoided"] == "unknown_1"  # what perception calls it: it is no known object
    assert bs.world.holding() == "red_block"
    assert np.linalg.norm(bs.world.object_pos("obstacle_1") - obstacle0) < 0.005  # not knocked
