"""VLM backends: any OpenAI-compatible chat-completions endpoint, and the embedded offline planner."""

from __future__ import annotations

import re
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

from services.planner import baselines, offline
from shared.errors import ConfigError, VLMError
from shared.llm import OpenAIChat, VLMAnswer
from shared.messages import MemoryFunction, Observation, VLMRequest, VLMResponse, Workspace
from shared.program import PROGRAM_SCHEMA
from shared.recording import BrainTopics, RecordingError, read_recordings, recording_files
from shared.settings import Settings


@dataclass(frozen=True)
class PlanContext:
    """What a backend may need beyond the chat messages (the offline planner reads it directly)."""

    instruction: str
    objects: list[str]
    call_index: int = 1  # this call's number within the task, replans and repairs included
    observation: Observation | None = None
    anomaly: str = ""  # set on a replan: what the local tiers could not handle
    workspace: Workspace | None = None  # where the tool may go
    skills: list[MemoryFunction] = field(default_factory=list)  # the learned skills the prompt offers
    programs: str = "tree"  # tree, flat (skill calls only) or stepwise (the next call alone)
    done: list[str] = field(default_factory=list)  # stepwise: the calls made so far, each failed one marked


class VLMBackend(Protocol):
    name: str
    model: str

    async def complete(self, messages: list[dict[str, Any]], ctx: PlanContext) -> VLMAnswer: ...

    def sends_images(self, messages: list[dict[str, Any]]) -> bool:
        """Whether a request of these messages would carry the camera image."""
        ...

    async def aclose(self) -> None: ...


class OpenAIChatBackend(OpenAIChat):
    """The VLM behind an OpenAI-compatible endpoint, as the cortex's backend."""

    name = "openai"

    async def complete(self, messages: list[dict[str, Any]], ctx: PlanContext | None = None) -> VLMAnswer:
        return await super().complete(messages)


class OfflinePlanner:
    """The embedded default: services.planner.offline's rules, answering without any network."""

    name = "offline"
    model = "offline-rules-2"

    async def complete(self, messages: list[dict[str, Any]], ctx: PlanContext) -> VLMAnswer:
        t0 = time.perf_counter()
        seen = {o.name: o.position for o in ctx.observation.objects} if ctx.observation is not None else {}
        obs = ctx.observation.objects if ctx.observation is not None else []
        extents = {o.name: o.extent for o in obs if o.extent is not None}
        if ctx.programs == "stepwise":
            text = baselines.next_step(ctx.instruction, ctx.objects, ctx.done, seen, ctx.workspace, extents)
        else:
            text = offline.program_for(
                ctx.instruction, ctx.objects, seen, ctx.anomaly, ctx.workspace, extents, learned=ctx.skills
            )
            if ctx.programs == "flat":
                text = baselines.flat_program(text)
        return VLMAnswer(text=text, latency_s=time.perf_counter() - t0)

    def sends_images(self, messages: list[dict[str, Any]]) -> bool:
        return False  # it reads the scene's objects, not the image

    @staticmethod
    def program_for(instruction: str, objects: list[str]) -> str:
        return offline.program_for(instruction, objects)

    async def aclose(self) -> None:
        pass


_INSTRUCTION = re.compile(r"^Instruction: (.*)$", re.MULTILINE)


def instruction_of(messages: list[dict[str, Any]]) -> str | None:
    """The instruction line of a prompt built by prompt.build_messages."""
    for m in messages:
        content = m.get("content")
        parts = content if isinstance(content, list) else [{"type": "text", "text": content}]
        for p in parts:
            if isinstance(p, dict) and p.get("type") == "text" and isinstance(p.get("text"), str):
                found = _INSTRUCTION.findall(p["text"])
                if found:
                    return str(found[-1])
    return None


class ReplayBackend:
    """Answers from the VLM responses in MCAP recordings, so a recorded episode re-runs deterministically.

    A call is matched to a recorded one by its instruction and its call index within the task (1 for the
    first call, then repairs and replans); recorded answers for the same key are used in recorded order.
    """

    name = "replay"

    def __init__(self, path: Path) -> None:
        try:  # a file, or a folder of the files a run rolled over to; one cut by a crash up to its last chunk
            recorded = read_recordings(recording_files([path]), BrainTopics())  # the brain's topics only
        except RecordingError as exc:
            raise ConfigError(f"FB_VLM=replay:{path}: {exc}") from None
        requests: dict[tuple[str, int], dict[str, Any]] = {}
        self._answers: dict[tuple[str, int], list[dict[str, Any]]] = {}
        for m in recorded:
            if m.schema == VLMRequest.schema_id():
                r = m.json()
                requests[(r["task_id"], r["call_index"])] = r
            elif m.schema == VLMResponse.schema_id():
                r = m.json()
                req = requests.get((r["task_id"], r["call_index"]))
                instruction = instruction_of(req["messages"]) if req else None
                if instruction is not None:
                    self._answers.setdefault((instruction, r["call_index"]), []).append(r)
        self.model = f"replay:{path.name}"
        self.recorded = sum(len(v) for v in self._answers.values())

    async def complete(self, messages: list[dict[str, Any]], ctx: PlanContext) -> VLMAnswer:
        queue = self._answers.get((ctx.instruction, ctx.call_index))
        if not queue:
            raise VLMError(f"the recording has no VLM answer to {ctx.instruction!r} (call {ctx.call_index})")
        r = queue.pop(0)
        if not r["ok"]:
            raise VLMError(f"(recorded) {r['error']}")
        return VLMAnswer(text=r["text"], latency_s=0.0, usage=dict(r.get("usage") or {}))

    def sends_images(self, messages: list[dict[str, Any]]) -> bool:
        return False  # it sends nothing: the recorded answers come back

    async def aclose(self) -> None:
        pass


def make_backend(settings: Settings) -> VLMBackend:
    """FB_VLM=replay:FILE, else FB_VLM_BASE_URL's endpoint, else the offline planner."""
    if settings.vlm is not None:
        return ReplayBackend(Path(settings.vlm.removeprefix("replay:").strip()))
    if settings.vlm_base_url:
        return OpenAIChatBackend(
            settings.vlm_base_url,
            settings.vlm_model,
            settings.vlm_api_key,
            settings.vlm_timeout_s,
            settings.vlm_max_tokens,
            retries=settings.vlm_retries,
            backoff_s=settings.vlm_backoff_s,
            response_format=settings.vlm_response_format,
            json_schema=PROGRAM_SCHEMA,
            images=settings.vlm_images,
        )
    return OfflinePlanner()
