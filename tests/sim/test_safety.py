"""Brainstem safety: joint, speed and workspace limits on every command, the arm-table contact stop,
and the emergency stop."""

from __future__ import annotations

import numpy as np
import pytest

from shared.arm.kinematics import JOINT_SPEED_LIMIT
from sim import SkillRefused
from sim import robot_model as rm
from sim.safety import COMMAND_RATE_MARGIN, SPEED_TRIP, limit_command
from sim.world import World
from tests.sim.scripts import SCRIPTS
from tests.sim.util import JUDGE


def test_joint_limits_clip_every_command() -> None:
    w = World((), 64, 48)
    q = limit_command(w, np.full(6, 50.0), np.full(6, 49.0), 100.0)  # no rate limit at this dt
    assert np.allclose(q, w.arm_range[:, 1])
    assert q[2] == pytest.approx(3.1415)  # the elbow's narrower range


def test_commands_are_rate_limited(bs) -> None:
    bs.reset("block_picking", 0)
    w = bs.world
    goal = np.array(rm.HOME_Q) + np.array([1.0, 0, 0, 0, 0, 1.0])  # one-radian jumps (base, wrist), at once
    top = 0.0
    for _ in range(60):
        before = w.data.ctrl[w.arm_act].copy()
        bs.command_arm(goal)
        step = np.abs(w.data.ctrl[w.arm_act] - before)
        assert np.all(step <= JOINT_SPEED_LIMIT * COMMAND_RATE_MARGIN * bs.control_dt + 1e-12)
        bs.tick()
        top = max(top, float(np.max(np.abs(w.arm_qvel()))))
    # The servo overshoots a target ramping at the limit from rest, but not up to the trip speed.
    assert top < SPEED_TRIP * JOINT_SPEED_LIMIT[0] and bs.safety_stop is None
    assert np.allclose(w.data.ctrl[w.arm_act], goal)  # it gets there, just not faster


def test_overspeed_fails_the_running_skill(bs) -> None:
    bs.reset("block_picking", 0)
    w = bs.world
    bs.start_skill("move_to", {"x": 0.3, "y": 0.55, "z": 0.2})
    for _ in range(10):
        assert bs.tick() is None
    w.data.qvel[w.arm_vadr[0]] = 30.0  # a hard knock on the base joint
    out = bs.tick()
    assert out is not None and out.status == "failed"
    assert out.reason.startswith("joint speed limit exceeded: shoulder_pan_joint")
    for _ in range(40):
        bs.tick()
    assert max(abs(v) for v in bs.state()["joint_velocities"]) < 0.01  # held


def test_scripts_stay_within_the_speed_limit(bs) -> None:
    bs.reset("block_stacking", 0)
    top = 0.0
    for name, params in SCRIPTS["block_stacking"]:
        if name == JUDGE:  # the referee moves nothing
            continue
        bs.start_skill(name, params)
        while (out := bs.tick()) is None:
            top = max(top, float(np.max(np.abs(bs.world.arm_qvel()))))
        assert out.status == "succeeded"
    assert top <= JOINT_SPEED_LIMIT[0]


def test_workspace_refusal_has_a_reason(bs) -> None:
    bs.reset("block_picking", 0)
    with pytest.raises(SkillRefused, match="outside the workspace"):
        bs.start_skill("move_to", {"x": 0.2, "y": 0.5, "z": 0.005})  # fingertips into the table


def test_arm_touching_the_table_stops_the_motion(bs) -> None:
    bs.reset("block_picking", 0)
    assert bs.run_skill("move_to", {"x": 0.2, "y": 0.3, "z": 0.06}).status == "succeeded"
    out = bs.run_skill("tilt", {"angle": 1.9})  # swings the wrist and gripper down onto the table
    assert out.status == "failed" and out.reason.startswith("arm touched the table (gripper")
    q = bs.world.arm_q()
    for _ in range(25):
        assert bs.tick() is None
    assert np.allclose(bs.world.arm_q(), q, atol=0.02)  # held there, not pressed further
    # A motion away from the table is allowed: the contact persists but does not deepen.
    assert bs._guards["block_picking"].contact() is not None
    assert bs.run_skill("lift", {"height": 0.1}).status == "succeeded"
    assert bs._guards["block_picking"].contact() is None


def test_estop_halts_and_latches(bs) -> None:
    bs.reset("block_picking", 0)
    bs.start_skill("move_to", {"x": 0.3, "y": 0.55, "z": 0.2})
    for _ in range(25):
        bs.tick()
    assert max(abs(v) for v in bs.state()["joint_velocities"]) > 0.3
    out = bs.estop("operator pressed the button")
    assert out is not None and out.name == "move_to" and out.status == "failed"
    assert out.reason == "emergency stop: operator pressed the button"
    assert bs.active_skill is None and bs.state()["estop"] == "operator pressed the button"
    for _ in range(10):
        assert bs.tick() is None
    q = bs.world.arm_q()
    for _ in range(25):
        bs.tick()
    assert np.allclose(bs.world.arm_q(), q, atol=2e-3)
    assert max(abs(v) for v in bs.state()["joint_velocities"]) < 0.01
    for name, params in (("home", {}), ("locate", {"object": "red_block"}), ("fly", {})):
        with pytest.raises(SkillRefused, match="emergency stop engaged: operator pressed the button"):
            bs.start_skill(name, params)
    assert bs.release_estop() == "operator pressed the button"
    assert bs.state()["estop"] is None
    assert bs.run_skill("home").status == "succeeded"


def test_estop_keeps_a_held_object(bs) -> None:
    bs.reset("block_picking", 0)
    for name, params in SCRIPTS["block_picking"][:4]:
        assert bs.run_skill(name, params).status == "succeeded"
    assert bs.estop("test") is None  # nothing was running
    for _ in range(50):
        bs.tick()
    assert bs.state()["holding"] == "red_block" and bs.world.object_pos("red_block")[2] > 0.1
    bs.release_estop()
