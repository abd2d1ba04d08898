"""The executor's side of the brainstem's preemptible skills: goal out, result back, cancel on timeout."""

from __future__ import annotations

import asyncio
import contextlib
import time
import uuid
from typing import Any

from shared.bus import Bus, Envelope, keys
from shared.messages import SkillCancel, SkillGoal, SkillResult

CANCEL_WAIT_S = 2.0  # how long a preempted skill may take to report that it stopped


class SkillClient:
    def __init__(self, bus: Bus, robot: str) -> None:
        self.bus = bus
        self.robot = robot
        self._pending: dict[str, asyncio.Future[SkillResult]] = {}

    def start(self) -> None:
        self.bus.subscribe(keys.skill_result(self.robot), self._on_result)

    def _on_result(self, env: Envelope) -> None:
        result = env.decode(SkillResult)
        fut = self._pending.get(result.goal_id)
        if fut is not None and not fut.done():
            fut.set_result(result)

    async def run(
        self, skill: str, params: dict[str, Any], task_id: str | None, timeout_s: float, watch: bool = True
    ) -> SkillResult:
        """Start a skill and wait for its result; after `timeout_s` it is cancelled and reported failed. watch: the
        caller looks at the scene while it runs (SkillGoal.watch)."""
        goal_id = uuid.uuid4().hex[:12]
        fut: asyncio.Future[SkillResult] = asyncio.get_running_loop().create_future()
        self._pending[goal_id] = fut
        t0 = time.perf_counter()
        try:
            await self.bus.publish(
                keys.skill_goal(self.robot),
                SkillGoal(goal_id=goal_id, skill=skill, params=params, task_id=task_id, watch=watch),
            )
            return await asyncio.wait_for(asyncio.shield(fut), timeout_s)
        except TimeoutError:
            await self.cancel(goal_id, f"no result within {timeout_s:g} s")
            return SkillResult(
                goal_id=goal_id,
                skill=skill,
                status="failed",
                reason=f"{skill} gave no result within {timeout_s:g} s (FB_SKILL_TIMEOUT_S; is robot-sim running?)",
                wall_duration=time.perf_counter() - t0,
            )
        except asyncio.CancelledError:
            # Preempted (a monitor fired, or the task ended): stop the motion and wait until the robot says it
            # stopped, so the next goal does not find this one still running.
            await self.cancel(goal_id, "preempted")
            with contextlib.suppress(TimeoutError, asyncio.CancelledError):
                await asyncio.wait_for(asyncio.shield(fut), CANCEL_WAIT_S)
            if fut.done() and fut.result().status == "succeeded":
                # The robot had finished it when the cancel came (a loaded machine, a short step): the step is
                # done, and the caller is told so. Run again, it might not be the same (a grasp that closed on its
                # object is refused a second time).
                task = asyncio.current_task()
                if task is not None:
                    task.uncancel()
                return fut.result()
            raise
        finally:
            self._pending.pop(goal_id, None)

    async def cancel(self, goal_id: str, reason: str) -> None:
        await self.bus.publish(keys.skill_cancel(self.robot), SkillCancel(goal_id=goal_id, reason=reason))
