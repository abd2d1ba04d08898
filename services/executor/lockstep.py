"""The executor's side of lock-step time (robot-sim's side: services/robot_sim/lockstep.py).

A robot in lock-step (RobotInfo.clock) numbers its frames and results (`sync`) and does not step past one until
the executor has acknowledged it. The executor acknowledges the latest point it was told of once it has done all
that point called for: its monitors have looked at the frame's scene, a monitor's cancel or a skill's next goal
has been sent, and it waits for the world again. That is when nothing it does is under way: no put or query on
the bus (a goal, a cancel, a question to memory or the expert), no wait for another brain service's answer (a
program: `thinking()`), and the event loop has gone round a few times with nothing new to do (what a point wakes
reaches its next wait within a few turns). While it thinks it says so every HOLD_S (a hold), so the robot's
timeout, meant for a consumer that died, does not run out on a planner that takes its time.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
from collections.abc import Callable, Iterator

from shared.bus import Bus, keys
from shared.messages import LockstepAck

log = logging.getLogger("fb.executor")

MEMBER = "executor"
TASKS, RESULT = keys.task_result(keys.ANY_TASK).split(keys.ANY_TASK)  # "fb/task/", "/result"
PASSES = 16  # turns of the event loop with nothing under way before a point is acknowledged
HOLD_S = 1.0  # while thinking, a hold this often (FB_SIM_LOCKSTEP_TIMEOUT_S is 10 s by default)


class Lockstep:
    """Acknowledges the robot's lock-step points once the executor is idle."""

    def __init__(self, bus: Bus, robot: str) -> None:
        self.bus = bus
        self.robot = robot
        self.pending: int | None = None  # the latest point told of
        self.acked = 0
        self.acks = 0
        self.holds = 0
        self._thinking = 0
        self._base = 0  # goals and cancels sent before the task began
        self._settled = asyncio.Event()
        self._task: asyncio.Task[None] | None = None
        # Until when the executor waits out a model's modelled latency (Senses.think), told with each acknowledgement
        self.idle_until: Callable[[], float | None] = lambda: None
        bus.on_settled.append(self._wake)

    def _sent(self) -> int:
        """The goals, cancels and task results sent: what the robot acts on (a result: the referee begins to judge)."""
        results = sum(n for k, n in self.bus.sent.items() if k.startswith(TASKS) and k.endswith(RESULT))
        return self.bus.sent[keys.arm_goal(self.robot)] + self.bus.sent[keys.arm_cancel(self.robot)] + results

    def begin(self, sync: int | None) -> None:
        """A task began (TaskBegun's point): the goals and cancels an acknowledgement counts are this task's."""
        self._base = self._sent()
        self.saw(sync)

    def saw(self, sync: int | None) -> None:
        """A message carried point `sync` (None: the robot runs on the wall clock)."""
        if sync is None:
            return
        if self.pending is None or sync > self.pending:
            self.pending = sync
        if self._task is None or self._task.done():
            self._task = asyncio.get_running_loop().create_task(self._settle(), name="lockstep")

    @contextlib.contextmanager
    def thinking(self) -> Iterator[None]:
        """Around a wait for another brain service's answer (a program): the world waits for it."""
        self._thinking += 1
        try:
            yield
        finally:
            self._thinking -= 1
            self._wake()

    def _busy(self) -> bool:
        return self._thinking > 0 or self.bus.in_flight > 0

    def _wake(self) -> None:
        self._settled.set()

    async def _settle(self) -> None:
        while self.pending is not None and self.pending > self.acked:
            if self._busy():
                self._settled.clear()
                try:
                    await asyncio.wait_for(self._settled.wait(), HOLD_S)
                except TimeoutError:
                    if self._busy():
                        await self._send(self.pending, hold=True)
                continue
            turns = 0
            while turns < PASSES and not self._busy():
                await asyncio.sleep(0)
                turns += 1
            if turns < PASSES:
                continue
            sync = self.pending
            await self._send(sync, hold=False)
            self.acked = max(self.acked, sync)

    async def _send(self, sync: int, hold: bool) -> None:
        try:
            sent = self._sent() - self._base
            await self.bus.publish(
                keys.lockstep_ack(self.robot),
                LockstepAck(
                    robot=self.robot, member=MEMBER, sync=sync, hold=hold, commands=sent, idle_until=self.idle_until()
                ),
            )
        except Exception:  # the robot then waits out its timeout: logged, never the task's end
            log.exception("could not acknowledge lock-step point %d", sync)
            return
        if hold:
            self.holds += 1
        else:
            self.acks += 1
