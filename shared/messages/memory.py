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
