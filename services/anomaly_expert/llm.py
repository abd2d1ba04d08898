"""The anomaly expert's second backend: a small language model behind an OpenAI-compatible endpoint.

It is sent the same diagnosis request as the rule engine and must answer with a JSON diagnosis. An answer
that is not one (or no answer) falls back to the rule engine, and the diagnosis says so.
"""

from __future__ import annotations

import json
import re
from typing import Any

from pydantic import ValidationError

from services.anomaly_expert.core import diagnose
from shared.errors import VLMError
from shared.llm import OpenAIChat
from shared.messages import DiagnoseRequest, Diagnosis

SYSTEM = """You are the local anomaly expert of a robot arm. A step of its program failed.
Decide whether re-ordering or repeating skill calls can recover ("reorganize", with the steps to run in
place of the failed one), whether simply running it again will do ("retry"), or whether the planner must
write a new program ("escalate"). Answer with one JSON object only:
{"action": "reorganize" | "retry" | "escalate", "reason": "...", "steps": [{"skill": "...", "args": {...}}]}"""

_JSON = re.compile(r"\{.*\}", re.DOTALL)


def messages_for(req: DiagnoseRequest, skills: list[str]) -> list[dict[str, Any]]:
    detail = {
        "failed_skill": req.skill,
        "arguments": req.params,
        "reason": req.reason,
        "held_object": req.held,
        "skills": skills,
    }
    return [{"role": "system", "content": SYSTEM}, {"role": "user", "content": json.dumps(detail)}]


def parse_diagnosis(text: str) -> Diagnosis:
    """The JSON diagnosis in a model's answer; ValueError when there is none."""
    match = _JSON.search(text)
    if match is None:
        raise ValueError("no JSON object in the answer")
    try:
        data = json.loads(match.group(0))
        diagnosis = Diagnosis.model_validate(data)
    except (json.JSONDecodeError, ValidationError) as exc:
        raise ValueError(f"not a diagnosis: {exc}") from None
    for step in diagnosis.steps:
        if not isinstance(step.get("skill"), str) or not isinstance(step.get("args", {}), dict):
            raise ValueError(f"a step must be {{'skill': str, 'args': {{...}}}}, not {step!r}")
    return diagnosis


class LLMExpert:
    """Diagnoses with a language model; the rule engine answers whenever the model cannot."""

    def __init__(self, backend: OpenAIChat, skills: list[str]) -> None:
        self.backend = backend
        self.skills = skills

    async def diagnose(self, req: DiagnoseRequest) -> Diagnosis:
        try:
            answer = await self.backend.complete(messages_for(req, self.skills))
            return parse_diagnosis(answer.text)
        except (VLMError, ValueError) as exc:
            fallback = diagnose(req)
            return fallback.model_copy(update={"reason": f"{fallback.reason} (rules; the model failed: {exc})"})

    async def aclose(self) -> None:
        await self.backend.aclose()
