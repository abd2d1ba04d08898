"""What the cortex (planner) is asked and answers: plan requests, programs, and each VLM call."""

from __future__ import annotations

from typing import Any

from pydantic import Field

from shared.messages.base import Message
from shared.messages.brainstem import SkillSpec, Workspace
from shared.messages.task import Programs
from shared.program.tree import HetProgram


class PlanRequest(Message):
    SCHEMA = "fb.PlanRequest"
    VERSION = 2
    task_id: str
    robot: str
    instruction: str
    skills: list[SkillSpec] = Field(default_factory=list)
    objects: list[str] = Field(default_factory=list)
    workspace: Workspace | None = Field(default=None, description="where the tool may go (from the robot's info)")
    attempt: int = Field(default=1, ge=1, description="1: the task's plan; 2 and up: a replan (MAH tier 3)")
    previous_program: str = Field(default="", description="the program that ran into the anomaly (replans)")
    anomaly: str = Field(default="", description="what the local tiers could not handle (replans)")
    history: list[str] = Field(default_factory=list, description="the nodes executed so far, in order (replans)")
    calls_before: int = Field(default=0, ge=0, description="VLM calls this task has made already")
    programs: Programs = Field(
        default="tree", description="tree (with monitors), flat (skill calls only), stepwise (the next call alone)"
    )
    memory: bool = Field(default=True, description="false: no stored program reused, no memory in the prompt")
    memory_context: bool = Field(default=True, description="false: no memory in the prompt (reuse as `reuse` says)")
    reuse: bool = Field(default=True, description="false: no stored program reused (the prompt's memory stays)")
    skill_pool: bool = Field(default=True, description="false: no learned skill offered or called")


class ProgramMessage(Message):
    """The cortex's answer: a validated program, or why there is none."""

    SCHEMA = "fb.Program"
    task_id: str
    ok: bool
    done: bool = Field(default=False, description="stepwise: the cortex says the task is done (no program)")
    attempt: int = Field(default=1, ge=1, description="answers the PlanRequest with this attempt")
    text: str = ""
    program: HetProgram | None = None
    error: str = ""
    vlm_calls: int = 0
    generation_s: float = 0.0
    modelled_s: float = Field(
        default=0.0,
        description="the modelled latency of its calls (shared.latency): the simulated seconds a lock-step world goes "
        "on for before the program is acted on",
    )
    plan_source: dict[str, Any] = Field(
        default_factory=lambda: {"kind": "vlm"},
        description="kind vlm (a model call), memory (a stored program: template, source task) or replay",
    )


class VLMRequest(Message):
    SCHEMA = "fb.VLMRequest"
    task_id: str
    call_index: int
    backend: str
    model: str
    messages: list[dict[str, Any]]
    image: bool = Field(default=False, description="the request carries the camera image (its copy here does not)")


class VLMResponse(Message):
    SCHEMA = "fb.VLMResponse"
    task_id: str
    call_index: int
    backend: str
    model: str
    ok: bool
    text: str = ""
    error: str = ""
    latency_s: float = 0.0
    modelled_s: float = Field(default=0.0, description="the call's modelled latency (shared.latency)")
    usage: dict[str, int] = Field(default_factory=dict)
    attempts: int = Field(default=1, description="HTTP attempts behind this call, retries included")
    response_format: str = Field(default="text", description="json_schema, json_object or text: how it answered")
    image_sent: bool = Field(default=False, description="the answered request carried the camera image")
    image_refused: bool = Field(
        default=False, description="the endpoint refused the image first: the answer is to the text alone"
    )
