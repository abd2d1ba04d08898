"""A client for any OpenAI-compatible chat-completions endpoint (OpenAI, vLLM, Ollama, LM Studio).

Used by the cortex for the VLM and by the anomaly expert for its small language model.
"""

from __future__ import annotations

import asyncio
import time
from dataclasses import dataclass, field
from typing import Any

import httpx

from shared.errors import VLMError


@dataclass(frozen=True)
class VLMAnswer:
    text: str
    latency_s: float
    usage: dict[str, int] = field(default_factory=dict)
    attempts: int = 1  # HTTP attempts behind this one call (retries after 429 / 5xx / timeouts)


RETRYABLE_STATUS = frozenset({408, 409, 429, 500, 502, 503, 504})
MAX_RETRY_AFTER_S = 30.0


class OpenAIChat:
    """POST {base_url}/chat/completions, as OpenAI, vLLM, Ollama and LM Studio serve it.

    Retries 429, 5xx, timeouts and dropped connections with exponential backoff (honouring Retry-After);
    any other failure, or the last retry's, is a VLMError with a readable reason.
    """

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

    async def complete(self, messages: list[dict[str, Any]]) -> VLMAnswer:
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
