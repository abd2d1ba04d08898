"""What any brainstem provides (docs/brainstem.md), checked over the bus as the brain sees it.

Parametrized by brainstem implementation: the MuJoCo simulation here. A driver for a real UR5e joins by adding
its factory to BRAINSTEMS; everything below talks to it through the bus alone.
"""

from __future__ import annotations

import itertools
from collections.abc import AsyncIterator, Awaitable, Callable
from dataclasses import dataclass
from typing import Any, get_args

import numpy as np
import pytest

from services.robot_sim.core import RobotSim, RobotSimConfig
from shared import convert
from shared.arm.model import HOME_Q, TABLE_Z
from shared.bus import Bus, MemoryBus, MemoryHub, keys
from shared.messages import (
    BeginTask,
    CameraCalibration,
    CameraFrames,
    CaptureRequest,
    EStop,
    FrameTransform,
    GripperStatus,
    Observation,
    ObserveRequest,
    RobotInfo,
    RobotState,
    TaskBegun,
)
from shared.messages.arm import (
    PRIMITIVE_KINDS,
    ArmCancel,
    ArmGoal,
    ArmResult,
    ForceMode,
    Gripper,
    GripperActivate,
    Hold,
    MoveJ,
    MoveL,
    SpeedL,
    Stop,
)
from tests.services.util import BrainSkills, Probe, brain_perception, eventually

pytestmark = [pytest.mark.sim, pytest.mark.timeout(180)]

ROBOT = "arm-1"


@dataclass
class Brainstem:
    robot: str
    stop: Callable[[], Awaitable[None]]


async def simulated(hub: MemoryHub) -> Brainstem:
    # As fast as it can, and free-running: lock-step is the simulator's own (its tests are in test_robot_sim).
    config = RobotSimConfig(
        robot=ROBOT, width=320, height=240, realtime=False, state_hz=50.0, camera_hz=5.0, scene_hz=20.0, lockstep=False
    )
    sim = RobotSim(MemoryBus(hub, "robot-sim", role=RobotSim.ROLE), config)
    await sim.start()

    async def stop() -> None:
        await sim.stop()
        await sim.bus.close()

    return Brainstem(ROBOT, stop)


BRAINSTEMS: dict[str, Callable[[MemoryHub], Awaitable[Brainstem]]] = {"mujoco": simulated}


@pytest.fixture
def hub() -> MemoryHub:
    return MemoryHub()


@pytest.fixture(params=sorted(BRAINSTEMS))
async def arm(request: pytest.FixtureRequest, hub: MemoryHub) -> AsyncIterator[Brainstem]:
    b = await BRAINSTEMS[request.param](hub)
    yield b
    await b.stop()


@pytest.fixture
async def probe(hub: MemoryHub) -> AsyncIterator[Probe]:
    p = Probe(hub)
    yield p
    await p.bus.close()


@pytest.fixture
async def brain(hub: MemoryHub) -> AsyncIterator[Bus]:
    """The executor's bus: a brain service, so it cannot read the simulator's keys even by mistake."""
    bus = MemoryBus(hub, "executor")
    yield bus
    await bus.close()


async def _goal(brain: Bus, probe: Probe, robot: str, primitive: Any, goal: str, wait: bool = True) -> ArmResult:
    """Send one primitive as a goal; its result (wait=False: sent only, and None)."""
    await brain.publish(keys.arm_goal(robot), ArmGoal(goal_id=goal, primitive=primitive))
    if not wait:
        return None  # type: ignore[return-value]
    return await _ended(probe, robot, goal)


async def _ended(probe: Probe, robot: str, goal: str) -> ArmResult:
    key = keys.arm_result(robot)
    await eventually(lambda: any(r.goal_id == goal for r in probe.of(ArmResult, key)), 60.0, f"{goal}'s result")
    return next(r for r in probe.of(ArmResult, key) if r.goal_id == goal)


async def test_it_announces_its_primitives_and_nothing_of_a_scene(arm: Brainstem, brain: Bus, probe: Probe) -> None:
    await brain.query(keys.robot_begin(arm.robot), BeginTask(task_id="c1"), TaskBegun, 30.0)  # it announces anew
    await eventually(lambda: probe.of(RobotInfo, keys.robot_info(arm.robot)), 10.0, "its info")
    info = probe.of(RobotInfo, keys.robot_info(arm.robot))[-1]
    assert set(info.primitives) == set(PRIMITIVE_KINDS)
    # No skills (the brain's), no scene name, no object list: what is on the table the brain learns from perception.
    assert set(RobotInfo.model_fields) == {"robot", "primitives", "workspace", "clock"}
    assert info.clock == "wall"  # a real arm's; a simulator in lock-step says "lockstep"
    assert set(TaskBegun.model_fields) == {"robot", "task_id", "sim_time", "state", "frame", "sync"}


async def test_its_state_is_what_an_arm_and_a_gripper_report(arm: Brainstem, probe: Probe) -> None:
    await eventually(lambda: len(probe.of(RobotState, keys.robot_state(arm.robot))) >= 10, 30.0, "ten states")
    states = probe.of(RobotState, keys.robot_state(arm.robot))
    assert all(len(s.joints) == 6 and len(s.tcp) == 3 and s.gripper >= 0 for s in states)
    assert {s.gripper_status for s in states} <= set(get_args(GripperStatus))
    gaps = [b.sim_time - a.sim_time for a, b in itertools.pairwise(states)]
    assert max(gaps) <= 0.05 + 1e-6  # at least 20 Hz of its clock
    assert set(RobotState.model_fields) == {
        "robot", "sim_time", "joints", "gripper", "gripper_target", "gripper_status", "tcp", "skill", "velocities",
        "estop", "tcp_rotvec", "force", "safety", "seq",
    }  # fmt: skip
    seqs = [s.seq for s in states if s.seq is not None]  # a controller's counter: it only goes up
    assert all(a < b for a, b in itertools.pairwise(seqs)), seqs


async def test_its_camera_streams_aligned_frames_at_20_hz_while_a_task_runs(
    arm: Brainstem, brain: Bus, probe: Probe
) -> None:
    key = keys.camera_frames(arm.robot)
    await eventually(lambda: len(probe.of(CameraFrames, key)) >= 2, 30.0, "two frames at rest")
    rest = probe.of(CameraFrames, key)
    assert rest[1].sim_time - rest[0].sim_time <= 0.5 + 0.02 + 1e-6  # at rest: at least 2 Hz of its clock
    await brain.query(keys.robot_begin(arm.robot), BeginTask(task_id="c1"), TaskBegun, 30.0)
    since = len(probe.of(CameraFrames, key))
    await eventually(lambda: len(probe.of(CameraFrames, key)) >= since + 6, 30.0, "six frames while a task runs")
    frames = probe.of(CameraFrames, key)[since:]
    gaps = [b.sim_time - a.sim_time for a, b in itertools.pairwise(frames[1:])]  # the first may still be at rest
    # 20 Hz on average; each one on the control tick at or after it is due (the simulation's tick: 20 ms)
    assert sum(gaps) / len(gaps) <= 0.05 + 1e-3 and max(gaps) <= 0.05 + 0.02 + 1e-6
    assert [f.seq for f in frames] == sorted({f.seq for f in frames}) and all(f.sync is None for f in frames)
    rgb, depth = convert.frames_arrays(frames[-1])
    assert rgb.shape == (frames[-1].height, frames[-1].width, 3) and rgb.std() > 5  # an image, not a blank
    assert 0.3 < float(np.median(depth)) < 3.0  # the table, as a camera above it measures it
    # Each frame's instant has a state of the arm (the self-mask poses the arm's model at its joints).
    times = {s.sim_time for s in probe.of(RobotState, keys.robot_state(arm.robot))}
    assert all(f.sim_time in times for f in frames)


async def test_its_camera_gives_its_next_frame_on_request(arm: Brainstem, brain: Bus, probe: Probe) -> None:
    await eventually(lambda: probe.of(RobotState, keys.robot_state(arm.robot)), 30.0, "a state")
    frames = await brain.query(keys.camera_capture(arm.robot), CaptureRequest(), CameraFrames, 30.0)
    assert frames.sim_time >= probe.of(RobotState, keys.robot_state(arm.robot))[0].sim_time
    rgb, depth = convert.frames_arrays(frames)
    assert rgb.shape[:2] == depth.shape == (frames.height, frames.width)


async def test_every_primitive_runs_as_a_goal_with_a_result(arm: Brainstem, brain: Bus, probe: Probe) -> None:
    """Each primitive of the contract (docs/brainstem.md), in turn, from the home pose: each ends with a result that
    carries the robot's state then, and does what it says."""
    await brain.query(keys.robot_begin(arm.robot), BeginTask(task_id="c1"), TaskBegun, 30.0)
    home = await _goal(brain, probe, arm.robot, MoveJ(q=HOME_Q), "home")
    assert home.status == "arrived" and home.state is not None, home
    assert max(abs(a - b) for a, b in zip(home.state.joints, HOME_Q, strict=True)) < 0.01
    tcp, rot = np.array(home.state.tcp), home.state.tcp_rotvec
    assert rot is not None
    steps: list[tuple[str, Any]] = [
        ("activate", GripperActivate()),
        ("open", Gripper(opening=0.08)),
        ("down", MoveL(position=tuple(tcp - [0, 0, 0.1]), rotvec=rot)),
        # down to the table: it stops on the fingertips' contact, short of a goal below the table top
        ("contact", MoveL(position=tuple(tcp - [0, 0, 0.6]), rotvec=rot, speed=0.05, stop_force=5.0)),
        ("press", ForceMode(force=8.0, seconds=0.3)),
        ("up", SpeedL(velocity=(0.0, 0.0, 0.05, 0.0, 0.0, 0.0), seconds=1.0)),
        ("hold", Hold(seconds=0.3)),
        ("stop", Stop()),
        ("close", Gripper(opening=0.0)),
    ]
    results = {name: await _goal(brain, probe, arm.robot, p, name) for name, p in steps}
    for name, r in results.items():
        assert r.state is not None and r.robot == arm.robot and r.kind == dict(steps)[name].kind, (name, r)
    assert [n for n, r in results.items() if r.status != "arrived"] == ["contact"], results
    assert results["open"].state.gripper > 0.07 and results["close"].state.gripper < 0.01  # type: ignore[union-attr]
    down = results["down"].state
    assert down is not None and np.linalg.norm(np.array(down.tcp) - (tcp - [0, 0, 0.1])) < 0.005
    contact = results["contact"]
    assert "contact force" in contact.reason and contact.peak_force > 5.0
    assert contact.state is not None and 0.0 < contact.state.tcp[2] - TABLE_Z < 0.05  # stopped on the table
    assert results["press"].peak_force >= 8.0
    up = results["up"].state
    assert up is not None and abs(up.tcp[2] - contact.state.tcp[2] - 0.05) < 0.01  # 5 cm/s for a second


async def test_a_primitive_that_cannot_be_done_fails_with_what_the_robot_measured(
    arm: Brainstem, brain: Bus, probe: Probe
) -> None:
    await brain.query(keys.robot_begin(arm.robot), BeginTask(task_id="c1"), TaskBegun, 30.0)
    far = await _goal(brain, probe, arm.robot, MoveL(position=(2.0, 0.0, 0.3), rotvec=(3.14159, 0.0, 0.0)), "far")
    assert far.status == "failed" and "reachable" in far.reason, far


async def test_one_goal_at_a_time_and_a_cancel_stops_it(arm: Brainstem, brain: Bus, probe: Probe) -> None:
    await _goal(brain, probe, arm.robot, Hold(seconds=5.0), "long", wait=False)
    second = await _goal(brain, probe, arm.robot, Stop(), "second")
    assert second.status == "refused" and "still running" in second.reason
    await brain.publish(keys.arm_cancel(arm.robot), ArmCancel(goal_id="long"))
    assert (await _ended(probe, arm.robot, "long")).status == "cancelled"


async def test_a_cancel_that_comes_before_its_goal_cancels_it(arm: Brainstem, brain: Bus, probe: Probe) -> None:
    await brain.publish(keys.arm_cancel(arm.robot), ArmCancel(goal_id="overtaken"))
    result = await _goal(brain, probe, arm.robot, Hold(seconds=5.0), "overtaken")
    assert result.status == "cancelled" and result.sim_duration == 0.0, result


async def test_the_emergency_stop_halts_and_refuses_until_released(arm: Brainstem, brain: Bus, probe: Probe) -> None:
    await _goal(brain, probe, arm.robot, Hold(seconds=5.0), "w", wait=False)
    states = keys.robot_state(arm.robot)
    await eventually(lambda: any(s.skill == "hold" for s in probe.of(RobotState, states)), 30.0, "the hold running")
    await brain.publish(keys.robot_estop(arm.robot), EStop(engaged=True, reason="test"))
    halted = await _ended(probe, arm.robot, "w")
    assert halted.status == "failed" and "emergency stop" in halted.reason
    # Its state says so, and that the arm is still.
    await eventually(lambda: probe.of(RobotState, states)[-1].estop == "test", 30.0, "the e-stop in its state")
    stopped = probe.of(RobotState, states)[-1]
    assert stopped.safety == "emergency_stop" and stopped.skill is None
    assert stopped.velocities is not None and max(map(abs, stopped.velocities)) < 0.05
    refused = await _goal(brain, probe, arm.robot, MoveJ(q=HOME_Q), "after")
    assert refused.status == "refused" and "emergency stop" in refused.reason
    await brain.publish(keys.robot_estop(arm.robot), EStop(engaged=False))
    again = await _goal(brain, probe, arm.robot, MoveJ(q=HOME_Q), "released")
    assert again.status == "arrived", again.reason


async def test_the_brains_skills_run_on_its_primitives(
    arm: Brainstem, brain: Bus, probe: Probe, hub: MemoryHub
) -> None:
    """The executor's skill library on this brainstem, through the bus alone: a locate, a refusal, a pick."""
    await brain.query(keys.robot_begin(arm.robot), BeginTask(task_id="c1"), TaskBegun, 30.0)
    perception = await brain_perception(hub, arm.robot)  # the brain's, fed by this robot's camera alone
    skills = BrainSkills(brain, arm.robot)
    try:
        await _skills_on_primitives(brain, skills, probe, arm.robot)
    finally:
        await perception.stop()


async def _skills_on_primitives(brain: Bus, skills: BrainSkills, probe: Probe, robot: str) -> None:
    obs = await brain.query(keys.perception_observe(robot), ObserveRequest(image=True), Observation, 30.0)
    assert obs.image_jpeg_b64 and obs.width > 0 and obs.height > 0
    target = next(o.name for o in obs.objects if o.name.endswith("_block"))  # something its camera sees
    located = await skills.run("locate", {"object": target})
    assert located.status == "succeeded", located.reason
    bad = await skills.run("locate", {"object": "unicorn"})
    assert bad.status == "refused" and "unicorn" in bad.reason
    picked = await skills.run("pick", {"object": target})
    assert picked.status == "succeeded", picked.reason
    assert picked.data["gripper"] == "object_detected" and picked.sim_duration > 1.0
    kinds = [r.kind for r in probe.of(ArmResult, keys.arm_result(robot))]
    assert {"moveJ", "gripper"} <= set(kinds), kinds


async def test_nothing_it_tells_the_brain_comes_from_the_answer_key(arm: Brainstem, brain: Bus, probe: Probe) -> None:
    """Every key it publishes the brain may read is under fb/robot/<r>/ (or a service key); what only a simulator
    knows goes under fb/sim/<r>/ alone."""
    await brain.query(keys.robot_begin(arm.robot), BeginTask(task_id="c1"), TaskBegun, 30.0)
    await eventually(lambda: len(probe.of(RobotState, keys.robot_state(arm.robot))) >= 5, 30.0, "states")
    robot_side = [e for e in probe.samples if e.key.startswith(f"fb/robot/{arm.robot}/")]
    assert robot_side
    for env in robot_side:
        assert b'"holding"' not in env.payload and b'"held"' not in env.payload, env.key
    others = {e.key for e in probe.samples if not e.key.startswith(f"fb/robot/{arm.robot}/")}
    service = ("fb/heartbeat/", "fb/log/", "fb/rpc/robot/", f"fb/sim/{arm.robot}/")
    assert all(k.startswith(service) for k in others), sorted(others)


async def test_its_camera_is_calibrated_as_a_driver_publishes_it(arm: Brainstem, probe: Probe) -> None:
    await eventually(lambda: probe.of(CameraCalibration, keys.camera_calibration(arm.robot)), 10.0, "calibration")
    [cal] = probe.of(CameraCalibration, keys.camera_calibration(arm.robot))[:1]
    fx, _, cx, _, fy, cy, *_ = cal.K
    assert cal.width > 0 and cal.height > 0 and fx > 0 and fy > 0
    assert 0 < cx < cal.width and 0 < cy < cal.height
    await eventually(lambda: probe.of(FrameTransform, keys.camera_transform(arm.robot)), 10.0, "the camera's pose")
    [pose] = probe.of(FrameTransform, keys.camera_transform(arm.robot))[:1]
    q = pose.rotation
    assert pose.child_frame_id == cal.frame_id and abs(q.x**2 + q.y**2 + q.z**2 + q.w**2 - 1) < 1e-6
