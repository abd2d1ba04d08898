"""The gateway's book of tasks: each record built from the bus events of its task.

A record holds the brain's `outcome` (its program ran to the end, or failed with a reason) and, for a task run in
simulation, the referee's `verdict` (the scene's success predicate, from fb/sim/<robot>/verdict). Its `status` is
`succeeded`/`failed` from the verdict where a referee judges the task, else from the outcome. The injections
the simulator labelled are paired with the brain's detections here (attribution.py), outside the brain.
"""

from __future__ import annotations

import asyncio
import contextlib
import time
from collections import OrderedDict
from typing import Any

from pydantic import BaseModel, Field

from services.gateway.attribution import pair
from shared.messages import (
    TERMINAL_STATUSES,
    AnomalyLabel,
    InjectSpec,
    ProgramMessage,
    SceneSpec,
    TaskEvent,
    TaskResult,
    TaskStatus,
    Verdict,
)

MAX_TASKS = 10_000
MAX_EVENTS_PER_TASK = 2_000
MAX_LABELS_PER_TASK = 64
VERDICT_WAIT_S = 30.0  # after the brain's result, how long a simulated task waits for the referee's verdict
_RANK = {"queued": 0, "planning": 1, "running": 2, "succeeded": 3, "failed": 3, "cancelled": 3}


class TaskRecord(BaseModel):
    """What GET /tasks/{id} answers."""

    id: str
    status: TaskStatus
    instruction: str
    robot: str
    scene: SceneSpec | None = None
    inject: list[InjectSpec] = Field(default_factory=list)
    vlm_calls: int = 0
    reason: str = ""
    program: str = ""
    lines_of_code: int = 0
    plan_source: dict[str, Any] = Field(
        default_factory=dict,
        description="where the first program came from: vlm (backend, model), memory (template, source task), replay",
    )
    outcome: dict[str, Any] | None = Field(default=None, description="the brain's: its outcome and reason")
    verdict: dict[str, Any] | None = Field(default=None, description="the referee's, in simulation: success, reason")
    anomalies: list[dict[str, Any]] = Field(default_factory=list, description="what the brain detected, by tier")
    injected: list[dict[str, Any]] = Field(
        default_factory=list, description="the injections, each paired with the detection about it (or not)"
    )
    timings: dict[str, float] = Field(default_factory=dict)
    result: dict[str, Any] | None = None
    events: list[dict[str, Any]] = Field(default_factory=list)

    @property
    def judged(self) -> bool:
        """Whether a referee judges this task (it runs in a simulated scene)."""
        return self.scene is not None


class TaskBook:
    def __init__(self, verdict_wait_s: float = VERDICT_WAIT_S) -> None:
        self._tasks: OrderedDict[str, TaskRecord] = OrderedDict()
        self._changed = asyncio.Condition()
        self._labels: dict[str, list[AnomalyLabel]] = {}
        self._results: dict[str, TaskResult] = {}
        self._verdicts: dict[str, Verdict] = {}
        self._waits: dict[str, asyncio.Task[None]] = {}
        self.verdict_wait_s = verdict_wait_s

    def add(self, record: TaskRecord) -> None:
        record.timings["submitted_at"] = time.time()
        self._tasks[record.id] = record
        while len(self._tasks) > MAX_TASKS:
            old, _ = self._tasks.popitem(last=False)
            for store in (self._labels, self._results, self._verdicts):
                store.pop(old, None)

    def get(self, task_id: str) -> TaskRecord | None:
        return self._tasks.get(task_id)

    def all(self) -> list[TaskRecord]:
        return list(self._tasks.values())

    async def _notify(self) -> None:
        async with self._changed:
            self._changed.notify_all()

    async def on_event(self, ev: TaskEvent) -> None:
        rec = self._tasks.get(ev.task_id)
        if rec is None:
            return  # a task submitted through another gateway
        if len(rec.events) < MAX_EVENTS_PER_TASK:
            rec.events.append(ev.model_dump(mode="json"))
        if ev.status is not None and _RANK[ev.status] > _RANK[rec.status]:  # events of two publishers may cross
            rec.status = ev.status
        if ev.status is not None:
            rec.timings.setdefault(f"{ev.status}_at", ev.time)
            if ev.status in TERMINAL_STATUSES and ev.status != "succeeded":
                rec.reason = ev.message
        if ev.kind == "program":
            rec.program = str(ev.data.get("text", ""))
            rec.lines_of_code = int(ev.data.get("lines_of_code", 0))
            if ev.data.get("attempt") == 1 and isinstance(ev.data.get("plan_source"), dict):
                rec.plan_source = ev.data["plan_source"]
        await self._notify()

    async def on_program(self, msg: ProgramMessage) -> None:
        rec = self._tasks.get(msg.task_id)
        if rec is not None:
            rec.vlm_calls = max(rec.vlm_calls, msg.vlm_calls)
            rec.timings["generation_s"] = msg.generation_s
            await self._notify()

    async def on_result(self, res: TaskResult) -> None:
        """The brain's run has ended: the record completes now, or once the referee has judged a simulated task."""
        rec = self._tasks.get(res.task_id)
        if rec is None:
            return
        rec.vlm_calls = res.vlm_calls
        rec.plan_source = res.plan_source or rec.plan_source
        rec.program = res.program or rec.program
        rec.anomalies = res.detections
        rec.timings.update(res.timings)
        rec.outcome = {"outcome": res.outcome, "reason": res.reason}
        self._results[res.task_id] = res
        if rec.judged and res.task_id not in self._verdicts:
            self._waits[res.task_id] = asyncio.create_task(self._await_verdict(res.task_id))
        await self._complete(rec)

    async def on_label(self, label: AnomalyLabel) -> None:
        rec = self._tasks.get(label.task_id or "")
        if rec is None:
            return
        labels = self._labels.setdefault(rec.id, [])
        if len(labels) < MAX_LABELS_PER_TASK:
            labels.append(label)
        rec.injected = pair(labels, rec.anomalies)
        await self._notify()

    async def on_verdict(self, verdict: Verdict) -> None:
        rec = self._tasks.get(verdict.task_id)
        if rec is None:
            return
        self._verdicts[verdict.task_id] = verdict
        rec.verdict = {"success": verdict.success, "reason": verdict.reason, "details": verdict.details}
        wait = self._waits.pop(verdict.task_id, None)
        if wait is not None:
            wait.cancel()
        await self._complete(rec)

    async def _await_verdict(self, task_id: str) -> None:
        await asyncio.sleep(self.verdict_wait_s)
        self._waits.pop(task_id, None)
        rec = self._tasks.get(task_id)
        if rec is not None and rec.result is None:
            rec.verdict = {"success": False, "reason": f"no verdict from the referee within {self.verdict_wait_s:g} s"}
            await self._complete(rec, verdict_lost=True)

    async def _complete(self, rec: TaskRecord, verdict_lost: bool = False) -> None:
        """Status and result, once everything the record waits for is in."""
        res = self._results.get(rec.id)
        verdict = self._verdicts.get(rec.id)
        if res is None or (rec.judged and verdict is None and not verdict_lost):
            await self._notify()
            return
        if res.outcome == "cancelled":
            status: TaskStatus = "cancelled"
            reason = res.reason
        elif rec.judged:
            success = verdict is not None and verdict.success
            status = "succeeded" if success else "failed"
            reason = "" if success else (verdict.reason if verdict is not None else str(rec.verdict["reason"]))  # type: ignore[index]
            if not success and res.outcome == "failed":
                reason = f"{reason} (the brain's run failed: {res.reason})"
        else:
            status = "succeeded" if res.outcome == "completed" else "failed"
            reason = "" if status == "succeeded" else res.reason
        rec.reason = reason
        rec.injected = pair(self._labels.get(rec.id, []), rec.anomalies)
        rec.result = {"status": status, "reason": reason, "outcome": rec.outcome, "verdict": rec.verdict}
        rec.status = status  # the result is final even if a status event is late or lost
        rec.timings.setdefault(f"{status}_at", time.time())
        if len(rec.events) < MAX_EVENTS_PER_TASK:  # the record's own last word, in its event list
            final = TaskEvent(task_id=rec.id, kind="status", status=status, message=reason or status)
            rec.events.append(final.model_dump(mode="json"))
        await self._notify()

    async def wait_change(self, timeout: float) -> None:
        async with self._changed:
            with contextlib.suppress(TimeoutError):
                await asyncio.wait_for(self._changed.wait(), timeout)
