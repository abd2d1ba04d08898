"""The anomaly expert's language-model backend against a real local server speaking the OpenAI protocol."""

from __future__ import annotations

import json
from collections.abc import Iterator
from typing import Any

import pytest

from services.anomaly_expert.llm import LLMExpert, parse_diagnosis
from shared.llm import OpenAIChat
from shared.messages import DiagnoseRequest
from tests.services.util import FakeHTTP

REQ = DiagnoseRequest(
    task_id="t",
    skill="grasp",
    params={"object": "red_block"},
    reason="nothing grasped",
    objects=["red_block", "blue_block"],
)
GOOD = {
    "action": "reorganize",
    "reason": "the block was missed: look again and grasp",
    "steps": [
        {"skill": "locate", "args": {"object": "red_block"}},
        {"skill": "grasp", "args": {"object": "red_block"}},
    ],
}


class SmallModel:
    """POST /v1/chat/completions answering `content` (or an HTTP error), keeping what it was asked."""

    def __init__(self) -> None:
        self.content = json.dumps(GOOD)
        self.status = 200
        self.asked: list[dict[str, Any]] = []
        self.http = FakeHTTP(self._post)
        self.url = self.http.url

    def _post(self, path: str, headers: dict[str, str], body: bytes) -> tuple[int, bytes, dict[str, str]]:
        self.asked.append(json.loads(body))
        reply = {"choices": [{"message": {"role": "assistant", "content": self.content}}], "usage": {}}
        return self.status, json.dumps(reply).encode(), {}


@pytest.fixture
def small_model() -> Iterator[SmallModel]:
    m = SmallModel()
    yield m
    m.http.close()


def expert(url: str) -> LLMExpert:
    return LLMExpert(OpenAIChat(url, "small", None, 2.0, 256, retries=0), ["locate", "grasp"])


async def test_the_model_s_diagnosis_is_used(small_model: SmallModel) -> None:
    e = expert(small_model.url)
    d = await e.diagnose(REQ)
    await e.aclose()
    assert (d.action, d.reason) == ("reorganize", GOOD["reason"])
    assert [s["skill"] for s in d.steps] == ["locate", "grasp"]
    assert d.decided_by == "llm:small" and d.model_refused == ""
    [asked] = small_model.asked
    detail = json.loads(asked["messages"][1]["content"])
    assert (detail["failed_skill"], detail["reason"]) == ("grasp", "nothing grasped")
    assert detail["scene_objects"] == ["red_block", "blue_block"]


@pytest.mark.parametrize(
    ("content", "status"),
    [("I think you should retry.", 200), ('{"action": "dance", "reason": "x"}', 200), ("{}", 500)],
)
async def test_a_bad_answer_falls_back_to_the_rules(small_model: SmallModel, content: str, status: int) -> None:
    small_model.content, small_model.status = content, status
    e = expert(small_model.url)
    d = await e.diagnose(REQ)
    await e.aclose()
    assert d.action == "reorganize" and "rules; the model failed" in d.reason  # the grasp rule answered
    assert d.decided_by == "rules" and d.model_refused


def _step(skill: str, **args: object) -> dict[str, object]:
    return {"skill": skill, "args": args}


@pytest.mark.parametrize(
    ("answer", "why"),
    [
        ({"action": "retry", "reason": "try again"}, "a plain retry"),
        ({"action": "reorganize", "reason": "r", "steps": []}, "no steps"),
        ({"action": "reorganize", "reason": "r", "steps": [_step("teleport", object="red_block")]}, "unknown skill"),
        ({"action": "reorganize", "reason": "r", "steps": [_step("grasp", object="purple_block")]}, "not in the scene"),
        ({"action": "reorganize", "reason": "r", "steps": [_step("grasp", object=["red_block"])]}, "plain value"),
    ],
)
async def test_an_answer_the_executor_cannot_act_on_falls_back_to_the_rules(
    small_model: SmallModel, answer: dict[str, object], why: str
) -> None:
    small_model.content = json.dumps(answer)
    e = expert(small_model.url)
    d = await e.diagnose(REQ)
    await e.aclose()
    assert d.decided_by == "rules" and why in d.model_refused, d.model_refused
    assert d.action == "reorganize" and [s["skill"] for s in d.steps][-1] == "grasp"  # the grasp rule answered


async def test_the_model_may_escalate(small_model: SmallModel) -> None:
    small_model.content = json.dumps({"action": "escalate", "reason": "the block is gone: replan"})
    e = expert(small_model.url)
    d = await e.diagnose(REQ)
    await e.aclose()
    assert (d.action, d.decided_by) == ("escalate", "llm:small")


async def test_an_unreachable_model_falls_back_to_the_rules() -> None:
    e = expert("http://127.0.0.1:9/v1")
    d = await e.diagnose(REQ)
    await e.aclose()
    assert "rules; the model failed" in d.reason


def test_steps_must_name_a_skill() -> None:
    with pytest.raises(ValueError, match="a step must be"):
        parse_diagnosis('{"action": "reorganize", "reason": "r", "steps": [{"args": {}}]}')
