"""A client for any OpenAI-compatible chat-completions endpoint (OpenAI, vLLM, Ollama, LM Studio).

Used by the cortex for the VLM and by the anomaly expert for its small language model.
"""

from __future__ import annotations

import asyncio
import re
import time
from dataclasses import dataclass, field, replace
from typing import Any

import httpx

from shared.errors import VLMError
from shared.timeouts import MAX_RETRY_AFTER_S, llm_call_worst_s


@dataclass(frozen=True)
class VLMAnswer:
    text: str
    latency_s: float
    usage: dict[str, int] = field(default_factory=dict)
    attempts: int = 1  # HTTP attempts behind this one call (retries after 429 / 5xx / timeouts)
    response_format: str = "text"  # the output mode the server answered in: json_schema, json_object or text
    image_sent: bool = False  # the answered request carried the camera image
    image_refused: bool = False  # the endpoint refused the image part first; the answer is to the text alone


RETRYABLE_STATUS = frozenset({408, 409, 429, 500, 502, 503, 504})
RESPONSE_FORMATS = ("auto", "json_schema", "json_object", "text")

# A 400/422 whose message names one of these is a server that does not do structured output (vLLM without a
# guided-decoding backend, older Ollama, LM Studio builds): "auto" then asks again in plain text.
_UNSUPPORTED = re.compile(r"response_format|json_schema|json_object|structured|guided|grammar", re.IGNORECASE)


class UnsupportedFormat(VLMError):
    """The endpoint refused the requested response_format (HTTP 400/422 naming it)."""


_IMAGE_REFUSAL = re.compile(r"image|vision|multimodal|mmproj", re.IGNORECASE)
IMAGE_MODES = ("auto", "on", "off")


class ImagesRefused(VLMError):
    """The endpoint refused the image part (an HTTP error whose message names images, vision, multimodal or an
    mmproj): a text-only model."""


def has_image(messages: list[dict[str, Any]]) -> bool:
    return any(
        isinstance(m.get("content"), list) and any(p.get("type") == "image_url" for p in m["content"]) for m in messages
    )


def text_only(messages: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """The messages with every image part left out (a content that is only text becomes one string)."""
    out = []
    for m in messages:
        content = m.get("content")
        if isinstance(content, list):
            parts = [p for p in content if p.get("type") != "image_url"]
            if all(p.get("type") == "text" for p in parts):
                content = "\n".join(str(p.get("text", "")) for p in parts)
            else:
                content = parts
        out.append({**m, "content": content})
    return out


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
        response_format: str = "text",
        json_schema: dict[str, Any] | None = None,
        images: str = "on",
    ) -> None:
        """Args:
        response_format: "json_schema" asks for an answer matching `json_schema` (OpenAI structured output),
            "json_object" for any JSON object, "text" for free text; "auto" tries json_schema and falls back
            to text, for the rest of this client's life, when the server refuses it. A call may bring a schema
            of its own (complete_with_schema), one made for its request.
        images: "on" sends the image parts, "off" leaves them out, "auto" sends them until the endpoint refuses
            one, then asks again without it and leaves them out for the rest of this client's life.
        """
        if images not in IMAGE_MODES:
            raise ValueError(f"images must be one of {', '.join(IMAGE_MODES)}, got {images!r}")
        self.images = images
        self.images_now = images != "off"
        if response_format not in RESPONSE_FORMATS:
            raise ValueError(f"response_format must be one of {', '.join(RESPONSE_FORMATS)}, got {response_format!r}")
        if response_format in ("auto", "json_schema") and json_schema is None:
            raise ValueError(f"response_format={response_format!r} needs a json_schema")
        self.response_format = response_format
        self.json_schema = json_schema
        self._format_now = "json_schema" if response_format == "auto" else response_format
        self.model = model
        self.max_tokens = max_tokens
        self.retries = retries
        self.backoff_s = backoff_s
        headers = {"Authorization": f"Bearer {api_key}"} if api_key else {}
        self.timeout_s = timeout_s
        self._client = httpx.AsyncClient(base_url=base_url, headers=headers, timeout=timeout_s)

    @property
    def worst_case_s(self) -> float:
        """The longest complete() can take (shared.timeouts): what anyone waiting on this client must allow."""
        return llm_call_worst_s(self.timeout_s, self.retries, self.backoff_s, self.response_format, self.images)

    def _delay(self, attempt: int, resp: httpx.Response | None) -> float:
        retry_after = resp.headers.get("retry-after") if resp is not None else None
        if retry_after is not None:
            try:
                return min(MAX_RETRY_AFTER_S, max(0.0, float(retry_after)))
            except ValueError:
                pass  # an HTTP date: fall back to our own backoff
        return self.backoff_s * (2**attempt)

    def _format_body(self, fmt: str, json_schema: dict[str, Any] | None) -> dict[str, Any]:
        if fmt == "json_schema":
            return {"response_format": {"type": "json_schema", "json_schema": json_schema or self.json_schema}}
        if fmt == "json_object":
            return {"response_format": {"type": "json_object"}}
        return {}

    def sends_images(self, messages: list[dict[str, Any]]) -> bool:
        """Whether the next request of these messages carries an image part."""
        return self.images_now and has_image(messages)

    async def complete(self, messages: list[dict[str, Any]]) -> VLMAnswer:
        return await self.complete_with_schema(messages, None)

    async def complete_with_schema(
        self, messages: list[dict[str, Any]], json_schema: dict[str, Any] | None
    ) -> VLMAnswer:
        """complete(), with `json_schema` (OpenAI's {"name", "schema"}) in place of the client's own for this call,
        when it asks for structured output: a schema made for the request."""
        t0 = time.perf_counter()
        if not self.images_now:
            messages = text_only(messages)
        try:
            return await self._formatted(messages, json_schema, t0)
        except ImagesRefused:
            if self.images != "auto":
                raise
            self.images_now = False  # a text-only model: ask again without the image, and from now on
            answer = await self._formatted(text_only(messages), json_schema, t0)
            return replace(answer, image_refused=True)

    async def _formatted(
        self, messages: list[dict[str, Any]], json_schema: dict[str, Any] | None, t0: float
    ) -> VLMAnswer:
        try:
            return await self._complete(messages, self._format_now, json_schema, t0)
        except UnsupportedFormat:
            if self.response_format != "auto":
                raise
            self._format_now = "text"  # this server does not do it: stop asking
            return await self._complete(messages, "text", None, t0)

    async def _complete(
        self, messages: list[dict[str, Any]], fmt: str, json_schema: dict[str, Any] | None, t0: float
    ) -> VLMAnswer:
        body = {
            "model": self.model,
            "messages": messages,
            "max_tokens": self.max_tokens,
            "temperature": 0,
            **self._format_body(fmt, json_schema),
        }
        problem = ""
        for attempt in range(self.retries + 1):
            resp: httpx.Response | None = None
            try:  # httpx's timeout bounds each read, not the whole answer: this bounds the attempt
                async with asyncio.timeout(self.timeout_s):
                    resp = await self._client.post("/chat/completions", json=body)
            except (TimeoutError, httpx.TimeoutException):
                problem = f"VLM endpoint {self._client.base_url} gave no answer within {self.timeout_s:g} s per attempt"
            except httpx.HTTPError as exc:
                problem = f"VLM endpoint {self._client.base_url} unreachable: {type(exc).__name__}: {exc}"
            else:
                if resp.status_code == 200:
                    answer = _parse_completion(resp)
                    return VLMAnswer(
                        text=answer[0],
                        latency_s=time.perf_counter() - t0,
                        usage=answer[1],
                        attempts=attempt + 1,
                        response_format=fmt,
                        image_sent=has_image(messages),
                    )
                problem = f"VLM endpoint answered HTTP {resp.status_code}: {resp.text[:300]}"
                if fmt != "text" and resp.status_code in (400, 422) and _UNSUPPORTED.search(resp.text):
                    raise UnsupportedFormat(f"{problem} (response_format {fmt} not supported)")
                if resp.status_code >= 400 and has_image(messages) and _IMAGE_REFUSAL.search(resp.text):
                    raise ImagesRefused(f"{problem} (the image part refused: set FB_VLM_IMAGES=off for this model)")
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
