"""The executor runs its skills: the skill library (skills/) driven over the robot's primitives on the bus.

Each primitive a skill asks for is an ArmGoal to the robot's controller, answered by its ArmResult (the robot's
state as it ended); each look is an observation of the robot's camera, as perception reports it. A skill that
is preempted (a monitor fired, the task ended) cancels the primitive that runs and waits for the robot to say
it stopped. Every skill's result is also published for whoever records or counts them.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import time
import uuid
from collections.abc import Awaitable, Callable, Collection
from typing import Any, Protocol

from services.executor.skills import SKILLS, Arm, validate_params
from services.executor.skills.runner import Request, SkillRun
from shared.bus import Bus, Envelope, keys
from shared.errors import BusError, SkillRefused
from shared.jsonable import jsonable_dict
from shared.messages import (
    ArmCancel,
    ArmGoal,
    ArmResult,
    Observation,
    ObserveRequest,
    PerceivedObject,
    RobotState,
    SkillResult,
)
from shared.messages.arm import Primitive

log = logging.getLogger("fb.executor")

CANCEL_WAIT_S = 2.0  # how long a preempted primitive may take to report that it stopped
LOOK_TIMEOUT_S = 5.0


class Skills(Protocol):
    """What the executor needs of whoever runs its skills."""

    def start(self) -> None: ...

    def reset(self) -> None: ...

    async def run(
        self, skill: str, params: dict[str, Any], task_id: str | None, timeout_s: float, watch: bool = True
    ) -> SkillResult: ...


def as_seen(o: PerceivedObject) -> dict[str, Any]:
    """A perceived object as the skills read one (the top face's size under "extent")."""
    d: dict[str, Any] = {"name": o.name, "position": list(o.position), "yaw": o.yaw or 0.0, "pixels": o.pixels}
    if o.top is not None:
        d["top"] = o.top
    if o.face is not None:
        d["extent"] = list(o.face)
    if o.bbox is not None:
        d["bbox"] = list(o.bbox)
    if o.floor is not None:
        d["floor"] = o.floor
    if o.extent is not None:
        d["half_extents"] = list(o.extent)
    return d


class _Ended(Exception):
    """A primitive was refused or cancelled by the robot: the skill ends with its reason."""

    def __init__(self, reason: str) -> None:
        super().__init__(reason)
        self.reason = reason


class ArmSkills:
    """The skill library on one robot's primitives. `state()` gives the latest robot state the executor has (or
    waits a little for one); `nameable()` what perception can name now (what a skill may be given)."""

    def __init__(
        self,
        bus: Bus,
        robot: str,
        state: Callable[[], Awaitable[RobotState | None]],
        nameable: Callable[[], Collection[str]],
        query_timeout_s: float = LOOK_TIMEOUT_S,
        on_point: Callable[[ArmResult], None] | None = None,
    ) -> None:
        """on_point: told of each result (its lock-step point), once the skill waiting on it has been woken."""
        self.bus = bus
        self._on_point = on_point or (lambda result: None)
        self.robot = robot
        self._latest_state = state
        self._nameable = nameable
        self.query_timeout_s = query_timeout_s
        self.arm = Arm()  # what the skills learnt this task: the located objects, the grasp
        self._pending: dict[str, asyncio.Future[ArmResult]] = {}
        self._last: RobotState | None = None  # the state the last primitive ended with
        self._clock = 0.0  # the robot's latest time a reply carried (a primitive's end, an observation)

    def start(self) -> None:
        self.bus.subscribe(keys.arm_result(self.robot), self._on_result)

    def reset(self) -> None:
        """A new task (its scene may be a new episode): nothing located, nothing grasped."""
        self.arm.reset()
        self._last = None

    def _on_result(self, env: Envelope) -> None:
        result = env.decode(ArmResult)
        fut = self._pending.get(result.goal_id)
        if fut is not None and not fut.done():
            fut.set_result(result)
        self._on_point(result)

    def _ended_at(self, r: ArmResult) -> None:
        if r.state is not None:
            self._last = r.state
            self._clock = max(self._clock, r.state.sim_time)

    def _state(self, streamed: RobotState | None) -> RobotState | None:
        """The newest of the streamed state and the last primitive's."""
        states = [s for s in (streamed, self._last) if s is not None]
        return max(states, key=lambda s: s.sim_time, default=None)

    async def run(
        self, skill: str, params: dict[str, Any], task_id: str | None, timeout_s: float, watch: bool = True
    ) -> SkillResult:
        """Run a skill to its end; a primitive with no result within `timeout_s` is cancelled and the skill reported
        failed. watch: the caller looks at the scene while it runs (ArmGoal.watch)."""
        goal_id = uuid.uuid4().hex[:12]
        t0 = time.perf_counter()
        state = self._state(await self._latest_state())

        start_t = state.sim_time if state is not None else 0.0
        self._clock = start_t

        def result(status: str, reason: str = "", data: dict | None = None) -> SkillResult:
            end = max(self._clock, start_t)  # a skill that only looked ends at its observation's time
            return SkillResult(
                goal_id=goal_id,
                skill=skill,
                status=status,  # type: ignore[arg-type]
                reason=reason,
                data=jsonable_dict(data or {}),
                sim_duration=end - start_t,
                wall_duration=time.perf_counter() - t0,
                sim_time=end,
            )

        sk = SKILLS.get(skill)
        if sk is None:
            return await self._report(result("refused", f"unknown skill {skill!r}; known skills: {', '.join(SKILLS)}"))
        if state is None:
            return await self._report(result("refused", f"robot {self.robot} has reported no state yet"))
        try:
            args = validate_params(sk, params, self._nameable())
            self.arm.state = state
            run = SkillRun(self.arm, sk, args)
        except SkillRefused as e:
            return await self._report(result("refused", e.reason))
        try:
            status, reason, data = await self._drive(run, task_id, watch, timeout_s)
        except SkillRefused as e:  # before its first motion: nothing moved
            return await self._report(result("refused", e.reason))
        except _Ended as e:
            status, reason, data = "failed", e.reason, {}
        finally:
            run.close()
        return await self._report(result(status, reason, data))

    async def _report(self, r: SkillResult) -> SkillResult:
        with contextlib.suppress(BusError):
            await self.bus.publish(keys.skill_result(self.robot), r)
        return r

    async def _drive(self, run: SkillRun, task_id: str | None, watch: bool, timeout_s: float) -> tuple[str, str, dict]:
        reply: Any = None
        while True:
            req = run.step(reply)
            if not isinstance(req, Request):
                return req
            if req.is_look:
                reply = await self._look()
                continue
            late: list[ArmResult] = []
            try:
                reply = await self._primitive(req.what, task_id, watch, timeout_s, late)
            except asyncio.CancelledError:
                # Preempted as its last motion arrived (a loaded machine, a short step): the skill is done, and the
                # caller is told so. Run again, it might not be the same (a grasp that closed on its object is
                # refused a second time).
                if late and late[0].status == "arrived":
                    done = run.step(late[0])
                    task = asyncio.current_task()
                    if not isinstance(done, Request) and done[0] == "succeeded" and task is not None:
                        task.uncancel()
                        return done
                raise

    async def _look(self) -> list[dict[str, Any]]:
        try:
            seen = await self.bus.query(
                keys.perception_observe(self.robot), ObserveRequest(image=False), Observation, self.query_timeout_s
            )
        except BusError as exc:
            raise _Ended(f"perception did not answer ({exc})") from None
        self._clock = max(self._clock, seen.sim_time)
        return [as_seen(o) for o in seen.objects]

    async def _primitive(
        self, p: Primitive, task_id: str | None, watch: bool, timeout_s: float, late: list[ArmResult]
    ) -> ArmResult:
        """Run one primitive on the robot; its result. Preempted, it is cancelled, and the result that comes after
        the cancel (if any) is put in `late`."""
        goal_id = uuid.uuid4().hex[:12]
        fut: asyncio.Future[ArmResult] = asyncio.get_running_loop().create_future()
        self._pending[goal_id] = fut
        try:
            await self.bus.publish(
                keys.arm_goal(self.robot), ArmGoal(goal_id=goal_id, primitive=p, task_id=task_id, watch=watch)
            )
            r = await asyncio.wait_for(asyncio.shield(fut), timeout_s)
        except (asyncio.CancelledError, TimeoutError) as exc:
            # Preempted (a monitor fired, the task ended) or out of time: stop the motion and wait until the robot
            # says it stopped, so the next goal does not find this one still running.
            await self.bus.publish(keys.arm_cancel(self.robot), ArmCancel(goal_id=goal_id, reason="preempted"))
            with contextlib.suppress(TimeoutError, asyncio.CancelledError):
                await asyncio.wait_for(asyncio.shield(fut), CANCEL_WAIT_S)
            if fut.done():
                late.append(fut.result())
                self._ended_at(fut.result())
            if isinstance(exc, TimeoutError):
                raise _Ended(
                    f"{p.kind} gave no result within {timeout_s:g} s (FB_SKILL_TIMEOUT_S; is robot-sim running?)"
                ) from None
            raise
        finally:
            self._pending.pop(goal_id, None)
        self._ended_at(r)
        if r.status in ("refused", "cancelled"):
            raise _Ended(f"the robot {'refused' if r.status == 'refused' else 'cancelled'} its {p.kind}: {r.reason}")
        return r
