"""The anomaly expert's second backend: a small language model behind an OpenAI-compatible endpoint.

It is sent the same diagnosis request as the rule engine and must answer with a JSON diagnosis. An answer that
is not one, names a skill it may not call or an object the scene lacks, has no steps or is a plain retry (or no
answer at all) falls back to the rule engine, and the diagnosis says which decided and why.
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
        "scene_objects": req.objects,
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


OBJECT_ARGS = ("object", "target", "container", "socket")  # the skill arguments that name a scene object


def check_diagnosis(d: Diagnosis, req: DiagnoseRequest, skills: list[str]) -> None:
    """ValueError unless the model's diagnosis is one the executor can act on: a recovery of allowed skills with
    scalar arguments and only the scene's objects, or an escalation. A plain retry is refused: running the failed
    step again unchanged is what just failed."""
    if d.action == "escalate":
        return
    if d.action == "retry":
        raise ValueError("a plain retry repeats what just failed")
    if not d.steps:
        raise ValueError("a recovery with no steps")
    for step in d.steps:
        skill = step.get("skill")
        if skill not in skills:
            raise ValueError(f"unknown skill {skill!r} (allowed: {', '.join(skills)})")
        args = step.get("args", {})
        for name, value in args.items():
            if not isinstance(value, str | int | float | bool):
                raise ValueError(f"{skill}'s argument {name} is not a plain value: {value!r}")
            if name in OBJECT_ARGS and req.objects and value not in req.objects:
                raise ValueError(f"{skill} names {value!r}, which is not in the scene ({', '.join(req.objects)})")


class LLMExpert:
    """Diagnoses with a language model; the rule engine answers whenever the model cannot, or answers something
    the executor could not act on."""

    def __init__(self, backend: OpenAIChat, skills: list[str]) -> None:
        self.backend = backend
        self.skills = skills

    async def diagnose(self, req: DiagnoseRequest) -> Diagnosis:
        try:
            answer = await self.backend.complete(messages_for(req, self.skills))
            diagnosis = parse_diagnosis(answer.text)
            check_diagnosis(diagnosis, req, self.skills)
            return diagnosis.model_copy(update={"decided_by": f"llm:{self.backend.model}"})
        except (VLMError, ValueError) as exc:
            if req.backend == "llm":  # the model alone: nothing to fall back on
                why = f"the model's answer cannot be used: {exc}"
                return Diagnosis(
                    action="escalate", reason=why, decided_by=f"llm:{self.backend.model}", model_refused=str(exc)
                )
            fallback = diagnose(req)
            return fallback.model_copy(
                update={"reason": f"{fallback.reason} (rules; the model failed: {exc})", "model_refused": str(exc)}
            )

    async def aclose(self) -> None:
        await self.backend.aclose()
