"""The cortex's plan step: memory and observation in, one VLM call, a validated program out."""

from __future__ import annotations

import logging
import re
import time
from typing import Any

from services.planner.backends import PlanContext, VLMBackend
from services.planner.prompt import Replan, build_messages, without_image
from shared.bus import Bus, keys
from shared.errors import BusError, ProgramParseError, VLMError
from shared.latency import GPT_4_1, Latency
from shared.messages import (
    ContextRequest,
    MemoryContext,
    MemoryFunction,
    Observation,
    ObserveRequest,
    PlanRequest,
    ProgramMessage,
    ReuseAnswer,
    ReuseRequest,
    VLMRequest,
    VLMResponse,
)
from shared.program import HetProgram, extract_program_text, flat_violation, parse_het
from shared.timeouts import MAX_CALLS_PER_PLAN

log = logging.getLogger("fb.planner")

MEMORY_TOKENS = 1500  # the memory part of a prompt, at most


DONE = re.compile(r"(def main\(\):\s*)?done\(\)")  # a stepwise answer: the task is complete
_DEF = re.compile(r"^def ([A-Za-z_][A-Za-z0-9_]*)\(", re.MULTILINE)
_CALL = re.compile(r"\b([A-Za-z_][A-Za-z0-9_]*)\(")


def with_functions(text: str, functions: list[MemoryFunction]) -> str:
    """The program with the definitions of the memory functions it calls and does not define appended, so the
    parser checks those calls like any composite's."""
    defined, called = set(_DEF.findall(text)), set(_CALL.findall(text))
    extra = [f.definition.strip() for f in functions if f.name in called and f.name not in defined]
    return text.rstrip() + "\n\n" + "\n\n".join(extra) + "\n" if extra else text


def program_reply(
    req: PlanRequest,
    vlm_calls: int = 0,
    generation_s: float = 0.0,
    *,
    modelled_s: float = 0.0,
    text: str = "",
    program: HetProgram | None = None,
    error: str = "",
    source: dict[str, Any] | None = None,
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
        modelled_s=modelled_s,
        plan_source=source or {"kind": "vlm"},
    )


class Planner:
    def __init__(
        self,
        bus: Bus,
        backend: VLMBackend,
        query_timeout_s: float,
        memory: bool = True,
        memory_tokens: int = MEMORY_TOKENS,
        latency: Latency = GPT_4_1,
    ) -> None:
        """Args:
        memory: ask the hippocampus for context and for a stored program (off: the ablation without HIMM).
        memory_tokens: the hard cap on the memory part of a prompt.
        latency: the model's latency in simulated time (shared.latency): each answer's is in its reply.
        """
        self.bus = bus
        self.latency = latency
        self.backend = backend
        self.query_timeout_s = query_timeout_s
        self.memory = memory
        self.memory_tokens = memory_tokens

    async def _memory(self, req: PlanRequest) -> MemoryContext | None:
        if not (self.memory and req.memory) or req.programs == "stepwise":
            return None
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
                keys.perception_observe(req.robot), ObserveRequest(), Observation, self.query_timeout_s
            )
        except BusError as exc:
            log.warning("planning %s without a camera image: %s", req.task_id, exc)
            return None

    async def _reuse(self, req: PlanRequest, objects: list[str], t0: float) -> ProgramMessage | None:
        """A task's first plan from a stored program, with no VLM call: only when memory has one for the
        instruction's signature and it parses and checks against the skills and the scene now."""
        if not (self.memory and req.memory and req.reuse) or req.attempt > 1 or req.programs == "stepwise":
            return None
        try:
            answer = await self.bus.query(
                keys.memory_reuse(),
                ReuseRequest(task_id=req.task_id, instruction=req.instruction, robot=req.robot, objects=objects),
                ReuseAnswer,
                self.query_timeout_s,
            )
        except BusError as exc:
            log.warning("no reuse for %s: %s", req.task_id, exc)
            return None
        if not answer.program:
            log.info("task %s: %s", req.task_id, answer.why)
            return None
        try:
            program = parse_het(answer.program, req.skills, objects or None)
        except ProgramParseError as exc:
            log.warning("task %s: the stored program %s does not fit here: %s", req.task_id, answer.source, exc)
            return None
        if req.programs == "flat" and flat_violation(program) is not None:
            log.info("task %s: the stored program %s is a tree; a flat one is asked for", req.task_id, answer.source)
            return None
        source = {"kind": "memory", "signature": answer.signature, **answer.source}
        return program_reply(req, 0, time.perf_counter() - t0, text=answer.program, program=program, source=source)

    async def plan(self, req: PlanRequest) -> ProgramMessage:
        """A stored program where memory has one (no call), else one VLM call (two when the first program does not
        parse); every request and answer is published."""
        t0 = time.perf_counter()
        observation = await self._observe(req)
        skills = req.skills
        # Whatever the camera sees now can be named, e.g. an obstacle that appeared since the scene was loaded.
        objects = sorted(set(req.objects) | {o.name for o in observation.objects}) if observation else req.objects
        reused = await self._reuse(req, objects, t0)
        if reused is not None:
            return reused
        memory = await self._memory(req)
        if memory is not None and not req.memory_context:  # memory's split: its context out of the prompt ...
            memory = memory.model_copy(update={"entries": [], "recent": [], "lessons": []})  # ... its skills stay
        if memory is not None and not req.skill_pool:  # the ablation without the skill pool: nothing to call
            memory = memory.model_copy(update={"functions": []})
        replan = Replan(req.previous_program, req.anomaly, req.history) if req.attempt > 1 else None
        repair: tuple[str, str] | None = None
        calls = 0
        modelled = 0.0  # the calls' modelled latency (shared.latency), an error's included
        error = ""
        while calls < MAX_CALLS_PER_PLAN:
            messages = build_messages(
                req.instruction,
                skills,
                observation,
                memory,
                repair,
                replan if req.programs != "stepwise" else None,
                req.workspace,
                self.memory_tokens,
                programs=req.programs,
                done=req.history,
            )
            calls += 1
            ctx = PlanContext(
                instruction=req.instruction,
                objects=objects,
                call_index=req.calls_before + calls,
                observation=observation,
                anomaly=req.anomaly if replan else "",
                workspace=req.workspace,
                skills=[f for f in memory.functions if f.kind == "skill"] if memory else [],
                programs=req.programs,
                done=list(req.history) if req.programs == "stepwise" else [],
            )
            base = {
                "task_id": req.task_id,
                "call_index": ctx.call_index,
                "backend": self.backend.name,
                "model": self.backend.model,
            }
            image = self.backend.sends_images(messages)
            await self.bus.publish(
                keys.vlm_request(req.task_id), VLMRequest(**base, messages=without_image(messages), image=image)
            )
            try:
                answer = await self.backend.complete(messages, ctx)
            except VLMError as exc:
                await self.bus.publish(keys.vlm_response(req.task_id), VLMResponse(**base, ok=False, error=str(exc)))
                return program_reply(req, calls, time.perf_counter() - t0, modelled_s=modelled, error=str(exc))
            call_s = self.latency.of_call(messages, answer.text, answer.usage)
            modelled += call_s
            await self.bus.publish(
                keys.vlm_response(req.task_id),
                VLMResponse(
                    **base,
                    ok=True,
                    text=answer.text,
                    latency_s=answer.latency_s,
                    modelled_s=call_s,
                    usage=answer.usage,
                    attempts=answer.attempts,
                    response_format=answer.response_format,
                    image_sent=answer.image_sent,
                    image_refused=answer.image_refused,
                ),
            )
            if answer.image_refused:
                log.warning("task %s: the VLM endpoint refused the image; it gets text alone from now on", req.task_id)
            source = {
                "kind": "replay" if self.backend.name == "replay" else "vlm",
                "backend": self.backend.name,
                "model": self.backend.model,
                "image": answer.image_sent,
            }
            if req.programs == "stepwise" and DONE.fullmatch(extract_program_text(answer.text).strip()):
                reply = program_reply(
                    req, calls, time.perf_counter() - t0, modelled_s=modelled, text="done()", source=source
                )
                return reply.model_copy(update={"ok": True, "done": True})
            try:
                text = with_functions(extract_program_text(answer.text), memory.functions if memory else [])
                program = parse_het(text, skills, objects or None)
                if req.programs != "tree":
                    why = flat_violation(program, max_calls=1 if req.programs == "stepwise" else None)
                    if why is not None:
                        shape = "one skill call" if req.programs == "stepwise" else "a flat sequence of skill calls"
                        raise ProgramParseError(f"{shape} is asked for, and {why}")
            except ProgramParseError as exc:
                error = f"the program was rejected: {exc}"
                repair = (answer.text, str(exc))
                continue
            return program_reply(
                req, calls, time.perf_counter() - t0, modelled_s=modelled, text=text, program=program, source=source
            )
        return program_reply(req, calls, time.perf_counter() - t0, modelled_s=modelled, error=error)
