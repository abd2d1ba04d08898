"""The gateway's book of tasks: each record built from the bus events of its task."""

from __future__ import annotations

import asyncio
import contextlib
import time
from collections import OrderedDict
from typing import Any

from pydantic import BaseModel, Field

from shared.messages import TERMINAL_STATUSES, ProgramMessage, SceneSpec, TaskEvent, TaskResult, TaskStatus

MAX_TASKS = 10_000
MAX_EVENTS_PER_TASK = 2_000
_RANK = {"queued": 0, "planning": 1, "running": 2, "succeeded": 3, "failed": 3, "cancelled": 3}


class TaskRecord(BaseModel):
    """What GET /tasks/{id} answers."""

    id: str
    status: TaskStatus
    instruction: str
    robot: str
    scene: SceneSpec | None = None
    vlm_calls: int = 0
    reason: str = ""
    program: str = ""
    lines_of_code: int = 0
    anomalies: list[dict[str, Any]] = Field(default_factory=list)
    injected: list[dict[str, Any]] = Field(default_factory=list)
    timings: dict[str, float] = Field(default_factory=dict)
    result: dict[str, Any] | None = None
    events: list[dict[str, Any]] = Field(default_factory=list)


class TaskBook:
    def __init__(self) -> None:
        self._tasks: OrderedDict[str, TaskRecord] = OrderedDict()
        self._changed = asyncio.Condition()

    def add(self, record: TaskRecord) -> None:
        record.timings["submitted_at"] = time.time()
        self._tasks[record.id] = record
        while len(self._tasks) > MAX_TASKS:
            self._tasks.popitem(last=False)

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
        await self._notify()

    async def on_program(self, msg: ProgramMessage) -> None:
        rec = self._tasks.get(msg.task_id)
        if rec is not None:
            rec.vlm_calls = max(rec.vlm_calls, msg.vlm_calls)
            rec.timings["generation_s"] = msg.generation_s
            await self._notify()

    async def on_result(self, res: TaskResult) -> None:
        rec = self._tasks.get(res.task_id)
        if rec is None:
            return
        rec.vlm_calls = res.vlm_calls
        rec.reason = res.reason
        rec.program = res.program or rec.program
        rec.anomalies = res.anomalies
        rec.injected = res.injected
        rec.timings.update(res.timings)
        rec.result = {"status": res.status, "reason": res.reason, "success": res.success}
        rec.status = res.status  # the result is final even if its status event is late or lost
        rec.timings.setdefault(f"{res.status}_at", res.finished_at)
        await self._notify()

    async def wait_change(self, timeout: float) -> None:
        async with self._changed:
            with contextlib.suppress(TimeoutError):
                await asyncio.wait_for(self._changed.wait(), timeout)
