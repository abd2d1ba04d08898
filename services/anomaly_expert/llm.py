"""The anomaly expert's second backend: a small language model behind an OpenAI-compatible endpoint.

It is sent a short account of the failed step and asked for a diagnosis that fits a JSON schema made for the
request: its actions, the skills it may call with the scene's objects as their arguments, at most six steps and a
short reason. A server with structured output (llama.cpp's grammar, vLLM, OpenAI) can then write nothing else, and
the answer stays short enough for a small model on a CPU. An answer that is not a diagnosis, names a skill it may
not call or an object the scene lacks, has no steps, is a plain retry, or does not redo the failed step (after
picking up again what was lost), or no answer at all, falls back to the rule engine; the diagnosis says which
decided and why.
"""

from __future__ import annotations

import json
import re
from collections.abc import Mapping
from typing import Any

from pydantic import ValidationError

from services.anomaly_expert.core import diagnose
from shared.errors import VLMError
from shared.latency import LOCAL_GEMMA, Latency
from shared.llm import OpenAIChat
from shared.messages import DiagnoseRequest, Diagnosis

# What a recovery may call, and each call's required arguments: "object" names one of the scene's objects,
# "number" is a number (the brainstem's skills the rules use too; optional arguments are left to their defaults).
EXPERT_SKILLS: dict[str, dict[str, str]] = {
    "locate": {"object": "object"},
    "move_above": {"object": "object"},
    "move_to": {"x": "number", "y": "number", "z": "number"},
    "grasp": {"object": "object"},
    "pick": {"object": "object"},
    "release": {},
    "lift": {},
    "open_gripper": {},
    "home": {},
    "wait": {},
    "place_on": {"object": "object", "target": "object"},
    "place_in": {"object": "object", "container": "object"},
    "approach": {"target": "object"},
    "insert": {"object": "object"},
}
MAX_STEPS = 6  # the rules' longest recovery: open, home, locate, move above, grasp, redo
MAX_REASON = 60  # characters: a reason is one short clause
GRASPS = ("grasp", "pick")

# The worked examples teach the answer's shape and the way back to a lost object (a small model copies them);
# none is the slip or drop of the benchmarks. Fixed text: the server caches it between requests.
SYSTEM = """A step of a robot arm's program failed. Answer with one line of JSON: the skill calls to run in place \
of the failed step (reorganize), or escalate when the program must be planned anew.
To pick up an object again (a grasp that missed, an object lost while carried): open_gripper, home, locate it, \
move_above it, grasp it, then redo the failed step.

failed: grasp(object="green_cup"): nothing grasped; holding: nothing; objects: green_cup, plate.
{"action":"reorganize","steps":[{"skill":"open_gripper","args":{}},{"skill":"home","args":{}},\
{"skill":"locate","args":{"object":"green_cup"}},{"skill":"move_above","args":{"object":"green_cup"}},\
{"skill":"grasp","args":{"object":"green_cup"}}],"reason":"green_cup missed: grasp again"}

failed: move_above(object="plate"): green_cup is no longer held after move_above; holding: green_cup; \
objects: green_cup, plate.
{"action":"reorganize","steps":[{"skill":"open_gripper","args":{}},{"skill":"home","args":{}},\
{"skill":"locate","args":{"object":"green_cup"}},{"skill":"move_above","args":{"object":"green_cup"}},\
{"skill":"grasp","args":{"object":"green_cup"}},{"skill":"move_above","args":{"object":"plate"}}],\
"reason":"green_cup fell: pick it up again"}

failed: place_on(object="green_cup", target="plate"): the plate is out of reach; holding: green_cup; \
objects: green_cup, plate.
{"action":"escalate","reason":"the plate is out of reach: plan anew"}"""

_JSON = re.compile(r"\{.*\}", re.DOTALL)


def call_text(skill: str, params: Mapping[str, Any]) -> str:
    return f"{skill}({', '.join(f'{k}={json.dumps(v)}' for k, v in params.items())})"


def messages_for(req: DiagnoseRequest) -> list[dict[str, Any]]:
    """The system prompt (always the same) and one line on this failure, in the examples' form."""
    line = (
        f"failed: {call_text(req.skill, req.params)}: {req.reason}; holding: {req.held or 'nothing'}; "
        f"objects: {', '.join(req.objects) or 'unknown'}."
    )
    return [{"role": "system", "content": SYSTEM}, {"role": "user", "content": line}]


def diagnosis_schema(req: DiagnoseRequest, skills: Mapping[str, Mapping[str, str]]) -> dict[str, Any]:
    """The JSON schema of a diagnosis of `req` (OpenAI's {"name", "schema"}): its action, at most MAX_STEPS calls
    of `skills` whose object arguments are the scene's objects (or the failed step exactly as it was), a short
    reason. Not strict: OpenAI's strict mode refuses the length limits that keep a small model's answer short."""
    name = {"type": "string", "enum": list(req.objects)} if req.objects else {"type": "string", "maxLength": 40}
    kinds = {"object": name, "number": {"type": "number"}}
    calls: list[dict[str, Any]] = [
        {
            "type": "object",
            "properties": {
                "skill": {"const": skill},
                "args": {
                    "type": "object",
                    "properties": {a: kinds[k] for a, k in args.items()},
                    "required": list(args),
                    "additionalProperties": False,
                },
            },
            "required": ["skill", "args"],
            "additionalProperties": False,
        }
        for skill, args in skills.items()
    ]
    if req.skill in skills:  # the failed step again, its arguments as they were (the optional ones too)
        calls.append({"const": {"skill": req.skill, "args": dict(req.params)}})
    schema = {
        "type": "object",
        "properties": {
            "action": {"type": "string", "enum": ["reorganize", "escalate"]},
            "steps": {"type": "array", "items": {"anyOf": calls}, "maxItems": MAX_STEPS},
            "reason": {"type": "string", "minLength": 1, "maxLength": MAX_REASON},
        },
        "required": ["action", "steps", "reason"],
        "additionalProperties": False,
    }
    return {"name": "frankenbot_diagnosis", "strict": False, "schema": schema}


# The client's own schema, for a call that brings none: any scene, every skill.
DIAGNOSIS_SCHEMA = diagnosis_schema(DiagnoseRequest(task_id="-", skill="-", reason="-"), EXPERT_SKILLS)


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


def _names(params: Mapping[str, Any]) -> dict[str, Any]:
    return {k: v for k, v in params.items() if k in OBJECT_ARGS}


def check_diagnosis(d: Diagnosis, req: DiagnoseRequest, skills: Mapping[str, Any]) -> None:
    """ValueError unless the model's diagnosis is one the executor can act on: a recovery of allowed skills with
    scalar arguments and only the scene's objects, or an escalation. A plain retry is refused: running the failed
    step again unchanged is what just failed. The steps replace the failed one, so they must run it again (with
    the same objects), and after a loss pick up the lost object before that: else the program goes on without
    what the step was for."""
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
    failed = call_text(req.skill, _names(req.params))
    redo = [
        i for i, s in enumerate(d.steps) if s["skill"] == req.skill and _names(s.get("args", {})) == _names(req.params)
    ]
    if not redo:
        raise ValueError(f"the recovery does not redo the failed step {failed}")
    lost = req.held if req.held and "no longer held" in req.reason and req.skill not in GRASPS else None
    before = d.steps[: redo[-1]]
    if lost is not None and not any(s["skill"] in GRASPS and s.get("args", {}).get("object") == lost for s in before):
        raise ValueError(f"the recovery does not grasp {lost} again before it redoes {failed}")


class LLMExpert:
    """Diagnoses with a language model; the rule engine answers whenever the model cannot, or answers something
    the executor could not act on."""

    def __init__(
        self, backend: OpenAIChat, skills: Mapping[str, Mapping[str, str]], latency: Latency = LOCAL_GEMMA
    ) -> None:
        self.backend = backend
        self.skills = skills
        self.latency = latency  # in simulated time (shared.latency): each answer's goes with the diagnosis

    async def diagnose(self, req: DiagnoseRequest) -> Diagnosis:
        messages = messages_for(req)
        modelled = 0.0  # a call that gave no answer is not modelled (its time was the endpoint's timeout)
        try:
            answer = await self.backend.complete_with_schema(messages, diagnosis_schema(req, self.skills))
            modelled = self.latency.of_call(messages, answer.text, answer.usage)
            diagnosis = parse_diagnosis(answer.text)
            check_diagnosis(diagnosis, req, self.skills)
            return diagnosis.model_copy(update={"decided_by": f"llm:{self.backend.model}", "modelled_s": modelled})
        except (VLMError, ValueError) as exc:
            if req.backend == "llm":  # the model alone: nothing to fall back on
                why = f"the model's answer cannot be used: {exc}"
                return Diagnosis(
                    action="escalate",
                    reason=why,
                    decided_by=f"llm:{self.backend.model}",
                    model_refused=str(exc),
                    modelled_s=modelled,
                )
            fallback = diagnose(req)
            return fallback.model_copy(
                update={
                    "reason": f"{fallback.reason} (rules; the model failed: {exc})",
                    "model_refused": str(exc),
                    "modelled_s": modelled,
                }
            )

    async def aclose(self) -> None:
        await self.backend.aclose()
