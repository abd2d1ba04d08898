"""The waits that must add up: how long one language-model call, one plan and one diagnosis can take at most.

Each wait on another service is derived from that service's own settings (its client's timeout per attempt, its
retries and back-off, the structured-output fallback), so the waiter never gives up on an answer that is still on
its way: the executor's wait for a program covers the planner's queries and its calls with their repair, and its
wait for the expert covers the expert's model call. Every timeout's error names the setting to raise.
"""

from __future__ import annotations

from shared.settings import Settings

MAX_CALLS_PER_PLAN = 2  # the first answer, and one repair when it does not parse
MAX_RETRY_AFTER_S = 30.0  # a server's Retry-After is honoured up to this
PLANNER_QUERIES = 3  # before its first call the planner asks the camera, memory's context and memory's reuse
OFFLINE_CALL_S = 10.0  # the embedded offline planner and the rule engine: milliseconds, bounded generously


def llm_call_worst_s(
    timeout_s: float, retries: int, backoff_s: float, response_format: str = "text", images: str = "on"
) -> float:
    """The longest one OpenAIChat.complete can take: each of its attempts is cut at `timeout_s`; between them it
    waits its back-off (doubling) or the server's Retry-After (capped); with "auto", a refusal of structured
    output is followed by a second round in text, and a refusal of the image by a second round without it."""
    waits = sum(max(backoff_s * 2**a, MAX_RETRY_AFTER_S) for a in range(retries))
    rounds = (2 if response_format == "auto" else 1) * (2 if images == "auto" else 1)
    return rounds * ((retries + 1) * timeout_s + waits)


def vlm_call_worst_s(s: Settings) -> float:
    """One cortex call: the OpenAI-compatible client's worst case, or the embedded planner's bound."""
    if not s.vlm_base_url:
        return OFFLINE_CALL_S
    return llm_call_worst_s(s.vlm_timeout_s, s.vlm_retries, s.vlm_backoff_s, s.vlm_response_format, s.vlm_images)


def plan_budget_s(s: Settings) -> float:
    """How long the executor waits for a program: the planner's queries, then its calls (first and repair)."""
    return PLANNER_QUERIES * s.query_timeout_s + MAX_CALLS_PER_PLAN * vlm_call_worst_s(s) + s.query_timeout_s


def expert_budget_s(s: Settings) -> float:
    """How long the executor waits for a diagnosis: the expert's model call (its rules answer at once), plus the
    query's own margin."""
    if s.expert_base_url:
        model = llm_call_worst_s(s.expert_timeout_s, s.expert_retries, s.vlm_backoff_s, s.expert_response_format)
    else:
        model = 0.0
    return model + s.query_timeout_s


PLAN_SETTINGS = "FB_VLM_TIMEOUT_S, FB_VLM_RETRIES and FB_QUERY_TIMEOUT_S"
EXPERT_SETTINGS = "FB_EXPERT_TIMEOUT_S, FB_EXPERT_RETRIES and FB_QUERY_TIMEOUT_S"
