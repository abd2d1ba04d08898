"""The anomaly expert's language-model backend against a real local server speaking the OpenAI protocol."""

from __future__ import annotations

import json
from collections.abc import Iterator
from typing import Any

import pytest

from services.anomaly_expert.core import diagnose
from services.anomaly_expert.llm import DIAGNOSIS_SCHEMA, EXPERT_SKILLS, MAX_STEPS, LLMExpert, parse_diagnosis
from shared.latency import LOCAL_GEMMA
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
        self.refuse_format = False  # answer 400 naming response_format, as a server without structured output
        self.asked: list[dict[str, Any]] = []
        self.http = FakeHTTP(self._post)
        self.url = self.http.url

    def _post(self, path: str, headers: dict[str, str], body: bytes) -> tuple[int, bytes, dict[str, str]]:
        self.asked.append(json.loads(body))
        if self.refuse_format and "response_format" in self.asked[-1]:
            return 400, b'{"error": "response_format is not supported"}', {}
        reply = {"choices": [{"message": {"role": "assistant", "content": self.content}}], "usage": {}}
        return self.status, json.dumps(reply).encode(), {}


@pytest.fixture
def small_model() -> Iterator[SmallModel]:
    m = SmallModel()
    yield m
    m.http.close()


SKILLS = {name: EXPERT_SKILLS[name] for name in ("locate", "grasp", "lift", "open_gripper")}


def expert(url: str, response_format: str = "auto") -> LLMExpert:
    backend = OpenAIChat(
        url, "small", None, 2.0, 192, retries=0, response_format=response_format, json_schema=DIAGNOSIS_SCHEMA
    )
    return LLMExpert(backend, SKILLS)


async def test_the_model_s_diagnosis_is_used(small_model: SmallModel) -> None:
    e = expert(small_model.url)
    d = await e.diagnose(REQ)
    await e.aclose()
    assert (d.action, d.reason) == ("reorganize", GOOD["reason"])
    assert [s["skill"] for s in d.steps] == ["locate", "grasp"]
    assert d.decided_by == "llm:small" and d.model_refused == ""
    [asked] = small_model.asked
    assert asked["messages"][1]["content"] == (
        'failed: grasp(object="red_block"): nothing grasped; holding: nothing; objects: red_block, blue_block.'
    )
    assert asked["max_tokens"] == 192


async def test_a_diagnosis_carries_its_model_s_latency_and_the_rules_take_none(small_model: SmallModel) -> None:
    """In simulated time (shared.latency): the local model's measured speed by default, from the tokens estimated
    from the texts (this server reports no usage)."""
    e = expert(small_model.url)
    d = await e.diagnose(REQ)
    await e.aclose()
    [asked] = small_model.asked
    expected = LOCAL_GEMMA.of_call(asked["messages"], small_model.content)
    assert d.modelled_s == pytest.approx(expected) and expected > 1.0  # 40 tokens a second written
    assert diagnose(REQ).modelled_s == 0.0


async def test_the_answer_is_asked_for_in_a_schema_of_this_scene_and_these_skills(small_model: SmallModel) -> None:
    """Structured output: the server can write nothing but a short diagnosis naming the scene's objects."""
    e = expert(small_model.url)
    await e.diagnose(REQ)
    await e.aclose()
    [asked] = small_model.asked
    schema = asked["response_format"]["json_schema"]["schema"]
    assert asked["response_format"]["type"] == "json_schema"
    assert schema["properties"]["action"]["enum"] == ["reorganize", "escalate"]  # a plain retry is refused anyway
    steps = schema["properties"]["steps"]
    assert steps["maxItems"] == MAX_STEPS
    calls = steps["items"]["anyOf"]
    assert [c["properties"]["skill"]["const"] for c in calls[:-1]] == list(SKILLS)
    assert calls[0]["properties"]["args"]["properties"]["object"]["enum"] == ["red_block", "blue_block"]
    assert calls[-1] == {"const": {"skill": "grasp", "args": {"object": "red_block"}}}  # the failed step as it was


async def test_a_server_without_structured_output_is_asked_again_in_text(small_model: SmallModel) -> None:
    small_model.refuse_format = True
    e = expert(small_model.url)
    d = await e.diagnose(REQ)
    await e.aclose()
    first, second = small_model.asked
    assert "response_format" in first and "response_format" not in second
    assert d.decided_by == "llm:small"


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
        ({"action": "reorganize", "reason": "r", "steps": [_step("locate", object="red_block")]}, "does not redo"),
        ({"action": "reorganize", "reason": "r", "steps": [_step("grasp", object="blue_block")]}, "does not redo"),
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


SLIP = DiagnoseRequest(
    task_id="t",
    skill="lift",
    reason="red_block is no longer held after lift (post-condition holding('red_block') is false)",
    held="red_block",
    objects=["red_block", "blue_block"],
)


@pytest.mark.parametrize(
    ("steps", "why"),
    [
        ([_step("open_gripper"), _step("locate", object="red_block")], "does not redo the failed step lift()"),
        ([_step("open_gripper"), _step("lift")], "does not grasp red_block again before it redoes lift()"),
        ([_step("lift"), _step("grasp", object="red_block")], "does not grasp red_block again before it redoes"),
    ],
)
async def test_a_recovery_from_a_loss_must_pick_it_up_and_redo_the_step(
    small_model: SmallModel, steps: list[dict[str, object]], why: str
) -> None:
    small_model.content = json.dumps({"action": "reorganize", "reason": "r", "steps": steps})
    e = expert(small_model.url)
    d = await e.diagnose(SLIP)
    await e.aclose()
    assert d.decided_by == "rules" and why in d.model_refused, d.model_refused
    assert [s["skill"] for s in d.steps] == ["open_gripper", "home", "locate", "move_above", "grasp", "lift"]


async def test_a_recovery_from_a_loss_that_picks_it_up_and_redoes_the_step_is_used(small_model: SmallModel) -> None:
    steps = [
        _step("open_gripper"),
        _step("locate", object="red_block"),
        _step("grasp", object="red_block"),
        _step("lift"),
    ]
    small_model.content = json.dumps({"action": "reorganize", "reason": "fell: again", "steps": steps})
    e = expert(small_model.url)
    d = await e.diagnose(SLIP)
    await e.aclose()
    assert d.decided_by == "llm:small" and d.steps == steps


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
