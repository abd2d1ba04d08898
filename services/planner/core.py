"""The cortex's plan step: memory and observation in, one VLM call, a validated program out."""

from __future__ import annotations

import logging
import time

from services.planner.backends import PlanContext, VLMBackend
from services.planner.prompt import Replan, build_messages, without_image
from shared.bus import Bus, keys
from shared.errors import BusError, ProgramParseError, VLMError
from shared.messages import (
    ContextRequest,
    MemoryContext,
    Observation,
    ObserveRequest,
    PlanRequest,
    ProgramMessage,
    VLMRequest,
    VLMResponse,
)
from shared.program import HetProgram, extract_program_text, parse_het

log = logging.getLogger("fb.planner")

MAX_CALLS_PER_PLAN = 2  # the first answer, and one repair when it does not parse


def program_reply(
    req: PlanRequest,
    vlm_calls: int = 0,
    generation_s: float = 0.0,
    *,
    text: str = "",
    program: HetProgram | None = None,
    error: str = "",
) -> ProgramMessage:
    """The cortex's answer to `req`: ok with its program, or not ok with the error that says why there is none."""
    return ProgramMessage(
        task_id=req.task_id,
        attempt=req.attempt,
        ok=program is not None,
        text=text,
        program=program,
        error=error,
        vlm_calls=vlm_calls,
        generation_s=generation_s,
    )


class Planner:
    def __init__(self, bus: Bus, backend: VLMBackend, query_timeout_s: float) -> None:
        self.bus = bus
        self.backend = backend
        self.query_timeout_s = query_timeout_s

    async def _memory(self, req: PlanRequest) -> MemoryContext | None:
        try:
            return await self.bus.query(
                keys.memory_context(),
                ContextRequest(instruction=req.instruction, robot=req.robot),
                MemoryContext,
                self.query_timeout_s,
            )
        except BusError as exc:
            log.warning("planning %s without memory: %s", req.task_id, exc)
            return None

    async def _observe(self, req: PlanRequest) -> Observation | None:
        try:
            return await self.bus.query(
                keys.robot_observe(req.robot), ObserveRequest(), Observation, self.query_timeout_s
            )
        except BusError as exc:
            log.warning("planning %s without a camera image: %s", req.task_id, exc)
            return None

    async def plan(self, req: PlanRequest) -> ProgramMessage:
        """One VLM call (two when the first program does not parse); every request and answer is published."""
        t0 = time.perf_counter()
        memory = await self._memory(req)
        observation = await self._observe(req)
        skills = req.skills
        # Whatever the camera sees now can be named, e.g. an obstacle that appeared since the scene was loaded.
        objects = sorted(set(req.objects) | {o.name for o in observation.objects}) if observation else req.objects
        replan = Replan(req.previous_program, req.anomaly, req.history) if req.attempt > 1 else None
        repair: tuple[str, str] | None = None
        calls = 0
        error = ""
        while calls < MAX_CALLS_PER_PLAN:
            messages = build_messages(req.instruction, skills, observation, memory, repair, replan, req.workspace)
            calls += 1
            ctx = PlanContext(
                instruction=req.instruction,
                objects=objects,
                call_index=req.calls_before + calls,
                observation=observation,
                anomaly=req.anomaly if replan else "",
                workspace=req.workspace,
            )
            base = {
                "task_id": req.task_id,
                "call_index": ctx.call_index,
                "backend": self.backend.name,
                "model": self.backend.model,
            }
            await self.bus.publish(keys.vlm_request(req.task_id), VLMRequest(**base, messages=without_image(messages)))
            try:
                answer = await self.backend.complete(messages, ctx)
            except VLMError as exc:
                await self.bus.publish(keys.vlm_response(req.task_id), VLMResponse(**base, ok=False, error=str(exc)))
                return program_reply(req, calls, time.perf_counter() - t0, error=str(exc))
            await self.bus.publish(
                keys.vlm_response(req.task_id),
                VLMResponse(
                    **base,
                    ok=True,
                    text=answer.text,
                    latency_s=answer.latency_s,
                    usage=answer.usage,
                    attempts=answer.attempts,
                    response_format=answer.response_format,
                ),
            )
            try:
                text = extract_program_text(answer.text)
                program = parse_het(text, skills, objects or None)
            except ProgramParseError as exc:
                error = f"the program was rejected: {exc}"
                repair = (answer.text, str(exc))
                continue
            return program_reply(req, calls, time.perf_counter() - t0, text=text, program=program)
        return program_reply(req, calls, time.perf_counter() - t0, error=error)
