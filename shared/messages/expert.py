"""What the anomaly expert (MAH tier 2) is asked and answers: a diagnosis of one anomaly."""

from __future__ import annotations

from typing import Any, Literal

from pydantic import Field, field_validator

from shared.messages.base import Message, Scalar


class DiagnoseRequest(Message):
    SCHEMA = "fb.DiagnoseRequest"
    task_id: str
    skill: str
    params: dict[str, Scalar] = Field(default_factory=dict)
    reason: str
    held: str | None = Field(default=None, description="the object the gripper should be holding, if any")
    objects: list[str] = Field(default_factory=list, description="the scene's objects (a recovery may name these)")
    backend: Literal["auto", "llm"] = Field(
        default="auto",
        description="auto: the language model if one is configured, the rules where it cannot answer; llm: the model "
        "alone (no model, or an answer that cannot be used: escalate)",
    )


class Diagnosis(Message):
    SCHEMA = "fb.Diagnosis"
    action: Literal["retry", "reorganize", "escalate"]
    reason: str
    steps: list[dict[str, Any]] = Field(default_factory=list)
    decided_by: str = Field(
        default="rules",
        description="rules, or the language model (llm:<model>) that decided; none: the expert did not answer",
    )
    model_refused: str = Field(default="", description="why the model's answer was not used, when the rules took over")
    modelled_s: float = Field(
        default=0.0,
        description="its model's modelled latency (shared.latency; the rules take none): the simulated seconds a "
        "lock-step world goes on for before the diagnosis is acted on",
    )

    @field_validator("reason")
    @classmethod
    def _reason_not_empty(cls, v: str) -> str:
        if not v.strip():
            raise ValueError("a diagnosis must say why")
        return v
