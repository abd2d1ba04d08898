"""Lock-step time, both sides: the robot's points and who it waits for (services/robot_sim/lockstep.py), and the
executor's acknowledgements once it is idle (services/executor/lockstep.py)."""

from __future__ import annotations

import asyncio

import pytest

from services.executor import lockstep as executor_lockstep
from services.executor.lockstep import Lockstep as Gate
from services.robot_sim.lockstep import EXECUTOR, PERCEPTION, Lockstep, Stall
from shared.bus import MemoryBus, MemoryHub, keys
from shared.messages import ArmGoal, LockstepAck, MoveJ
from tests.services.util import ROBOT, Probe, eventually


class Clock:
    def __init__(self) -> None:
        self.now = 100.0

    def __call__(self) -> float:
        return self.now


@pytest.fixture
def robot() -> tuple[Lockstep, list[tuple[str, int | None]], list[Stall], Clock]:
    clock = Clock()
    stalls: list[Stall] = []
    return Lockstep(10.0, stalls.append, clock), [], stalls, clock


def send(sent: list[tuple[str, int | None]], what: str):  # type: ignore[no-untyped-def]
    return lambda sync: sent.append((what, sync))


def test_a_frame_waits_for_perception_and_the_executor_and_a_result_for_the_executor(robot) -> None:  # type: ignore[no-untyped-def]
    ls, sent, _, _ = robot
    ls.submit("frame", 0.05, send(sent, "frame"))
    assert sent == [("frame", 1)] and ls.blocked and ls.point.waiting == {PERCEPTION, EXECUTOR}
    ls.submit("result", 0.05, send(sent, "result"))  # the same tick: it waits its turn, unsent
    assert sent == [("frame", 1)]
    ls.ack(PERCEPTION, 1)
    assert ls.blocked and ls.point.waiting == {EXECUTOR}
    ls.ack(EXECUTOR, 0)  # an earlier point's says nothing new
    assert ls.blocked
    ls.ack(EXECUTOR, 1)
    assert sent == [("frame", 1), ("result", 2)] and ls.point.waiting == {EXECUTOR}  # now the result's turn
    ls.ack(EXECUTOR, 2)
    assert not ls.blocked and ls.remaining() is None


def test_a_frame_perception_could_not_see_does_not_wait_for_the_executor(robot) -> None:  # type: ignore[no-untyped-def]
    ls, sent, _, _ = robot
    ls.submit("frame", 0.05, send(sent, "frame"))
    ls.ack(PERCEPTION, 1, scene=False)  # no scene of it: the executor will never see it
    assert not ls.blocked


def test_a_member_that_does_not_answer_is_reported_left_out_and_waited_for_again_when_it_does(robot) -> None:  # type: ignore[no-untyped-def]
    ls, sent, stalls, clock = robot
    ls.submit("frame", 0.05, send(sent, "frame"))
    clock.now += 9.0
    assert ls.remaining() == pytest.approx(1.0)
    ls.ack(PERCEPTION, 1, hold=True)  # still at it: the timeout starts again
    clock.now += 9.0
    assert ls.remaining() == pytest.approx(1.0) and ls.blocked
    clock.now += 1.5
    assert ls.remaining() is None and not ls.blocked  # the deadline passed: it went on
    assert [(s.member, s.sync, s.kind) for s in stalls] == [(PERCEPTION, 1, "frame")]
    assert stalls[0].waited_s == pytest.approx(19.5)
    ls.submit("frame", 0.1, send(sent, "frame"))  # perception is left out, and so is the executor, which sees
    assert sent[-1] == ("frame", None) and not ls.blocked  # frames only through perception's scenes
    ls.submit("result", 0.1, send(sent, "result"))
    assert sent[-1] == ("result", 2) and ls.point.waiting == {EXECUTOR}
    ls.ack(EXECUTOR, 2)
    ls.ack(PERCEPTION, 1)  # it answers again (late): waited for from the next point on
    ls.submit("frame", 0.15, send(sent, "frame"))
    assert sent[-1] == ("frame", 3) and ls.point.waiting == {PERCEPTION, EXECUTOR}


def test_a_task_s_beginning_is_a_point_of_the_executor_s_and_a_new_scene_forgets_the_old_points(robot) -> None:  # type: ignore[no-untyped-def]
    ls, sent, _, _ = robot
    ls.submit("frame", 0.05, send(sent, "frame"))
    ls.absent.add(PERCEPTION)
    ls.clear()  # a scene loaded: nothing of the old one is waited for, and everyone is waited for again
    assert not ls.blocked and not ls.absent
    sync = ls.begin(0.0)
    assert sync == 2 and ls.point.waiting == {EXECUTOR} and ls.point.kind == "begin"


async def test_the_executor_acknowledges_once_nothing_it_does_is_under_way(
    hub: MemoryHub, probe: Probe, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr(executor_lockstep, "HOLD_S", 0.05)
    bus = MemoryBus(hub, "executor")
    gate = Gate(bus, ROBOT)
    acks = keys.lockstep_ack(ROBOT)
    gate.begin(1)
    await eventually(lambda: probe.of(LockstepAck, acks), 2.0, "the acknowledgement")
    [ack] = probe.of(LockstepAck, acks)
    assert (ack.member, ack.sync, ack.hold, ack.commands) == ("executor", 1, False, 0)

    with gate.thinking():  # waiting for a program: the world waits, and is told so
        gate.saw(2)
        await eventually(lambda: len(probe.of(LockstepAck, acks)) >= 3, 2.0, "holds")
        assert all(a.hold and a.sync == 2 for a in probe.of(LockstepAck, acks)[1:])
        # A goal it sends meanwhile is counted in the acknowledgement that follows.
        await bus.publish(keys.arm_goal(ROBOT), ArmGoal(goal_id="g", primitive=MoveJ(q=(0.0,) * 6)))
    await eventually(lambda: not probe.of(LockstepAck, acks)[-1].hold, 2.0, "the acknowledgement after thinking")
    last = probe.of(LockstepAck, acks)[-1]
    assert (last.sync, last.commands) == (2, 1) and gate.acked == 2
    n = len(probe.of(LockstepAck, acks))
    gate.saw(2)  # told again of a point it has acknowledged: nothing more
    await asyncio.sleep(0.05)
    assert len(probe.of(LockstepAck, acks)) == n
    await bus.close()


def test_a_member_whose_processes_are_all_gone_is_given_up_on_at_once(robot) -> None:  # type: ignore[no-untyped-def]
    ls, sent, stalls, clock = robot
    ls.submit("frame", 0.05, send(sent, "frame"))
    clock.now += 0.5
    ls.gone(PERCEPTION)  # its liveliness token withdrawn: no timeout to wait out
    assert not ls.blocked and [(s.member, s.sync, s.waited_s) for s in stalls] == [(PERCEPTION, 1, 0.5)]
    ls.submit("result", 0.1, send(sent, "result"))
    ls.gone(EXECUTOR)
    assert not ls.blocked and len(stalls) == 2
    ls.submit("frame", 0.15, send(sent, "frame"))
    assert sent[-1] == ("frame", None)  # nobody to wait for
    ls.back(PERCEPTION)
    ls.back(EXECUTOR)
    ls.submit("frame", 0.2, send(sent, "frame"))
    assert ls.point is not None and ls.point.waiting == {PERCEPTION, EXECUTOR}
