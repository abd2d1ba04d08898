"""How long a model takes to think, in simulated time: a fixed part and a part per token.

In lock-step (the fast mode) the simulated world waits while the brain waits for a program or a diagnosis, however
long the machine takes; then it goes on for the modelled latency of that answer (the arm holds its pose, what it
holds stays held or slips, a temporary anomaly ends), as it would have while a real model thought. The defaults
are published figures for the models the paper used and the speed measured here of the local model:

- the cortex, GPT-4.1 over OpenAI's API: 0.52 s to the first token and 89 tokens a second written (Artificial
  Analysis's measurements, 2025); its prompt is read within the time to the first token;
- the local anomaly expert, Gemma 3 270M on llama.cpp on this project's 2 cores (docs/models.md): 160 tokens a
  second read and 40 written;
- the expert's rules and a program from memory: no model, no time.

Tokens are what the endpoint reports it used, or else an estimate from the text (`tokens`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any


def tokens(text: str) -> int:
    """A token estimate that errs high for program text (about 3.5 characters a token)."""
    return (len(text) * 2 + 6) // 7


def message_tokens(messages: list[dict[str, Any]]) -> int:
    """The estimated tokens of chat messages' text (an image's are not counted)."""
    total = 0
    for m in messages:
        content = m.get("content", "")
        if isinstance(content, str):
            total += tokens(content)
        else:
            total += sum(tokens(p.get("text", "")) for p in content if isinstance(p, dict) and p.get("type") == "text")
    return total


@dataclass(frozen=True)
class Latency:
    """fixed_s + prompt tokens / prompt_tok_per_s + completion tokens / completion_tok_per_s (a rate of 0: that part
    is in the fixed one)."""

    fixed_s: float = 0.0
    prompt_tok_per_s: float = 0.0
    completion_tok_per_s: float = 0.0

    def seconds(self, prompt_tokens: int, completion_tokens: int) -> float:
        s = self.fixed_s
        if self.prompt_tok_per_s > 0:
            s += prompt_tokens / self.prompt_tok_per_s
        if self.completion_tok_per_s > 0:
            s += completion_tokens / self.completion_tok_per_s
        return s

    def of_call(self, messages: list[dict[str, Any]], answer: str, usage: dict[str, int] | None = None) -> float:
        """One call's: the tokens the endpoint reported (usage), else those estimated from the texts."""
        usage = usage or {}
        prompt = int(usage.get("prompt_tokens") or message_tokens(messages))
        completion = int(usage.get("completion_tokens") or tokens(answer))
        return self.seconds(prompt, completion)


NONE = Latency()
GPT_4_1 = Latency(fixed_s=0.52, completion_tok_per_s=89.0)
LOCAL_GEMMA = Latency(prompt_tok_per_s=160.0, completion_tok_per_s=40.0)
