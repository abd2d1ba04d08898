"""VLM backends: any OpenAI-compatible chat-completions endpoint, and the embedded offline planner."""

from __future__ import annotations

import re
import time
from dataclasses import dataclass, field
from typing import Any, Protocol

import httpx

from shared.errors import PlannerRefused, VLMError


@dataclass(frozen=True)
class PlanContext:
    """What a backend may need beyond the chat messages (the offline planner reads it directly)."""

    instruction: str
    objects: list[str]


@dataclass(frozen=True)
class VLMAnswer:
    text: str
    latency_s: float
    usage: dict[str, int] = field(default_factory=dict)


class VLMBackend(Protocol):
    name: str
    model: str

    async def complete(self, messages: list[dict[str, Any]], ctx: PlanContext) -> VLMAnswer: ...

    async def aclose(self) -> None: ...


class OpenAIChatBackend:
    """POST {base_url}/chat/completions, as OpenAI, vLLM, Ollama and LM Studio serve it."""

    name = "openai"

    def __init__(self, base_url: str, model: str, api_key: str | None, timeout_s: float, max_tokens: int) -> None:
        self.model = model
        self.max_tokens = max_tokens
        headers = {"Authorization": f"Bearer {api_key}"} if api_key else {}
        self._client = httpx.AsyncClient(base_url=base_url, headers=headers, timeout=timeout_s)

    async def complete(self, messages: list[dict[str, Any]], ctx: PlanContext) -> VLMAnswer:
        t0 = time.perf_counter()
        body = {"model": self.model, "messages": messages, "max_tokens": self.max_tokens, "temperature": 0}
        try:
            resp = await self._client.post("/chat/completions", json=body)
        except httpx.HTTPError as exc:
            raise VLMError(f"VLM endpoint {self._client.base_url} unreachable: {type(exc).__name__}: {exc}") from None
        if resp.status_code != 200:
            raise VLMError(f"VLM endpoint answered HTTP {resp.status_code}: {resp.text[:300]}")
        try:
            data = resp.json()
            text = data["choices"][0]["message"]["content"]
            if not isinstance(text, str):
                raise TypeError("content is not a string")
        except (ValueError, KeyError, IndexError, TypeError) as exc:
            raise VLMError(f"VLM endpoint sent an answer that is not a chat completion: {exc}") from None
        raw_usage = data.get("usage") if isinstance(data, dict) else None
        usage = {k: v for k, v in raw_usage.items() if isinstance(v, int)} if isinstance(raw_usage, dict) else {}
        return VLMAnswer(text=text, latency_s=time.perf_counter() - t0, usage=usage)

    async def aclose(self) -> None:
        await self._client.aclose()


_PICK = re.compile(
    r"^\s*(?:please\s+)?(?:pick\s+up|pick|lift|grab|grasp|take|raise)\s+(?:up\s+)?(?:the\s+|a\s+)?"
    r"(?P<colour>[a-z]+)\s+(?:block|cube)(?:\s+up)?\s*[.!]?\s*$",
    re.IGNORECASE,
)


class OfflinePlanner:
    """The embedded default: writes programs for the instructions it understands, without any network.

    It answers in the same program language as a VLM, so its answer goes through the same parser.
    """

    name = "offline"
    model = "offline-rules-1"

    async def complete(self, messages: list[dict[str, Any]], ctx: PlanContext) -> VLMAnswer:
        t0 = time.perf_counter()
        text = self.program_for(ctx.instruction, ctx.objects)
        return VLMAnswer(text=text, latency_s=time.perf_counter() - t0)

    @staticmethod
    def program_for(instruction: str, objects: list[str]) -> str:
        match = _PICK.match(instruction)
        if match is None:
            raise PlannerRefused(
                f"the offline planner does not understand {instruction!r} (it knows 'pick up the <colour> block'); "
                "set FB_VLM_BASE_URL to use a VLM"
            )
        obj = f"{match.group('colour').lower()}_block"
        if objects and obj not in objects:
            raise PlannerRefused(f"there is no {obj} in the scene (objects: {', '.join(objects)})")
        return (
            "```python\n"
            "def main():\n"
            f'    locate("{obj}")\n'
            f'    move_above("{obj}")\n'
            f'    grasp("{obj}")\n'
            "    lift()\n"
            "```\n"
        )

    async def aclose(self) -> None:
        pass


def make_backend(
    base_url: str | None, model: str, api_key: str | None, timeout_s: float, max_tokens: int
) -> VLMBackend:
    if base_url:
        return OpenAIChatBackend(base_url, model, api_key, timeout_s, max_tokens)
    return OfflinePlanner()
