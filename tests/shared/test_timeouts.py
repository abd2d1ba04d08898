"""The waits add up: each waiter allows for the worst case of what it waits on, and says which setting bounds it."""

from __future__ import annotations

import asyncio
import threading
import time
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from typing import Any

import pytest

from services.executor.__main__ import config
from services.executor.het_runner import Anomaly
from services.executor.tiers import Tiers
from shared.bus import MemoryBus, MemoryHub, keys
from shared.errors import VLMError
from shared.llm import OpenAIChat
from shared.messages import DiagnoseRequest, Diagnosis
from shared.program import parse_het
from shared.settings import Settings
from shared.timeouts import MAX_CALLS_PER_PLAN, MAX_RETRY_AFTER_S, expert_budget_s, llm_call_worst_s, plan_budget_s
from tests.services.util import OBJECTS, SKILLS


def test_a_calls_worst_case_counts_every_attempt_the_waits_between_and_the_text_fallback() -> None:
    assert llm_call_worst_s(10, 0, 0.5) == 10
    assert llm_call_worst_s(10, 2, 0.5) == 3 * 10 + 2 * MAX_RETRY_AFTER_S  # a Retry-After may ask for up to that
    assert llm_call_worst_s(10, 2, 0.5, "auto") == 2 * llm_call_worst_s(10, 2, 0.5)
    client = OpenAIChat("http://127.0.0.1:9/v1", "m", None, 7.0, 64, retries=1)
    assert client.worst_case_s == llm_call_worst_s(7.0, 1, 0.5)


def test_the_executor_waits_longer_than_the_planner_and_the_expert_can_take() -> None:
    slow = Settings(
        vlm_base_url="http://127.0.0.1:9/v1",
        vlm_timeout_s=90,
        vlm_retries=3,
        expert_base_url="http://127.0.0.1:9/v1",
        expert_timeout_s=40,
        expert_retries=1,
        query_timeout_s=5,
    )
    cfg = config(slow)
    one_call = llm_call_worst_s(90, 3, slow.vlm_backoff_s, slow.vlm_response_format)
    assert cfg.plan_timeout_s == plan_budget_s(slow) > MAX_CALLS_PER_PLAN * one_call + 3 * 5  # calls, and queries
    assert cfg.expert_timeout_s == expert_budget_s(slow) > llm_call_worst_s(40, 1, slow.vlm_backoff_s)
    assert config(Settings()).expert_timeout_s == Settings().query_timeout_s  # rules answer at once
    assert cfg.skill_timeout_s == slow.skill_timeout_s and cfg.task_timeout_s == slow.task_timeout_s


def test_the_wait_for_the_expert_allows_for_its_text_fallback() -> None:
    """The expert asks for structured output first ("auto"): a server that refuses it is asked again in text."""
    s = Settings(expert_base_url="http://127.0.0.1:9/v1", expert_timeout_s=20, expert_retries=0, query_timeout_s=5)
    assert s.expert_response_format == "auto" and expert_budget_s(s) == 2 * 20 + 5
    text = Settings(**{**s.model_dump(), "expert_response_format": "text"})
    assert expert_budget_s(text) == 20 + 5


class Trickle(BaseHTTPRequestHandler):
    """Answers 200 and then one byte every 0.05 s for a long time: each read is quick, the answer never ends."""

    def log_message(self, *args: Any) -> None:
        pass

    def do_POST(self) -> None:
        self.rfile.read(int(self.headers.get("content-length", 0)))
        self.send_response(200)
        self.send_header("content-length", "100000")
        self.end_headers()
        try:
            for _ in range(2000):
                self.wfile.write(b" ")
                self.wfile.flush()
                time.sleep(0.05)
        except OSError:
            pass  # the client gave up


async def test_an_attempt_is_cut_at_its_timeout_even_when_every_read_is_quick() -> None:
    server = ThreadingHTTPServer(("127.0.0.1", 0), Trickle)
    server.daemon_threads = True
    threading.Thread(target=server.serve_forever, daemon=True).start()
    client = OpenAIChat(f"http://127.0.0.1:{server.server_address[1]}/v1", "m", None, 0.3, 64, retries=0)
    try:
        with pytest.raises(VLMError, match=r"gave no answer within 0\.3 s per attempt"):
            await client.complete([{"role": "user", "content": "hi"}])
    finally:
        await client.aclose()
        server.shutdown()
        server.server_close()


async def test_tier_two_waits_for_a_slow_expert_as_long_as_its_budget() -> None:
    """An expert slower than a short wait is given up on with the settings named; a budget that covers it hears
    its answer."""
    hub = MemoryHub()
    expert = MemoryBus(hub, "anomaly-expert")

    async def slow(req: DiagnoseRequest) -> Diagnosis:
        await asyncio.sleep(0.3)
        return Diagnosis(action="escalate", reason="the model's answer")

    expert.serve(keys.expert_diagnose(), DiagnoseRequest, slow)
    bus = MemoryBus(hub, "executor")
    program = parse_het('def main():\n    grasp("red_block")\n', SKILLS, OBJECTS)
    anomaly = Anomaly(kind="skill_failed", reason="slipped", node=next(program.block(program.entry)).id, skill="grasp")
    short: dict[str, Any] = {}
    assert await Tiers(bus, 1, 1, expert_timeout_s=0.05).recover("t1", anomaly, program, None, short) is None
    assert "did not answer" in short["diagnosis"] and "FB_EXPERT_TIMEOUT_S" in short["diagnosis"]
    assert short["expert"] == "none" and short["expert_s"] > 0  # nobody decided; how long it was waited for
    covered: dict[str, Any] = {}
    assert await Tiers(bus, 1, 1, expert_timeout_s=10.0).recover("t1", anomaly, program, None, covered) is None
    assert covered["diagnosis"] == "the model's answer"
    assert covered["expert"] == "rules" and covered["expert_s"] > 0
    await bus.close()
    await expert.close()
