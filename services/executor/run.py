"""One task as the executor runs it: its settings (ExecutorConfig), what is known of its run (Run), how it ends
early (TaskFailed), and the shapes a program is run in."""

from __future__ import annotations

import asyncio
import json
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from services.executor.postconditions import Grip
from services.executor.report import TaskReport
from services.executor.world import Beliefs
from shared.messages import TaskRequest
from shared.messages.task import Handling
from shared.program import HetProgram, SkillNode


def required(program: HetProgram | None) -> HetProgram:
    """A program where one must come (the planner sends `done` only to a stepwise run; _plan checks it)."""
    assert program is not None
    return program


def calls_in(program: HetProgram) -> str:
    """The skill calls of a (stepwise) program, as text: 'locate("red_block")'."""
    calls = [
        f"{n.skill}({', '.join(json.dumps(v) for v in n.args.values())})"
        for n in program.nodes.values()
        if isinstance(n, SkillNode)
    ]
    return "; ".join(calls) or "(no skill call)"


def shaped(program: HetProgram, handling: Handling) -> HetProgram:
    """The program as the task's handling runs it: open loop, without its monitors and handlers; rollback, replan
    and expert, with its monitors (they detect) but without their handlers (tier 1 handles nothing)."""
    if handling == "open_loop" and (program.monitors or program.handlers):
        return program.model_copy(update={"monitors": [], "handlers": {}})
    if handling in ("rollback", "replan", "expert") and program.handlers:
        return program.model_copy(update={"handlers": {}})
    return program


@dataclass(frozen=True)
class ExecutorConfig:
    robot: str
    query_timeout_s: float = 10.0
    plan_timeout_s: float = 150.0  # shared.timeouts.plan_budget_s: the planner's worst case
    expert_timeout_s: float = 10.0  # shared.timeouts.expert_budget_s: the anomaly expert's worst case
    skill_timeout_s: float = 60.0
    task_timeout_s: float = 300.0
    max_tier2: int = 3  # local recoveries per task
    max_replans: int = 2  # tier-3 VLM replans per task
    known_objects: Path | None = None  # the file of objects perception can name (None: shared/known_objects.json)
    model_latency: str = "modelled"  # in lock-step, the world goes on for each answer's modelled latency ("none": not)


class TaskFailed(Exception):
    """Ends a task early with a reason a person can act on."""


@dataclass
class Run:
    """What the executor knows about the task it is running."""

    req: TaskRequest
    cancelled: str = ""  # why it was cancelled (fb/task/<id>/cancel), once it is
    failed: str = ""  # why it was stopped as failed from outside its run (a lock-step member stalled), once it is
    started: float = field(default_factory=time.time)
    vlm_calls: int = 0
    attempt: int = 0
    program_text: str = ""
    first_program: str = ""  # attempt 1's, printed in canonical form (what memory keeps)
    plan_source: dict[str, Any] = field(default_factory=dict)  # where attempt 1's program came from
    sim_s: float = 0.0  # the skills' simulated seconds
    sim_start: float | None = None  # the robot's clock as the task began (its beginning's state)
    history: list[str] = field(default_factory=list)
    beliefs: Beliefs = field(default_factory=Beliefs)  # what each locate learnt
    grip: Grip = field(default_factory=Grip)  # what the gripper should hold
    report: TaskReport = field(default_factory=TaskReport)  # detections, timings

    def check(self) -> None:
        """Stop here if the task was cancelled or failed from outside (its asyncio task was cancelled, but the
        cancel may have been taken by a skill that had just ended): run_task ends it with the reason."""
        if self.cancelled or self.failed:
            raise asyncio.CancelledError
