"""A task's life on the bus: the request the gateway accepted, its events, its result."""

from __future__ import annotations

import time
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field, StrictBool

from shared.messages.base import Message

TaskStatus = Literal["queued", "planning", "running", "succeeded", "failed", "cancelled"]


TERMINAL_STATUSES: frozenset[str] = frozenset({"succeeded", "failed", "cancelled"})


Handling = Literal["mah", "open_loop", "rollback", "replan", "expert"]
Programs = Literal["tree", "flat", "stepwise"]


class BrainOptions(BaseModel):
    """How the brain runs one task: FrankenBot as built (the default), or one of the simpler ways of driving the
    same robot that the benchmarks compare it with. Configuration of the brain, not knowledge of the world."""

    model_config = ConfigDict(frozen=True, extra="forbid")
    handling: Handling = Field(
        default="mah",
        description="mah: the three tiers (monitors and their handlers, the anomaly expert, replanning); "
        "open_loop: no monitors and no tiers, the first failure ends the task; rollback: on an anomaly, back to the "
        "failed stage's start (the first of its locates) and on from there, up to 3 times, no diagnosis; replan: every "
        "anomaly goes to the cortex, with MAH's budget (its local recoveries as replans too); expert: every anomaly "
        "goes to the anomaly expert's language model alone",
    )
    programs: Programs = Field(
        default="tree",
        description="tree: the cortex writes the whole tree with its monitors; flat: a plain sequence of skill calls "
        "(no if, loops, jumps, functions or monitors); stepwise: the cortex picks one skill call at a time",
    )
    # strict: 0 or "yes" is not a boolean (the OpenAPI document says boolean, and the gateway must hold to it)
    memory: StrictBool = Field(default=True, description="the hippocampus: stored programs reused, context in prompts")
    memory_context: StrictBool = Field(
        default=True,
        description="with memory: lessons, similar tasks and the short-term memory in the cortex's prompt",
    )
    reuse: StrictBool = Field(default=True, description="with memory: a stored program reused with no VLM call")
    skill_pool: StrictBool = Field(default=True, description="learned skills offered in prompts and programs")

    @property
    def default(self) -> bool:
        return self == BrainOptions()


class TaskRequest(Message):
    """A task for the brain: what to do and on which robot. A simulator scene and the anomalies to inject go to the
    simulator alone (SetupRequest on fb/sim/<robot>/setup), never to the brain."""

    SCHEMA = "fb.TaskRequest"
    task_id: str
    instruction: str
    robot: str
    submitted_at: float = Field(default_factory=time.time)
    brain: BrainOptions = Field(default_factory=BrainOptions)


class TaskEvent(Message):
    """One thing that happened to a task: a status change, a node of the tree, a note."""

    SCHEMA = "fb.TaskEvent"
    task_id: str
    kind: Literal["status", "program", "node", "info", "error"]
    status: TaskStatus | None = None
    message: str = ""
    data: dict[str, Any] = Field(default_factory=dict)
    time: float = Field(default_factory=time.time)
    sim_time: float | None = Field(
        default=None, description="the robot's clock as the executor last heard it when this happened (its own time)"
    )


class TaskCancel(Message):
    """Cancel a task (an operator's DELETE /tasks/{id}, or a service it needs died): queued, it never runs; running,
    the executor cancels the skill goal it runs and ends the task `cancelled`."""

    SCHEMA = "fb.TaskCancel"
    task_id: str
    reason: str = ""


Outcome = Literal["completed", "failed", "cancelled"]


class TaskResult(Message):
    """The brain's own account of a task: its program ran to the end (`completed`) or not, and what it detected.

    Whether the task succeeded in the world is the referee's verdict (fb/sim/<robot>/verdict in simulation); the
    gateway's task record holds both.
    """

    SCHEMA = "fb.TaskResult"
    task_id: str
    robot: str
    instruction: str
    outcome: Outcome
    reason: str = ""
    program: str = ""
    vlm_calls: int = 0
    timings: dict[str, float] = Field(default_factory=dict)
    detections: list[dict[str, Any]] = Field(
        default_factory=list, description="each anomaly the brain detected: detector, objects, tier, resolved, times"
    )
    first_program: str = Field(default="", description="the task's first program, printed in canonical form")
    attempts: int = Field(default=1, ge=0, description="programs the cortex wrote: 1, plus one per replan")
    plan_source: dict[str, Any] = Field(default_factory=dict, description="where the first program came from")
    objects: list[str] = Field(default_factory=list, description="the names the robot's perception knew")
    finished_at: float = Field(default_factory=time.time)


class TaskQuery(Message):
    """Ask who ran a task how it stands: the gateway asks after its own restart, for results it was down for."""

    SCHEMA = "fb.TaskQuery"
    task_id: str


class TaskStanding(Message):
    """How a task stands with the executor asked: `unknown` (never had it, or forgot it), `queued`, `running`, or
    `ended` with its result (the one published on fb/task/<id>/result)."""

    SCHEMA = "fb.TaskStanding"
    task_id: str
    standing: Literal["unknown", "queued", "running", "ended"]
    result: TaskResult | None = None
