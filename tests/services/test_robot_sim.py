"""The brainstem's service core on an in-memory bus, with the real MuJoCo brainstem behind it.

The robot's side (begin, skills, state, perception) and the simulator's (setup, truth, labels, the referee's
verdict): the two never mix on a key.
"""

from __future__ import annotations

import asyncio
import contextlib
import itertools
import math
from collections.abc import AsyncIterator
from typing import Any

import pytest

from services.robot_sim.core import RobotSim, RobotSimConfig
from shared.bus import Envelope, MemoryBus, MemoryHub, Role, keys
from shared.errors import RemoteError
from shared.messages import (
    AnomalyLabel,
    ArmCancel,
    ArmGoal,
    ArmResult,
    BeginTask,
    CameraFrames,
    FrameTransform,
    InjectSpec,
    LockstepStall,
    MoveJ,
    Perturb,
    RobotInfo,
    RobotState,
    SceneMetadata,
    SceneSpec,
    SetupReply,
    SetupRequest,
    SimInfo,
    SimTruth,
    SkillResult,
    TaskBegun,
    TaskQuery,
    TaskRefereed,
    TaskResult,
    Verdict,
)
from sim.referee import JUDGE_TIMEOUT_S
from sim.scenes import scene_names
from tests.services.util import ROBOT, BrainPerception, BrainSkills, Probe, brain_perception, eventually

pytestmark = [pytest.mark.sim, pytest.mark.timeout(120)]


@contextlib.asynccontextmanager
async def running_robot_sim(
    hub: MemoryHub, camera_hz: float = 0.0, lockstep: bool = False, timeout_s: float = 10.0, ahead: bool = True
) -> AsyncIterator[RobotSim]:
    """robot-sim's core on the in-memory bus, as fast as it can run (free-running unless `lockstep`), with frames at
    20 Hz, and the brain's perception of them beside it."""
    config = RobotSimConfig(
        robot=ROBOT,
        width=320,
        height=240,
        realtime=False,
        state_hz=50.0,
        camera_hz=camera_hz,
        scene_hz=20.0,
        lockstep=lockstep,
        lockstep_timeout_s=timeout_s,
        lockstep_ahead=ahead,
    )
    sim = RobotSim(MemoryBus(hub, "robot-sim", role=RobotSim.ROLE), config)
    await sim.start()
    perception = await brain_perception(hub, ROBOT)
    sim.test_perception = perception  # type: ignore[attr-defined]
    try:
        yield sim
    finally:
        await perception.stop()
        await sim.stop()
        await sim.bus.close()


def sim_perception(sim: RobotSim) -> BrainPerception:
    return sim.test_perception  # type: ignore[attr-defined,no-any-return]


# Two arm poses far apart: a joint move between them takes seconds.
HOME_FAR = (1.2, -1.2, 1.2, -1.57, -1.57, 0.0)
HOME_BACK = (-1.2, -1.2, 1.2, -1.57, -1.57, 0.0)


@pytest.fixture
async def robot_sim(hub: MemoryHub) -> AsyncIterator[RobotSim]:
    async with running_robot_sim(hub) as sim:
        yield sim


@pytest.fixture
async def buses(hub: MemoryHub) -> AsyncIterator[tuple[MemoryBus, MemoryBus]]:
    """The gateway (which sets a task up) and the executor (which begins it and runs its skills)."""
    gateway, executor = MemoryBus(hub, "gateway", role=Role.OBSERVER), MemoryBus(hub, "executor")
    yield gateway, executor
    await gateway.close()
    await executor.close()


async def _begin_block_picking(gateway: MemoryBus, executor: MemoryBus) -> None:
    """Task t1 ("pick up red") set up on block_picking, seed 1, and begun."""
    setup = SetupRequest(task_id="t1", scene=SceneSpec(name="block_picking", seed=1), instruction="pick up red")
    await gateway.query(keys.sim_setup(ROBOT), setup, SetupReply, 30.0)
    await executor.query(keys.robot_begin(ROBOT), BeginTask(task_id="t1"), TaskBegun, 30.0)


async def _skill(
    executor: MemoryBus, probe: Probe, skill: str, params: dict[str, Any] | None = None, watch: bool = True
) -> SkillResult:
    """Run a skill as the executor does: the skill library on robot-sim's primitives (one runner per bus)."""
    runner = getattr(executor, "skills", None)
    if runner is None:
        runner = executor.skills = BrainSkills(executor, ROBOT)  # type: ignore[attr-defined]
    return await runner.run(skill, params, watch=watch)


async def test_a_task_set_up_is_loaded_when_it_begins_and_its_skills_get_results(
    robot_sim: RobotSim, buses: tuple[MemoryBus, MemoryBus], probe: Probe
) -> None:
    gateway, executor = buses
    setup = SetupRequest(task_id="t1", scene=SceneSpec(name="block_picking", seed=1))
    reply = await gateway.query(keys.sim_setup(ROBOT), setup, SetupReply, 30.0)
    assert (reply.robot, reply.task_id, reply.scene, reply.seed) == (ROBOT, "t1", "block_picking", 1)
    assert "red_block" in reply.objects and reply.time_limit_s > 0
    assert robot_sim.task_id is None  # nothing is loaded before the task begins

    begun = await executor.query(keys.robot_begin(ROBOT), BeginTask(task_id="t1"), TaskBegun, 30.0)
    assert begun.task_id == "t1" and robot_sim.task_id == "t1"
    # The brain hears nothing of the scene: no name, no object list, no time limit (those are the referee's).
    assert (
        set(TaskBegun.model_fields) == {"robot", "task_id", "sim_time", "state", "frame", "sync"}
        and begun.sim_time == 0.0
    )
    result = await _skill(executor, probe, "locate", {"object": "red_block"})
    assert (result.skill, result.status) == ("locate", "succeeded"), result.reason
    assert len(result.data["position"]) == 3
    assert any(o.name == "red_block" for s in probe.of(SceneMetadata) for o in s.objects)
    assert any(info.scene == "block_picking" and info.seed == 1 for info in probe.of(SimInfo))

    # The robot's state is what a UR5e and a 2F-85 report; where things really are is on the simulator's key.
    state = probe.of(RobotState, keys.robot_state(ROBOT))[-1]
    assert state.gripper_status == "at_position" and state.gripper == pytest.approx(0.09, abs=0.002)
    assert not {"holding", "objects"} & set(state.model_dump())
    # Truth comes at its own rate (10 per simulated second): the task's arrives in time.
    await eventually(lambda: any(t.task_id == "t1" for t in probe.of(SimTruth, keys.sim_truth(ROBOT))), 60.0, "truth")
    truth = next(t for t in probe.of(SimTruth, keys.sim_truth(ROBOT)) if t.task_id == "t1")
    assert {o.name for o in truth.objects} >= {"red_block", "green_block", "blue_block"}


async def test_the_referee_judges_once_the_brains_run_has_ended(
    robot_sim: RobotSim, buses: tuple[MemoryBus, MemoryBus], probe: Probe
) -> None:
    gateway, executor = buses
    await _begin_block_picking(gateway, executor)
    for skill in ["locate", "move_above", "grasp", "lift"]:
        params = {"object": "red_block"} if skill != "lift" else {}
        result = await _skill(executor, probe, skill, params)
        assert result.status == "succeeded", result.reason
    state = probe.of(RobotState, keys.robot_state(ROBOT))[-1]
    assert state.gripper_status == "object_detected"  # the fingers stopped on the block
    assert not probe.of(Verdict)  # no verdict while the brain is running
    done = TaskResult(task_id="t1", robot=ROBOT, instruction="pick up red", outcome="completed")
    await executor.publish(keys.task_result("t1"), done)
    await eventually(lambda: probe.of(Verdict, keys.sim_verdict(ROBOT)), 60.0, "the verdict")
    [verdict] = probe.of(Verdict, keys.sim_verdict(ROBOT))
    assert (verdict.task_id, verdict.success) == ("t1", True), verdict.reason
    assert verdict.details["held_for"] == pytest.approx(verdict.details["hold_duration"], abs=0.05)
    # A gateway that was down when it came asks for it.
    refereed = await gateway.query(keys.sim_refereed(ROBOT), TaskQuery(task_id="t1"), TaskRefereed, 30.0)
    assert refereed.verdict == verdict and refereed.labels == []
    unknown = await gateway.query(keys.sim_refereed(ROBOT), TaskQuery(task_id="t9"), TaskRefereed, 30.0)
    assert unknown.verdict is None and unknown.labels == []


async def test_the_camera_frames_at_20_hz_while_the_brain_runs_and_at_rest_while_the_referee_judges(
    robot_sim: RobotSim, buses: tuple[MemoryBus, MemoryBus], probe: Probe
) -> None:
    gateway, executor = buses
    await _begin_block_picking(gateway, executor)
    key = keys.camera_frames(ROBOT)
    await eventually(lambda: len(probe.of(CameraFrames, key)) >= 12, 30.0, "frames while the task runs")
    done = TaskResult(task_id="t1", robot=ROBOT, instruction="pick up red", outcome="completed")
    await executor.publish(keys.task_result("t1"), done)  # the block was never lifted: the referee waits 3 s
    await eventually(lambda: probe.of(Verdict, keys.sim_verdict(ROBOT)), 60.0, "the verdict")
    [verdict] = probe.of(Verdict, keys.sim_verdict(ROBOT))
    assert verdict.success is False
    scenes = [s.sim_time for s in probe.of(CameraFrames, key)]
    running = scenes[1:12]  # the first may still be at rest
    assert max(b - a for a, b in itertools.pairwise(running)) <= 0.05 + 0.02 + 1e-6
    judging = [t for t in scenes if verdict.sim_time - JUDGE_TIMEOUT_S + 0.1 < t <= verdict.sim_time]
    assert 3 <= len(judging) <= JUDGE_TIMEOUT_S / 0.5 + 1, judging  # 2 Hz of its clock (20 Hz: 60 of them)


async def test_a_skill_the_brain_does_not_watch_is_framed_at_rest_and_its_last_frame_comes_ahead_of_its_result(
    robot_sim: RobotSim, buses: tuple[MemoryBus, MemoryBus], probe: Probe
) -> None:
    """A program without monitors reads the scene between skills only: while its skill moves, the camera frames at
    the rest rate (2 per simulated second, not 20), and the frame of the tick the skill ended comes before the
    result, so what the program checks next is what the skill left. A watched skill is framed at 20 Hz."""
    gateway, executor = buses
    await _begin_block_picking(gateway, executor)
    key = keys.camera_frames(ROBOT)
    await _skill(executor, probe, "locate", {"object": "red_block"})
    rates = {}
    for goal_id, watch in (("unwatched", False), ("watched", True)):
        first = len(probe.samples)
        result = await _skill(executor, probe, "move_above", {"object": "red_block"}, watch)
        assert result.status == "succeeded", result.reason
        seen = probe.samples[first:]
        at = max(i for i, env in enumerate(seen) if env.key == keys.arm_result(ROBOT))  # its last primitive's
        scenes = [env.decode(CameraFrames).sim_time for env in seen[:at] if env.key == key]
        start = result.sim_time - result.sim_duration
        during = [t for t in scenes if start < t < result.sim_time]
        rates[goal_id] = len(during) / result.sim_duration
        if not watch:
            assert scenes and scenes[-1] == pytest.approx(result.sim_time), (scenes, result.sim_time)
            await _skill(executor, probe, "home")
    # 2 a second at rest and the one at its start (about 3 a second over this short skill on a quiet machine; up to
    # 5.6 seen on a busy one, 1 run in 6 at the time), against 20
    assert rates["unwatched"] <= 8 and rates["watched"] >= 15, rates


async def test_a_cancel_that_overtakes_its_goal_still_cancels_it(
    robot_sim: RobotSim, buses: tuple[MemoryBus, MemoryBus], probe: Probe
) -> None:
    """A goal and its cancel come on two keys: a monitor that fires as a primitive starts sends the cancel just
    after the goal, and the cancel may be handled first. The goal, when it comes, is not started: it ends cancelled,
    and the arm stays where it was."""
    gateway, executor = buses
    await _begin_block_picking(gateway, executor)
    await _skill(executor, probe, "locate", {"object": "red_block"})
    states = keys.robot_state(ROBOT)
    before = probe.of(RobotState, states)[-1].joints
    await executor.publish(keys.arm_cancel(ROBOT), ArmCancel(goal_id="early", reason="preempted"))
    goal = ArmGoal(goal_id="early", primitive=MoveJ(q=(0.0, -1.2, 1.2, -1.57, -1.57, 0.0)))
    await executor.publish(keys.arm_goal(ROBOT), goal)
    await eventually(lambda: probe.of(ArmResult, keys.arm_result(ROBOT)), 30.0, "its result")
    [result] = [r for r in probe.of(ArmResult, keys.arm_result(ROBOT)) if r.goal_id == "early"]
    assert result.status == "cancelled", result
    assert "before it started" in result.reason and result.sim_duration == 0.0
    n = len(probe.of(RobotState, states))
    await eventually(lambda: len(probe.of(RobotState, states)) > n + 5, 30.0, "states after the result")
    assert probe.of(RobotState, states)[-1].joints == pytest.approx(before, abs=1e-3)  # it never moved
    # The next goal of that robot runs as any other.
    again = await _skill(executor, probe, "move_above", {"object": "red_block"})
    assert again.status == "succeeded", again.reason


async def test_the_next_task_begins_only_after_the_last_one_is_judged(
    robot_sim: RobotSim, buses: tuple[MemoryBus, MemoryBus], probe: Probe
) -> None:
    gateway, executor = buses
    for task in ("t1", "t2"):
        setup = SetupRequest(task_id=task, scene=SceneSpec(name="block_picking", seed=2))
        await gateway.query(keys.sim_setup(ROBOT), setup, SetupReply, 30.0)
    await executor.query(keys.robot_begin(ROBOT), BeginTask(task_id="t1"), TaskBegun, 30.0)
    # t1's result never came (its executor died, say): t2's beginning has t1 judged first, then loads t2.
    await executor.query(keys.robot_begin(ROBOT), BeginTask(task_id="t2"), TaskBegun, 30.0)
    [verdict] = probe.of(Verdict, keys.sim_verdict(ROBOT))
    assert verdict.task_id == "t1" and verdict.success is False and "table" in verdict.reason
    assert robot_sim.task_id == "t2"


async def test_a_task_without_a_scene_of_its_own_is_not_judged(
    robot_sim: RobotSim, buses: tuple[MemoryBus, MemoryBus], probe: Probe
) -> None:
    _, executor = buses
    await executor.query(keys.robot_begin(ROBOT), BeginTask(task_id="plain"), TaskBegun, 30.0)
    assert robot_sim.task_id is None
    await executor.publish(
        keys.task_result("plain"), TaskResult(task_id="plain", robot=ROBOT, instruction="x", outcome="completed")
    )
    await executor.query(keys.robot_begin(ROBOT), BeginTask(task_id="next"), TaskBegun, 30.0)
    assert not probe.of(Verdict)


async def test_injection_labels_go_on_the_simulators_key_with_what_they_concern(
    robot_sim: RobotSim, buses: tuple[MemoryBus, MemoryBus], probe: Probe
) -> None:
    gateway, executor = buses
    inject = [
        InjectSpec(type="object_displacement", on="motion_started"),
        InjectSpec(type="gripper_slip", on="motion_started"),
    ]
    setup = SetupRequest(task_id="t1", scene=SceneSpec(name="block_picking", seed=3), inject=inject)
    await gateway.query(keys.sim_setup(ROBOT), setup, SetupReply, 30.0)
    await executor.query(keys.robot_begin(ROBOT), BeginTask(task_id="t1"), TaskBegun, 30.0)
    await _skill(executor, probe, "locate", {"object": "red_block"})
    assert probe.of(AnomalyLabel, keys.sim_anomaly(ROBOT)) == []  # looking moves nothing
    await _skill(executor, probe, "move_above", {"object": "red_block"})
    await eventually(lambda: len(probe.of(AnomalyLabel, keys.sim_anomaly(ROBOT))) == 2, 30.0, "two labels")
    moved, slip = probe.of(AnomalyLabel, keys.sim_anomaly(ROBOT))
    assert moved.task_id == "t1" and moved.applied and moved.objects and moved.objects == [moved.object]
    assert slip.type == "gripper_slip" and slip.applied is False  # nothing was held to slip
    labelled = [e.key for e in probe.samples if e.meta is not None and e.meta.schema == AnomalyLabel.schema_id()]
    assert labelled and all(keys.is_sim_key(k) for k in labelled)
    refereed = await gateway.query(keys.sim_refereed(ROBOT), TaskQuery(task_id="t1"), TaskRefereed, 30.0)
    assert refereed.labels == [moved, slip] and refereed.verdict is None  # not judged: the brain still runs it


@pytest.mark.parametrize(
    ("setup", "why"),
    [
        (SetupRequest(task_id="t", scene=SceneSpec(name="no_such_scene")), "no_such_scene"),
        (SetupRequest(task_id="t", scene=SceneSpec(name="block_picking", target="moon")), "moon"),
        (
            SetupRequest(
                task_id="t", scene=SceneSpec(name="block_picking"), inject=[InjectSpec(type="meteor", at_s=1.0)]
            ),
            "meteor",
        ),
        (
            SetupRequest(
                task_id="t",
                scene=SceneSpec(name="block_picking"),
                inject=[InjectSpec(type="gripper_slip", on="region", region={"z": (0.5, 0.2)})],
            ),
            r"region z must be \[lo, hi\] with lo <= hi",
        ),
    ],
)
async def test_a_setup_it_cannot_load_is_refused_with_the_reason(
    robot_sim: RobotSim, buses: tuple[MemoryBus, MemoryBus], setup: SetupRequest, why: str
) -> None:
    gateway, _ = buses
    with pytest.raises(RemoteError, match=why):
        await gateway.query(keys.sim_setup(ROBOT), setup, SetupReply, 30.0)
    assert robot_sim.setups == {}


# What only the simulator knows, as it could leak into a payload the brain reads: the props' and the scenes' names,
# and the words of its grasp (the weld, the pads' contacts, "held" / "holding" fields).
TRUTH_WORDS = (b"obstacle", b"weld", b"pad_contact", b'"held"', b'"holding"')


async def test_an_obstacle_dropped_mid_task_is_an_unknown_object_and_nothing_the_brain_reads_names_the_truth(
    robot_sim: RobotSim, buses: tuple[MemoryBus, MemoryBus], probe: Probe
) -> None:
    """Stacking, with an obstacle put on the base as the red block is lifted: the brain's skills run on the
    primitives, perception reports the obstacle as unknown_<n>, and no sample on a key the brain may read carries
    the simulator's name for it, a scene's name or a word of the simulated grasp."""
    gateway, executor = buses
    inject = [InjectSpec(type="mid_task_obstruction", on="lifted")]
    setup = SetupRequest(task_id="t1", scene=SceneSpec(name="block_stacking", seed=1), inject=inject)
    await gateway.query(keys.sim_setup(ROBOT), setup, SetupReply, 30.0)
    await executor.query(keys.robot_begin(ROBOT), BeginTask(task_id="t1"), TaskBegun, 30.0)
    for skill, params in (("pick", {"object": "red_block"}), ("home", {})):
        result = await _skill(executor, probe, skill, params)
        assert result.status == "succeeded", result.reason
    [label] = probe.of(AnomalyLabel, keys.sim_anomaly(ROBOT))
    assert label.type == "mid_task_obstruction" and label.applied
    unknown = keys.perception_scene(ROBOT)
    await eventually(
        lambda: any(o.name.startswith("unknown_") for s in probe.of(SceneMetadata, unknown) for o in s.objects),
        30.0,
        "the obstacle perceived as an unknown object",
    )
    brain_side = [e for e in probe.samples if not keys.is_sim_key(e.key)]
    assert any(e.key == keys.arm_result(ROBOT) for e in brain_side)  # the primitives ran, and are scanned too
    words = (*TRUTH_WORDS, *(n.encode() for n in scene_names()))
    leaks = {(e.key, w.decode()) for e in brain_side for w in words if w in e.payload}
    assert leaks == set()


@pytest.mark.parametrize("ahead", [True, False], ids=["running-ahead", "waiting-at-each-frame"])
async def test_in_lock_step_the_robot_waits_at_each_point_and_a_cancel_lands_on_a_tick_the_points_fix(
    hub: MemoryHub, buses: tuple[MemoryBus, MemoryBus], probe: Probe, ahead: bool
) -> None:
    """FB_SIM_REALTIME=0 with lock-step: the task's beginning, each frame and each result is a point the robot waits
    at until the brain has acknowledged it; a cancel sent on a frame's scene, before its acknowledgement, stops the
    arm at the next frame's tick (running ahead, FB_SIM_LOCKSTEP_AHEAD) or at that frame's (not), on any machine,
    and the brain hears of nothing after the frame before it has acknowledged it; a member that stops answering is
    reported and left out."""
    gateway, executor = buses
    async with running_robot_sim(hub, lockstep=True, timeout_s=2.0, ahead=ahead) as sim:
        setup = SetupRequest(task_id="t1", scene=SceneSpec(name="block_picking", seed=1), instruction="pick up red")
        await gateway.query(keys.sim_setup(ROBOT), setup, SetupReply, 30.0)
        brain = BrainSkills(executor, ROBOT, lockstep=True)
        begun = await executor.query(keys.robot_begin(ROBOT), BeginTask(task_id="t1"), TaskBegun, 30.0)
        assert begun.sync is not None and begun.state is not None and begun.state.sim_time == 0.0
        first = sim.engine.frames_sent  # the frames before were taken at rest, before the task
        await asyncio.sleep(0.2)
        assert sim.engine.bs.world.time == 0.0  # not a tick before the executor is done beginning
        assert brain.gate is not None
        brain.gate.begin(begun.sync)
        info = await eventually(lambda: probe.of(RobotInfo, keys.robot_info(ROBOT)), 10.0, "its info")
        assert probe.of(RobotInfo, keys.robot_info(ROBOT))[-1].clock == "lockstep", info
        result = await brain.run("locate", {"object": "red_block"})
        assert result.status == "succeeded", result.reason
        moved = await brain.run("move_above", {"object": "red_block"})
        assert moved.status == "succeeded", moved.reason
        results = probe.of(ArmResult, keys.arm_result(ROBOT))
        assert results and all(r.sync is not None for r in results)
        scenes = [s for s in probe.of(SceneMetadata, keys.perception_scene(ROBOT)) if (s.frame or 0) > first]
        assert scenes and all(s.sync is not None for s in scenes), [(s.sim_time, s.frame) for s in scenes]

        # A long move; on the first scene after it starts, a cancel, then the acknowledgement (as a monitor does).
        start = sim.engine.bs.world.time
        fired: list[SceneMetadata] = []

        heard: list[tuple[float, float]] = []  # each scene's time, and the latest state the brain had then

        async def monitor(env: Envelope) -> None:
            scene = env.decode(SceneMetadata)
            heard.append((scene.sim_time, brain.state.sim_time if brain.state is not None else -1.0))
            if scene.sim_time > start + 0.2 and not fired:
                fired.append(scene)
                await executor.publish(keys.arm_cancel(ROBOT), ArmCancel(goal_id="far", reason="a monitor fired"))

        executor.subscribe(keys.perception_scene(ROBOT), monitor)
        await executor.publish(keys.arm_goal(ROBOT), ArmGoal(goal_id="far", primitive=MoveJ(q=HOME_FAR)))
        await eventually(lambda: any(r.goal_id == "far" for r in probe.of(ArmResult, keys.arm_result(ROBOT))), 30.0)
        [far] = [r for r in probe.of(ArmResult, keys.arm_result(ROBOT)) if r.goal_id == "far"]
        assert far.status == "cancelled" and far.state is not None, far
        frames = [f.sim_time for f in probe.of(CameraFrames, keys.camera_frames(ROBOT))]
        landed = min(t for t in frames if t > fired[0].sim_time + 1e-9) if ahead else fired[0].sim_time
        assert far.state.sim_time == pytest.approx(landed)  # a tick the points fix, not one the load decides
        assert heard and all(state <= scene + 1e-9 for scene, state in heard), heard  # nothing after it yet

        # Perception stops: the robot waits for it FB_SIM_LOCKSTEP_TIMEOUT_S, says so, and goes on without it.
        await sim_perception(sim).stop()
        await executor.publish(keys.arm_goal(ROBOT), ArmGoal(goal_id="back", primitive=MoveJ(q=HOME_BACK)))
        await eventually(lambda: probe.of(LockstepStall, keys.lockstep_stall(ROBOT)), 30.0, "the stall")
        stall = probe.of(LockstepStall, keys.lockstep_stall(ROBOT))[0]
        # Perception's alone: the executor, which acknowledges frames through their scenes, never saw it.
        assert (stall.member, stall.kind) == ("perception", "frame") and stall.waited_s >= 2.0
        await eventually(lambda: any(r.goal_id == "back" for r in probe.of(ArmResult, keys.arm_result(ROBOT))), 60.0)


async def test_in_lock_step_the_camera_frames_at_rest_while_the_executor_waits_out_a_model_and_once_as_it_ends(
    hub: MemoryHub, buses: tuple[MemoryBus, MemoryBus], probe: Probe
) -> None:
    """An executor that waits out a model's modelled latency until t=1.0 (LockstepAck.idle_until) watches nothing
    meanwhile: the camera frames at its rest rate (2 Hz) until then, once at that instant, then at 20 Hz again."""
    gateway, executor = buses
    async with running_robot_sim(hub, lockstep=True) as sim:
        setup = SetupRequest(task_id="t1", scene=SceneSpec(name="block_picking", seed=1), instruction="pick up red")
        await gateway.query(keys.sim_setup(ROBOT), setup, SetupReply, 30.0)
        brain = BrainSkills(executor, ROBOT, lockstep=True)
        assert brain.gate is not None
        brain.gate.idle_until = lambda: 1.0
        first = sim.engine.frames_sent
        begun = await executor.query(keys.robot_begin(ROBOT), BeginTask(task_id="t1"), TaskBegun, 30.0)
        brain.gate.begin(begun.sync)
        key = keys.camera_frames(ROBOT)
        await eventually(lambda: sim.engine.bs.world.time >= 1.5, 60.0, "the world at t=1.5 s")
        times = [f.sim_time for f in probe.of(CameraFrames, key) if f.seq > first]
        idle = [t for t in times if t < 1.0 - 1e-9]
        assert len(idle) <= 3, times  # 20 Hz would be 20 of them
        assert any(abs(t - 1.0) < 0.021 for t in times), times  # the first tick at or after 1.0
        after = [t for t in times if 1.0 - 1e-9 <= t <= 1.5]
        assert len(after) >= 9 and max(b - a for a, b in itertools.pairwise(after)) <= 0.05 + 0.02 + 1e-6, after


async def test_a_scene_whose_camera_is_perturbed_reports_its_calibration_before_its_first_frame(
    robot_sim: RobotSim, buses: tuple[MemoryBus, MemoryBus], probe: Probe
) -> None:
    """SceneSpec.perturb's camera error: the calibration the camera reports is off by it, and goes out as the scene
    loads, ahead of the task's first frame (not only with the announcements every few seconds)."""
    gateway, executor = buses
    true = robot_sim.engine.bs.camera.calib.t.copy()
    scene = SceneSpec(name="block_picking", seed=1, perturb=Perturb(camera_error_cm=2.0))
    await gateway.query(keys.sim_setup(ROBOT), SetupRequest(task_id="t1", scene=scene), SetupReply, 30.0)
    before = len(probe.of(FrameTransform, keys.camera_transform(ROBOT)))
    frames_before = len(probe.of(CameraFrames, keys.camera_frames(ROBOT)))
    await executor.query(keys.robot_begin(ROBOT), BeginTask(task_id="t1"), TaskBegun, 30.0)
    await eventually(lambda: len(probe.of(CameraFrames, keys.camera_frames(ROBOT))) > frames_before + 1, 30.0)
    sent = probe.of(FrameTransform, keys.camera_transform(ROBOT))[before:]
    assert sent, "no calibration as the scene loaded"
    t = sent[0].translation
    assert math.dist((t.x, t.y, t.z), true) == pytest.approx(0.02, abs=1e-6)
