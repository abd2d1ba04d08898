"""A task's life on the bus: the request the gateway accepted, its events, its result."""

from __future__ import annotations

import time
from typing import Any, Literal

from pydantic import Field

from shared.messages.base import Message
from shared.messages.sim import InjectSpec, SceneSpec, injections

TaskStatus = Literal["queued", "planning", "running", "succeeded", "failed", "cancelled"]


TERMINAL_STATUSES: frozenset[str] = frozenset({"succeeded", "failed", "cancelled"})


# Its head is PlanRequest's (cortex.py) on purpose: the cortex is asked with a scene name, not the SceneSpec.
class TaskRequest(Message):
    SCHEMA = "fb.TaskRequest"
    task_id: str
    instruction: str
    robot: str
    scene: SceneSpec | None = None
    inject: list[InjectSpec] = injections()
    submitted_at: float = Field(default_factory=time.time)


class TaskEvent(Message):
    """One thing that happened to a task: a status change, a node of the tree, a note."""

    SCHEMA = "fb.TaskEvent"
    task_id: str
    kind: Literal["status", "program", "node", "info", "error"]
    status: TaskStatus | None = None
    message: str = ""
    data: dict[str, Any] = Field(default_factory=dict)
    time: float = Field(default_factory=time.time)


# Alike ResetReply (sim.py) in shape only: a few plain fields each, of different messages.
class TaskResult(Message):
    SCHEMA = "fb.TaskResult"
    task_id: str
    robot: str
    instruction: str
    status: Literal["succeeded", "failed", "cancelled"]
    reason: str = ""
    program: str = ""
    vlm_calls: int = 0
    success: dict[str, Any] = Field(default_factory=dict)
    timings: dict[str, float] = Field(default_factory=dict)
    anomalies: list[dict[str, Any]] = Field(default_factory=list)
    injected: list[dict[str, Any]] = Field(default_factory=list, description="ground-truth labels of injections")
    finished_at: float = Field(default_factory=time.time)
