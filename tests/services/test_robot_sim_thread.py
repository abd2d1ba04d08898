"""robot-sim on a real router, its simulation on its own thread: while a long motion runs, queries are answered
and an e-stop stops the arm (judged from what robot-sim reports: the primitive's result, joint speeds, the e-stop)."""

from __future__ import annotations

import threading
from collections.abc import AsyncIterator

import numpy as np
import pytest

from services.robot_sim.core import RobotSim, RobotSimConfig
from shared.arm.kinematics import IKSolver
from shared.arm.model import HOME_Q
from shared.arm.poses import down_rotation
from shared.bus import Role, ZenohBus, keys
from shared.messages import (
    ArmCancel,
    ArmGoal,
    ArmResult,
    BeginTask,
    CameraFrames,
    CaptureRequest,
    EStop,
    MoveJ,
    RobotState,
    TaskBegun,
)
from tests.services.util import ROBOT, eventually

pytestmark = [pytest.mark.sim, pytest.mark.bus, pytest.mark.timeout(180)]

# Across the workspace and back: about 2.4 s of simulated time each way, most of it faster than MOVING.
FAR_POINTS = ((0.45, 0.3, 0.35), (-0.4, 0.3, 0.35))


def _joint_goal(p: tuple[float, float, float]) -> MoveJ:
    """A joint move putting the tool at p, pointing down (the brain's IK, as its skills plan one)."""
    res = IKSolver().solve(np.array(HOME_Q), np.array(p), down_rotation(0.0))
    assert res.ok
    return MoveJ(q=tuple(float(v) for v in res.q))


FAR = tuple(_joint_goal(p) for p in FAR_POINTS)
HOME = MoveJ(q=HOME_Q)
MOVING = 0.3  # rad/s: some joint this fast, the arm is in mid-motion
STILL = 0.05  # rad/s: every joint slower, the arm has stopped (what ends a motion in sim.controller)
WAIT_S = 60.0  # generous: the machine may be loaded


class Watch:
    """What the brain's side hears from the robot: its states and the primitives' results."""

    def __init__(self, bus: ZenohBus) -> None:
        self.states: list[RobotState] = []
        self.results: list[ArmResult] = []
        bus.subscribe(keys.robot_state(ROBOT), lambda env: self.states.append(env.decode(RobotState)))
        bus.subscribe(keys.arm_result(ROBOT), lambda env: self.results.append(env.decode(ArmResult)))

    def result(self, goal_id: str) -> ArmResult | None:
        return next((r for r in self.results if r.goal_id == goal_id), None)


def speed(state: RobotState) -> float:
    assert state.velocities is not None
    return max(abs(v) for v in state.velocities)


@pytest.fixture
async def robot_sim(zenoh_router: str) -> AsyncIterator[RobotSim]:
    bus = await ZenohBus.connect("robot-sim", [zenoh_router], 20, role=Role.SIMULATOR)
    config = RobotSimConfig(
        robot=ROBOT, width=320, height=240, realtime=True, state_hz=50.0, camera_hz=5.0, scene_hz=20
    )
    sim = RobotSim(bus, config)
    await sim.start()
    yield sim
    await sim.stop()
    await bus.close()


@pytest.fixture
async def brain(zenoh_router: str) -> AsyncIterator[ZenohBus]:
    bus = await ZenohBus.connect("executor", [zenoh_router], 20)
    yield bus
    await bus.close()


async def test_the_simulation_runs_on_a_thread_of_its_own(robot_sim: RobotSim, brain: ZenohBus) -> None:
    watch = Watch(brain)
    await eventually(lambda: watch.states, WAIT_S, "the first state")
    assert robot_sim.worker.ticks > 0
    simulation = [t for t in threading.enumerate() if t.name == "robot-sim"]
    assert len(simulation) == 1 and simulation[0] is not threading.current_thread()


async def test_queries_are_answered_and_an_estop_stops_the_arm_during_a_long_motion(
    robot_sim: RobotSim, brain: ZenohBus
) -> None:
    watch = Watch(brain)
    await eventually(lambda: watch.states, WAIT_S, "the first state")
    await brain.publish(keys.arm_goal(ROBOT), ArmGoal(goal_id="there", primitive=FAR[0]))
    await eventually(lambda: watch.result("there"), WAIT_S, "the first move")
    assert watch.result("there").status == "arrived"  # type: ignore[union-attr]

    await brain.publish(keys.arm_goal(ROBOT), ArmGoal(goal_id="back", primitive=FAR[1]))
    await eventually(
        lambda: any(s.skill == "moveJ" and speed(s) > MOVING for s in watch.states), WAIT_S, "the arm in mid-motion"
    )
    # While it moves: a query that needs the simulation, and one that does not touch the running motion.
    obs = await brain.query(keys.camera_capture(ROBOT), CaptureRequest(), CameraFrames, WAIT_S)
    assert obs.width > 0  # its camera's frame, mid-motion
    begun = await brain.query(keys.robot_begin(ROBOT), BeginTask(task_id="plain"), TaskBegun, WAIT_S)
    assert begun.task_id == "plain"
    assert watch.result("back") is None  # both answered while the move ran

    await brain.publish(keys.robot_estop(ROBOT), EStop(engaged=True, reason="operator"))
    await eventually(lambda: watch.result("back"), WAIT_S, "the halted move's result")
    halted = watch.result("back")
    assert halted is not None and halted.status == "failed" and "emergency stop: operator" in halted.reason
    # The answers came while it moved: the move was still running when the e-stop came, after them (a control tick
    # serves what arrived in the order it arrived, so the last answer and the e-stop may share a tick).
    assert halted.state is not None and obs.sim_time <= halted.state.sim_time

    # The arm comes to rest and stays there; its state says the e-stop is engaged.
    await eventually(lambda: watch.states[-1].estop == "operator" and speed(watch.states[-1]) < STILL, WAIT_S, "rest")
    at_rest = len(watch.states) - 1
    await eventually(lambda: len(watch.states) > at_rest + 25, WAIT_S, "half a second of states at rest")
    rest = watch.states[at_rest:]
    assert all(s.estop == "operator" and s.skill is None and speed(s) < STILL for s in rest)
    spread = max(max(abs(a - b) for a, b in zip(s.joints, rest[0].joints, strict=True)) for s in rest)
    assert spread < 0.005  # rad

    # Refused until released; then it moves again.
    await brain.publish(keys.arm_goal(ROBOT), ArmGoal(goal_id="refused", primitive=HOME))
    await eventually(lambda: watch.result("refused"), WAIT_S, "the refusal")
    assert watch.result("refused").status == "refused"  # type: ignore[union-attr]
    await brain.publish(keys.robot_estop(ROBOT), EStop(engaged=False))
    # Samples on two keys keep no order between them: the goal goes once the state says the release was applied.
    released = len(watch.states)
    await eventually(lambda: any(s.estop is None for s in watch.states[released:]), WAIT_S, "the release")
    await brain.publish(keys.arm_goal(ROBOT), ArmGoal(goal_id="home", primitive=HOME))
    await eventually(lambda: watch.result("home"), WAIT_S, "home after the release")
    assert watch.result("home").status == "arrived", watch.result("home")  # type: ignore[union-attr]


async def test_a_cancel_stops_a_long_motion(robot_sim: RobotSim, brain: ZenohBus) -> None:
    watch = Watch(brain)
    await eventually(lambda: watch.states, WAIT_S, "the first state")
    await brain.publish(keys.arm_goal(ROBOT), ArmGoal(goal_id="far", primitive=FAR[0]))
    await eventually(lambda: any(speed(s) > MOVING for s in watch.states), WAIT_S, "the arm in mid-motion")
    await brain.publish(keys.arm_cancel(ROBOT), ArmCancel(goal_id="far"))
    await eventually(lambda: watch.result("far"), WAIT_S, "the cancelled move's result")
    assert watch.result("far").status == "cancelled"  # type: ignore[union-attr]
    await eventually(lambda: speed(watch.states[-1]) < STILL and watch.states[-1].skill is None, WAIT_S, "rest")
    assert watch.states[-1].estop is None
