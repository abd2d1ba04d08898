"""VLM backends: any OpenAI-compatible chat-completions endpoint, and the embedded offline planner."""

from __future__ import annotations

import asyncio
import re
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

import httpx

from services.planner import offline
from shared.errors import ConfigError, VLMError
from shared.messages import Observation, VLMRequest, VLMResponse
from shared.recording import read_recording
from shared.settings import Settings


@dataclass(frozen=True)
class PlanContext:
    """What a backend may need beyond the chat messages (the offline planner reads it directly)."""

    instruction: str
    objects: list[str]
    call_index: int = 1  # this call's number within the task, replans and repairs included
    observation: Observation | None = None
    anomaly: str = ""  # set on a replan: what the local tiers could not handle


@dataclass(frozen=True)
class VLMAnswer:
    text: str
    latency_s: float
    usage: dict[str, int] = field(default_factory=dict)
    attempts: int = 1  # HTTP attempts behind this one call (retries after 429 / 5xx / timeouts)


class VLMBackend(Protocol):
    name: str
    model: str

    async def complete(self, messages: list[dict[str, Any]], ctx: PlanContext) -> VLMAnswer: ...

    async def aclose(self) -> None: ...


RETRYABLE_STATUS = frozenset({408, 409, 429, 500, 502, 503, 504})
MAX_RETRY_AFTER_S = 30.0


class OpenAIChatBackend:
    """POST {base_url}/chat/completions, as OpenAI, vLLM, Ollama and LM Studio serve it.

    Retries 429, 5xx, timeouts and dropped connections with exponential backoff (honouring Retry-After);
    any other failure, or the last retry's, is a VLMError with a readable reason.
    """

    name = "openai"

    def __init__(
        self,
        base_url: str,
        model: str,
        api_key: str | None,
        timeout_s: float,
        max_tokens: int,
        retries: int = 2,
        backoff_s: float = 0.5,
    ) -> None:
        self.model = model
        self.max_tokens = max_tokens
        self.retries = retries
        self.backoff_s = backoff_s
        headers = {"Authorization": f"Bearer {api_key}"} if api_key else {}
        self._client = httpx.AsyncClient(base_url=base_url, headers=headers, timeout=timeout_s)

    def _delay(self, attempt: int, resp: httpx.Response | None) -> float:
        retry_after = resp.headers.get("retry-after") if resp is not None else None
        if retry_after is not None:
            try:
                return min(MAX_RETRY_AFTER_S, max(0.0, float(retry_after)))
            except ValueError:
                pass  # an HTTP date: fall back to our own backoff
        return self.backoff_s * (2**attempt)

    async def complete(self, messages: list[dict[str, Any]], ctx: PlanContext) -> VLMAnswer:
        t0 = time.perf_counter()
        body = {"model": self.model, "messages": messages, "max_tokens": self.max_tokens, "temperature": 0}
        problem = ""
        for attempt in range(self.retries + 1):
            resp: httpx.Response | None = None
            try:
                resp = await self._client.post("/chat/completions", json=body)
            except httpx.HTTPError as exc:
                problem = f"VLM endpoint {self._client.base_url} unreachable: {type(exc).__name__}: {exc}"
            else:
                if resp.status_code == 200:
                    answer = _parse_completion(resp)
                    return VLMAnswer(
                        text=answer[0], latency_s=time.perf_counter() - t0, usage=answer[1], attempts=attempt + 1
                    )
                problem = f"VLM endpoint answered HTTP {resp.status_code}: {resp.text[:300]}"
                if resp.status_code not in RETRYABLE_STATUS:
                    break
            if attempt < self.retries:
                await asyncio.sleep(self._delay(attempt, resp))
        tries = f" (after {attempt + 1} attempts)" if attempt else ""
        raise VLMError(problem + tries)

    async def aclose(self) -> None:
        await self._client.aclose()


def _parse_completion(resp: httpx.Response) -> tuple[str, dict[str, int]]:
    """The text and token usage of a chat completion, or VLMError naming what is wrong with it."""
    try:
        data = resp.json()
        text = data["choices"][0]["message"]["content"]
        if not isinstance(text, str):
            raise TypeError("content is not a string")
    except (ValueError, KeyError, IndexError, TypeError) as exc:
        raise VLMError(f"VLM endpoint sent an answer that is not a chat completion: {exc!r}") from None
    raw_usage = data.get("usage") if isinstance(data, dict) else None
    usage = {k: v for k, v in raw_usage.items() if isinstance(v, int)} if isinstance(raw_usage, dict) else {}
    return text, usage


class OfflinePlanner:
    """The embedded default: services.planner.offline's rules, answering without any network."""

    name = "offline"
    model = "offline-rules-2"

    async def complete(self, messages: list[dict[str, Any]], ctx: PlanContext) -> VLMAnswer:
        t0 = time.perf_counter()
        seen = {o.name: o.position for o in ctx.observation.objects} if ctx.observation is not None else {}
        text = offline.program_for(ctx.instruction, ctx.objects, seen, ctx.anomaly)
        return VLMAnswer(text=text, latency_s=time.perf_counter() - t0)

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
    """Answers from the VLM responses recorded in an MCAP, so a recorded episode re-runs deterministically.

    A call is matched to a recorded one by its instruction and its call index within the task (1 for the
    first call, then repairs and replans); recorded answers for the same key are used in recorded order.
    """

    name = "replay"

    def __init__(self, path: Path) -> None:
        if not path.is_file():
            raise ConfigError(f"FB_VLM=replay:{path}: no such recording")
        requests: dict[tuple[str, int], dict[str, Any]] = {}
        self._answers: dict[tuple[str, int], list[dict[str, Any]]] = {}
        for m in read_recording(path):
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
        )
    return OfflinePlanner()
