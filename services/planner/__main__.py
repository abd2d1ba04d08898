"""Planner service: answers each plan request on the bus with a program."""

from __future__ import annotations

import asyncio
import logging

from services.planner.backends import make_backend
from services.planner.core import Planner, program_reply
from shared.bus import Bus, Envelope, Role, keys
from shared.bus.service import run
from shared.messages import PlanRequest
from shared.settings import Settings, cortex_latency

log = logging.getLogger("fb.planner")


class PlannerService:
    ROLE = Role.BRAIN

    def __init__(self, bus: Bus, settings: Settings) -> None:
        self.bus = bus
        self.backend = make_backend(settings)
        self.planner = Planner(
            bus,
            self.backend,
            settings.query_timeout_s,
            memory=settings.memory == "on",
            memory_tokens=settings.memory_prompt_tokens,
            latency=cortex_latency(settings),
        )
        self._tasks: set[asyncio.Task[None]] = set()

    async def start(self) -> None:
        self.bus.subscribe(keys.task_plan_request(keys.ANY_TASK), self.on_plan_request)
        log.info(
            "VLM backend: %s (%s); memory %s",
            self.backend.name,
            self.backend.model,
            "on" if self.planner.memory else "off",
        )

    def on_plan_request(self, env: Envelope) -> None:
        req = env.decode(PlanRequest)
        task = asyncio.create_task(self._plan(req))  # plans for different tasks run side by side
        self._tasks.add(task)
        task.add_done_callback(self._tasks.discard)

    async def _plan(self, req: PlanRequest) -> None:
        try:
            result = await self.planner.plan(req)
        except Exception as exc:  # the task must fail with a reason, not wait forever for a program
            log.exception("planning %s failed", req.task_id)
            result = program_reply(req, error=f"the planner failed: {type(exc).__name__}: {exc}")
        await self.bus.publish(keys.task_program(req.task_id), result)
        log.info(
            "task %s: %s after %d VLM call(s)", req.task_id, "program" if result.ok else result.error, result.vlm_calls
        )

    async def stop(self) -> None:
        for t in self._tasks:
            t.cancel()
        await self.backend.aclose()


if __name__ == "__main__":
    run("planner", PlannerService)
