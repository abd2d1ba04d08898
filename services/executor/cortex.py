"""The executor's way to the cortex: a PlanRequest, the program that answers it, and the time a model thinks.

The planner answers on the task's program key; a program may come before the executor waits for it (a replay),
so each (task, attempt) has a future from whichever comes first. While it waits, the world waits too (lock-step:
`thinking`); once the answer is in, the world goes on for its modelled latency before the program is acted on.
"""

from __future__ import annotations

import asyncio
from collections.abc import Awaitable, Callable

from services.executor.lockstep import Lockstep
from services.executor.run import Run, TaskFailed
from services.executor.senses import Senses
from services.executor.skills import skill_specs
from shared.bus import Bus, Envelope, keys
from shared.messages import PlanRequest, ProgramMessage, RobotInfo
from shared.program import HetProgram, to_text
from shared.timeouts import PLAN_SETTINGS

MAX_PENDING_PROGRAMS = 256

Event = Callable[..., Awaitable[None]]  # Executor.event(task_id, kind, message, status=None, **data)


class Cortex:
    """One executor's programs from the planner: asked for, waited for, and thought about in simulated time."""

    def __init__(
        self, bus: Bus, senses: Senses, lockstep: Lockstep, plan_timeout_s: float, model_latency: str = "modelled"
    ) -> None:
        self.bus = bus
        self.senses = senses
        self.lockstep = lockstep
        self.plan_timeout_s = plan_timeout_s
        self.model_latency = model_latency  # "modelled": in lock-step the world goes on for each answer's latency
        self.programs: dict[tuple[str, int], asyncio.Future[ProgramMessage]] = {}

    def start(self) -> None:
        self.bus.subscribe(keys.task_program(keys.ANY_TASK), self.on_program)

    def forget(self, task_id: str) -> None:
        """The task ended: its programs, come or not, are no one's."""
        for key in [k for k in self.programs if k[0] == task_id]:
            del self.programs[key]

    def future(self, task_id: str, attempt: int) -> asyncio.Future[ProgramMessage]:
        fut = self.programs.get((task_id, attempt))
        if fut is None:
            if len(self.programs) >= MAX_PENDING_PROGRAMS:
                # Forget the oldest program nobody waits for (another robot's, or one whose request never came);
                # a future still pending is the running task's.
                stray = next((k for k, f in self.programs.items() if f.done()), None)
                if stray is not None:
                    self.programs.pop(stray)
            fut = asyncio.get_running_loop().create_future()
            self.programs[(task_id, attempt)] = fut
        return fut

    def on_program(self, env: Envelope) -> None:
        msg = env.decode(ProgramMessage)
        fut = self.future(msg.task_id, msg.attempt)  # a program may arrive before its request (replay)
        if not fut.done():
            fut.set_result(msg)

    async def think(self, seconds: float, since: float) -> None:
        """A model's answer came: in lock-step, the world goes on for its modelled latency first (FB_MODEL_LATENCY)."""
        if self.model_latency == "modelled":
            await self.senses.think(seconds, since)

    async def plan(
        self,
        run: Run,
        info: RobotInfo,
        objects: list[str],
        event: Event,
        anomaly: str = "",
        previous: str = "",
        history: list[str] | None = None,
    ) -> HetProgram | None:
        """Ask the cortex (one PlanRequest; the planner may call the VLM twice to repair); count its calls."""
        req = run.req
        run.attempt += 1
        asked = self.senses.sim_time()
        await self.bus.publish(
            keys.task_plan_request(req.task_id),
            PlanRequest(
                task_id=req.task_id,
                robot=req.robot,
                instruction=req.instruction,
                skills=skill_specs(),
                objects=objects,
                workspace=info.workspace,
                attempt=run.attempt,
                previous_program=previous,
                anomaly=anomaly,
                history=run.history if history is None else history,
                calls_before=run.vlm_calls,
                programs=req.brain.programs,
                memory=req.brain.memory,
                memory_context=req.brain.memory_context,
                reuse=req.brain.reuse,
                skill_pool=req.brain.skill_pool,
            ),
        )
        try:
            with self.lockstep.thinking():  # the world waits for the cortex (its latency, modelled, comes after)
                msg = await asyncio.wait_for(asyncio.shield(self.future(req.task_id, run.attempt)), self.plan_timeout_s)
        except TimeoutError:
            raise TaskFailed(
                f"no program within {self.plan_timeout_s:g} s, the planner's worst case from "
                f"{PLAN_SETTINGS} (is the planner running? a slow model: raise FB_VLM_TIMEOUT_S)"
            ) from None
        run.vlm_calls += msg.vlm_calls
        run.report.timings["generation_s"] = run.report.timings.get("generation_s", 0.0) + msg.generation_s
        run.report.timings["modelled_s"] = run.report.timings.get("modelled_s", 0.0) + msg.modelled_s
        await self.think(msg.modelled_s, asked)
        if msg.ok and msg.done:
            if req.brain.programs != "stepwise":
                raise TaskFailed("the cortex answered 'done' where a program was asked for (only a stepwise run asks)")
            await event(req.task_id, "info", "the cortex says the task is done", vlm_calls=run.vlm_calls)
            return None
        if not msg.ok or msg.program is None:
            raise TaskFailed(msg.error or "the cortex sent no program")
        run.program_text = msg.text
        if run.attempt == 1:
            run.first_program, run.plan_source = to_text(msg.program), dict(msg.plan_source)
        await event(
            req.task_id,
            "program",
            f"attempt {run.attempt}: {len(msg.program.nodes)} nodes, {msg.program.lines_of_code} lines",
            text=msg.text,
            lines_of_code=msg.program.lines_of_code,
            vlm_calls=run.vlm_calls,
            attempt=run.attempt,
            monitors=[m.name for m in msg.program.monitors],
            plan_source=msg.plan_source,
        )
        return msg.program
