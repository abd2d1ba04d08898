"""What the hippocampus (memory) is asked and answers: the memories relevant to an instruction."""

from __future__ import annotations

from typing import Any, Literal

from pydantic import Field, field_validator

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
    functions: list[MemoryFunction] = Field(
        default_factory=list, description="composite functions the cortex may call: kept templates, learned skills"
    )
    lessons: list[Lesson] = Field(
        default_factory=list, description="approved lessons for the prompt, each with its approver and time"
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


# --- lifelong memory: lessons a person approves before they reach a prompt ---
LessonStatus = Literal["proposed", "approved", "rejected", "retired"]
LessonKind = Literal["failure", "replan", "person"]
LessonAction = Literal["approve", "reject", "retire"]


class Lesson(Message):
    """What the robot learnt from its runs (or a person told it), and where a person stands on it."""

    SCHEMA = "fb.Lesson"
    id: int
    text: str = Field(description="the lesson, as a prompt shows it")
    kind: LessonKind = Field(description="failure, replan (proposed from a run), or person (added over HTTP)")
    trigger: str = Field(default="", description="what went wrong")
    fix: str = Field(default="", description="what fixed it; empty: nothing did")
    evidence: list[str] = Field(default_factory=list, description="the ids of the tasks it was seen in, oldest first")
    robot: str | None = Field(default=None, description="the robot it was seen on; None: every robot")
    status: LessonStatus
    proposed_by: str = Field(description="'memory' for a lesson proposed from a run, else the person who added it")
    created_at: float
    decided_by: str | None = Field(default=None, description="who approved, rejected or retired it last")
    decided_at: float | None = None
    note: str = Field(default="", description="the reason given with the last decision")


def _filled(value: str) -> str:
    """A name or a text a person gives: never blank."""
    if not value.strip():
        raise ValueError("is empty")
    return value.strip()


class LessonQuery(Message):
    """Ask for lessons, newest first: all of them, or those with one status or of one robot."""

    SCHEMA = "fb.LessonQuery"
    status: LessonStatus | None = None
    robot: str | None = None
    limit: int = Field(default=200, ge=1, le=1000)


class LessonList(Message):
    SCHEMA = "fb.LessonList"
    lessons: list[Lesson]


class LessonAdd(Message):
    """A lesson a person adds: approved at once when it names an approver, else proposed like any other."""

    SCHEMA = "fb.LessonAdd"
    text: str = Field(max_length=500)
    author: str = Field(max_length=100, description="the person who adds it")
    approver: str | None = Field(default=None, max_length=100, description="set: approved at once in this name")
    robot: str | None = None
    trigger: str = Field(default="", max_length=500)
    fix: str = Field(default="", max_length=500)
    evidence: list[str] = Field(default_factory=list, max_length=100)
    note: str = Field(default="", max_length=500)

    @field_validator("text", "author", "approver")
    @classmethod
    def _given(cls, v: str | None) -> str | None:
        return None if v is None else _filled(v)


class LessonDecision(Message):
    """A person's decision on a lesson; the approver's name is required."""

    SCHEMA = "fb.LessonDecision"
    lesson_id: int
    action: LessonAction
    approver: str = Field(max_length=100, description="the person who decides")
    note: str = Field(default="", max_length=500)

    @field_validator("approver")
    @classmethod
    def _given(cls, v: str) -> str:
        return _filled(v)


class MemoryFunction(Message):
    """A composite function memory offers the cortex: a kept template or a promoted skill, with its record."""

    SCHEMA = "fb.MemoryFunction"
    name: str
    kind: Literal["template", "skill"]
    params: list[str] = Field(description="its object slots, in role order")
    definition: str = Field(description="the composite's program text (def name(params): ...)")
    description: str = ""
    uses: int = 0
    successes: int = 0
    lower_bound: float = Field(default=0.0, description="95 % Wilson lower bound of its pass rate")
    status: str = "active"
    version: int | None = Field(default=None, description="a skill's version (immutable)")
    source_tasks: list[str] = Field(default_factory=list)


class SkillsRequest(Message):
    SCHEMA = "fb.SkillsRequest"
    include_templates: bool = True


class SkillList(Message):
    """The skill pool (every version, with its statistics) and the templates memory keeps."""

    SCHEMA = "fb.SkillList"
    skills: list[MemoryFunction]
    templates: list[dict[str, Any]] = Field(default_factory=list)


MemoryContext.model_rebuild()  # its `functions` names MemoryFunction, defined after it
