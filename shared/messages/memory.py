"""What the hippocampus (memory) is asked and answers: the memories relevant to an instruction."""

from __future__ import annotations

from typing import Any

from pydantic import Field

from shared.messages.base import Message


class ContextRequest(Message):
    SCHEMA = "fb.ContextRequest"
    instruction: str
    robot: str | None = None
    limit: int = Field(default=5, ge=0, le=50)


class MemoryEntry(Message):
    SCHEMA = "fb.MemoryEntry"
    task_id: str
    instruction: str
    program: str
    status: str
    reason: str = ""
    anomalies: list[dict[str, Any]] = Field(default_factory=list)
    finished_at: float


class MemoryContext(Message):
    SCHEMA = "fb.MemoryContext"
    entries: list[MemoryEntry]
    total_tasks: int
    recent: list[str] = Field(
        default_factory=list, description="short-term memory: this robot's latest outcomes, anomalies, skill failures"
    )


class ReuseRequest(Message):
    """Is there a stored program for this instruction, in a scene with these objects?"""

    SCHEMA = "fb.ReuseRequest"
    task_id: str = ""
    instruction: str
    robot: str | None = None
    objects: list[str] = Field(description="the names the scene holds now (perception's and the robot's)")


class ReuseAnswer(Message):
    """A stored program with its object slots filled for the scene now, or why none fits (`program` empty)."""

    SCHEMA = "fb.ReuseAnswer"
    program: str = ""
    signature: str = Field(default="", description="the instruction's signature, when it was understood")
    source: dict[str, Any] = Field(
        default_factory=dict, description="where it comes from: template id, its source task, uses and successes"
    )
    why: str = Field(default="", description="why nothing is reused (not understood, nothing stored, ...)")
