"""Brainstem API contract: refusals, cancellation, state, rendering, perception."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from shared.messages import ParamSpec
from sim import SimBrainstem, SkillRefused, UnknownScene, skill_specs


def test_unknown_scene_lists_known(bs) -> None:
    with pytest.raises(UnknownScene, match="block_picking"):
        bs.reset("no_such_scene", 0)
    assert "block_picking" in bs.scenes


def test_reset_info(bs) -> None:
    info = bs.reset("block_picking", 4)
    assert info["name"] == "block_picking" and info["seed"] == 4
    assert {o["name"] for o in info["objects"]} == {"red_block", "green_block", "blue_block"}
    assert {o["colour"] for o in info["objects"]} == {"red", "green", "blue"}
    assert info["time_limit"] > 0
    json.dumps(info)


@pytest.mark.parametrize(
    "name, params, expect",
    [
        ("fly", {}, "unknown skill 'fly'"),
        ("locate", {"object": "purple_block"}, "unknown object 'purple_block'"),
        ("locate", {}, "needs parameter 'object'"),
        ("move_to", {"x": math.nan, "y": 0.5, "z": 0.2}, "finite"),
        ("move_to", {"x": 0.1, "y": math.inf, "z": 0.2}, "finite"),
        ("move_to", {"x": "left", "y": 0.5, "z": 0.2}, "must be a number"),
        ("move_to", {"x": 2.0, "y": 0.5, "z": 0.2}, "outside the workspace"),
        ("move_to", {"x": 0.1, "y": 0.5, "z": -0.1}, "outside the workspace"),
        ("move_to", {"x": 0.54, "y": 0.6, "z": 0.05}, "out of reach"),
        ("lift", {"height": 5.0}, "out of range"),
        ("lift", {"speed": 1.0}, "unknown parameter"),
        ("move_above", {"object": "red_block"}, "call locate('red_block') first"),
        ("grasp", {"object": "green_block"}, "call locate('green_block') first"),
    ],
)
def test_refused_parameters(bs, name: str, params: dict, expect: str) -> None:
    bs.reset("block_picking", 0)
    before = bs.state()["joint_positions"]
    with pytest.raises(SkillRefused) as exc:
        bs.start_skill(name, params)
    assert expect in exc.value.reason
    assert bs.active_skill is None
    # The sim keeps working after a refusal.
    bs.tick()
    assert np.allclose(bs.state()["joint_positions"], before, atol=1e-3)
    assert bs.run_skill("move_to", {"x": 0.1, "y": 0.5, "z": 0.25}).status == "succeeded"


def test_second_skill_refused_while_one_runs(bs) -> None:
    bs.reset("block_picking", 0)
    bs.start_skill("home")
    with pytest.raises(SkillRefused, match="still running"):
        bs.start_skill("home")
    bs.cancel_skill()


def test_cancel_mid_motion_stops_arm(bs) -> None:
    bs.reset("block_picking", 0)
    bs.start_skill("move_to", {"x": 0.3, "y": 0.55, "z": 0.2})
    for _ in range(25):
        assert bs.tick() is None
    assert max(abs(v) for v in bs.state()["joint_velocities"]) > 0.3  # really moving
    out = bs.cancel_skill()
    assert out is not None and out.status == "cancelled" and out.name == "move_to"
    tcp = np.array(bs.state()["tcp_position"])
    ticks = [bs.tick() for _ in range(25)]
    assert all(t is None for t in ticks)
    s = bs.state()
    assert s["active_skill"] is None
    assert max(abs(v) for v in s["joint_velocities"]) < 0.01
    assert np.linalg.norm(np.array(s["tcp_position"]) - tcp) < 0.01  # stopped where it was
    assert bs.cancel_skill() is None


def test_idle_tick_holds_pose(bs) -> None:
    bs.reset("block_picking", 0)
    q0 = np.array(bs.state()["joint_positions"])
    t0 = bs.state()["time"]
    for _ in range(50):
        assert bs.tick() is None
    s = bs.state()
    assert s["time"] == pytest.approx(t0 + 50 * bs.control_dt)
    assert np.allclose(s["joint_positions"], q0, atol=1e-3)


def test_state_is_json_and_complete(bs) -> None:
    bs.reset("block_picking", 0)
    s = bs.state()
    json.dumps(s)
    assert len(s["joint_positions"]) == 6 and len(s["tcp_position"]) == 3
    assert s["gripper_opening"] == pytest.approx(0.09, abs=1e-3)
    assert set(s["objects"]) == {"red_block", "green_block", "blue_block"}
    assert len(s["objects"]["red_block"]["quat"]) == 4
    assert s["holding"] is None
    json.dumps(bs.success())


def test_skill_specs_describe_every_skill() -> None:
    specs = {s.name: s for s in skill_specs()}
    for name in (
        "locate",
        "move_above",
        "move_to",
        "grasp",
        "release",
        "lift",
        "open_gripper",
        "close_gripper",
        "home",
    ):
        assert name in specs and specs[name].description
    assert "evaluate" not in specs  # success is the referee's to judge, never a skill the brain calls
    assert specs["lift"].params[0] == ParamSpec(
        name="height", type="float", required=False, default=0.15, description="rise (m)"
    )
    json.dumps([s.model_dump() for s in specs.values()])


def test_render_and_jpeg(bs) -> None:
    bs.reset("block_picking", 0)
    rgb, depth = bs.render()
    assert rgb.shape == (240, 320, 3) and rgb.dtype == np.uint8
    assert depth.shape == (240, 320) and depth.dtype == np.float32
    # The camera is 1 m above the table top.
    assert 0.9 < float(np.median(depth)) < 1.1
    jpg = SimBrainstem.jpeg(rgb)
    assert jpg[:2] == b"\xff\xd8"


def test_perception_error_within_bound(bs) -> None:
    # Clean frames: top-face centroid from segmentation + depth lands within 5 mm of the truth
    # (measured ~1.3 mm worst case); yaw within 8° (measured ~4°).
    for seed in range(5):
        bs.reset("block_picking", seed)
        seen = {o["name"]: o for o in bs.perceive()}
        assert set(seen) == {"red_block", "green_block", "blue_block"}
        for name, o in seen.items():
            truth = np.array(bs.state()["objects"][name]["position"])
            assert np.linalg.norm(np.array(o["position"]) - truth) < 0.005
            qw, qz = bs.state()["objects"][name]["quat"][0], bs.state()["objects"][name]["quat"][3]
            yaw = 2 * math.atan2(qz, qw)
            err = (o["yaw"] - yaw + math.pi / 4) % (math.pi / 2) - math.pi / 4
            assert abs(err) < math.radians(8)
            assert o["pixels"] > 50


def test_locate_fails_when_hidden(bs) -> None:
    bs.reset("block_picking", 0)
    w = bs.world
    a = w.obj_qadr["blue_block"]
    w.data.qpos[a : a + 3] = [0.0, 0.5, -0.5]  # under the table: no pixel can see it
    w.data.qvel[:] = 0.0
    import mujoco

    mujoco.mj_forward(w.model, w.data)
    out = bs.run_skill("locate", {"object": "blue_block"})
    assert out.status == "failed" and "not visible" in out.reason
    assert "blue_block" not in bs.beliefs


def test_perceive_takes_a_rendered_frame_as_it_is(bs) -> None:
    bs.reset("block_picking", 2)
    frames = bs.render()
    assert bs.perceive(frames) == bs.perceive()  # the same frame, one render fewer
