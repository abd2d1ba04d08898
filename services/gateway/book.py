"""The gateway's book of tasks: each record built from the bus events of its task, kept in SQLite (store.py).

A record holds the brain's `outcome` (its program ran to the end, or failed with a reason) and, for a task run in
simulation, the referee's `verdict` (the scene's success predicate, from fb/sim/<robot>/verdict). Its `status` is
`succeeded`/`failed` from the verdict where a referee judges the task, else from the outcome. The injections
the simulator labelled are paired with the brain's detections here (attribution.py), outside the brain: for
that, the book keeps what each monitor of the task's programs fires about (the objects of its firing condition;
a name two programs of the task use: what either fires about).

A record with a `result` is final: nothing received later changes its status or its reason. The book also ends
tasks itself (`finish`): a cancelled one, one whose service died under it, one whose result never came.
"""

from __future__ import annotations

import asyncio
import contextlib
import itertools
import json
import time
from collections import OrderedDict
from collections.abc import Awaitable, Callable
from dataclasses import dataclass, field
from typing import Any

from pydantic import BaseModel, Field

from services.gateway.attribution import pair
from services.gateway.store import TaskStore
from shared.messages import (
    TERMINAL_STATUSES,
    AnomalyLabel,
    BrainOptions,
    InjectSpec,
    PlanRequest,
    ProgramMessage,
    SceneSpec,
    TaskEvent,
    TaskResult,
    TaskStatus,
    Verdict,
    VLMRequest,
    VLMResponse,
)
from shared.program import firing_objects

MAX_TASKS = 10_000
MAX_EVENTS_PER_TASK = 2_000
MAX_LABELS_PER_TASK = 64
MAX_VLM_CALLS_PER_TASK = 32
VLM_TEXT_CHARS = 8000  # of each message of a VLM request, and of its answer, kept in the record
CLOCKED = frozenset({"planning", "running"})  # a task's events get the robot's clock once its scene is loaded
VERDICT_WAIT_S = 30.0  # after the brain's result, how long a simulated task waits for the referee's verdict
_RANK = {"queued": 0, "planning": 1, "running": 2, "succeeded": 3, "failed": 3, "cancelled": 3}


def _same_label(a: AnomalyLabel, b: AnomalyLabel) -> bool:
    return (a.type, a.sim_time, a.object, a.objects) == (b.type, b.sim_time, b.object, b.objects)


class TaskRecord(BaseModel):
    """What GET /tasks/{id} answers."""

    id: str
    status: TaskStatus
    instruction: str
    robot: str
    scene: SceneSpec | None = None
    inject: list[InjectSpec] = Field(default_factory=list)
    brain: BrainOptions = Field(default_factory=BrainOptions, description="how the brain runs it (POST /tasks)")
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
    node_lines: dict[str, int] = Field(
        default_factory=dict, description="the line of the latest program's text each of its nodes comes from"
    )
    vlm: list[dict[str, Any]] = Field(
        default_factory=list,
        description="each VLM call of the cortex: the request's messages (their text), the answer, its token usage",
    )
    allocation: dict[str, Any] | None = Field(
        default=None, description="which robot runs it and why: every robot's bid, the choice and its reason (fleet)"
    )
    result: dict[str, Any] | None = None
    events: list[dict[str, Any]] = Field(
        default_factory=list,
        description="what happened, in order; once the task is planning or running, each event's `sim_time` is the "
        "robot's clock (its latest state) when the gateway received it",
    )

    @property
    def judged(self) -> bool:
        """Whether a referee judges this task (it runs in a simulated scene)."""
        return self.scene is not None

    @property
    def final(self) -> bool:
        return self.result is not None


@dataclass
class Track:
    """What the book keeps of a task beside its record: what the record waits for, and who runs it."""

    result: TaskResult | None = None
    verdict: Verdict | None = None
    labels: list[AnomalyLabel] = field(default_factory=list)
    executor: str = ""  # the source ("executor/<instance>") of the first event the executor published about it
    picked_up_at: float | None = None  # when that first event came
    dispatched_at: float | None = None  # when the gateway handed it to its robot's executor (fleet.py)
    plans: set[int] = field(default_factory=set)  # attempts the executor asked the cortex for, with no program yet
    monitors: dict[str, list[str]] = field(default_factory=dict)  # of its programs: name -> what it fires about
    stored: int = 0  # events already in the store

    def dumps(self) -> str:
        return json.dumps(
            {
                "result": self.result.model_dump(mode="json") if self.result else None,
                "verdict": self.verdict.model_dump(mode="json") if self.verdict else None,
                "labels": [lb.model_dump(mode="json") for lb in self.labels],
                "executor": self.executor,
                "picked_up_at": self.picked_up_at,
                "dispatched_at": self.dispatched_at,
                "plans": sorted(self.plans),
                "monitors": self.monitors,
            }
        )

    @classmethod
    def loads(cls, text: str, stored: int) -> Track:
        d = json.loads(text)
        return cls(
            result=TaskResult.model_validate(d["result"]) if d.get("result") else None,
            verdict=Verdict.model_validate(d["verdict"]) if d.get("verdict") else None,
            labels=[AnomalyLabel.model_validate(lb) for lb in d.get("labels", [])],
            executor=str(d.get("executor", "")),
            picked_up_at=d.get("picked_up_at"),
            dispatched_at=d.get("dispatched_at"),
            plans=set(d.get("plans", [])),
            monitors={str(k): [str(o) for o in v] for k, v in (d.get("monitors") or {}).items()},
            stored=stored,
        )


class TaskBook:
    def __init__(
        self,
        store: TaskStore | None = None,
        verdict_wait_s: float = VERDICT_WAIT_S,
        result_wait_s: float | None = None,
        result_wait_is: str = "",
    ) -> None:
        """Args:
        store: where records are kept (None: in memory only).
        verdict_wait_s: after the brain's result, how long a simulated task waits for the referee's verdict.
        result_wait_s: how long after an executor picked a task up the book waits for its result before it
            fails the task (None: for ever); `result_wait_is` names the settings it comes from, for the reason.
        """
        self._tasks: OrderedDict[str, TaskRecord] = OrderedDict()
        self._track: dict[str, Track] = {}
        self._changed = asyncio.Condition()
        self._waits: dict[str, asyncio.Task[None]] = {}
        self._deadlines: dict[str, asyncio.Task[None]] = {}
        self._store = store
        self.verdict_wait_s = verdict_wait_s
        self.result_wait_s = result_wait_s
        self.result_wait_is = result_wait_is
        self.on_freed: Callable[[str], Awaitable[None]] | None = None  # a robot's run ended: its next task (fleet.py)

    # -- the store
    def restore(self) -> int:
        """Read back every task the store holds (after a restart); the number of tasks read."""
        if self._store is None:
            return 0
        for record, book, events in self._store.load():
            rec = TaskRecord.model_validate_json(record)
            rec.events = [json.loads(ev) for ev in events]
            self._tasks[rec.id] = rec
            self._track[rec.id] = Track.loads(book, stored=len(rec.events))
        for rec in self._tasks.values():
            track = self._track[rec.id]
            if not rec.final and rec.allocation is None and track.dispatched_at is None:
                track.dispatched_at = time.time()  # a record of before the gateway held queues: its request went out
            if not rec.final and track.result is not None and rec.judged and track.verdict is None:
                self._waits[rec.id] = asyncio.create_task(self._await_verdict(rec.id))
            if not rec.final and track.picked_up_at is not None:
                self._await_result(rec.id, track.picked_up_at)
        return len(self._tasks)

    def save(self, rec: TaskRecord) -> None:
        if self._store is None:
            return
        track = self._track[rec.id]
        body = rec.model_dump_json(exclude={"events"})
        fresh = [json.dumps(ev) for ev in rec.events[track.stored :]]
        self._store.save(
            rec.id, rec.timings.get("submitted_at", 0.0), rec.status, body, track.dumps(), track.stored, fresh
        )
        track.stored = len(rec.events)

    def close(self) -> None:
        for wait in [*self._waits.values(), *self._deadlines.values()]:
            wait.cancel()
        if self._store is not None:
            self._store.close()
            self._store = None  # what still comes in is kept in memory only

    # -- reading
    def add(self, record: TaskRecord) -> None:
        record.timings["submitted_at"] = time.time()
        self._tasks[record.id] = record
        self._track[record.id] = Track()
        self.save(record)
        while len(self._tasks) > MAX_TASKS:
            old, _ = self._tasks.popitem(last=False)
            self._track.pop(old, None)
            for pending in (self._waits, self._deadlines):
                wait = pending.pop(old, None)
                if wait is not None:
                    wait.cancel()
            if self._store is not None:
                self._store.delete(old)

    def get(self, task_id: str) -> TaskRecord | None:
        return self._tasks.get(task_id)

    def all(self) -> list[TaskRecord]:
        return list(self._tasks.values())

    def latest(self, n: int) -> list[TaskRecord]:
        """The `n` tasks submitted last, oldest first."""
        return list(itertools.islice(reversed(self._tasks.values()), n))[::-1]

    def track(self, task_id: str) -> Track | None:
        return self._track.get(task_id)

    def queued(self) -> list[TaskRecord]:
        """The tasks no executor has picked up yet (none has said anything about them), oldest first."""
        return [r for r in self._tasks.values() if not r.final and self._track[r.id].picked_up_at is None]

    def picked_up(self) -> list[TaskRecord]:
        """The tasks an executor has picked up that have not ended."""
        return [r for r in self._tasks.values() if not r.final and self._track[r.id].picked_up_at is not None]

    async def _notify(self) -> None:
        async with self._changed:
            self._changed.notify_all()

    async def wait_change(self, timeout: float) -> None:
        async with self._changed:
            with contextlib.suppress(TimeoutError):
                await asyncio.wait_for(self._changed.wait(), timeout)

    # -- what the bus says
    async def on_event(self, ev: TaskEvent, source: str = "", sim_time: float | None = None) -> None:
        """An event of a task; `source` is its publisher ("executor/<instance>"), from the sample's attachment;
        `sim_time` the robot's clock now as the gateway heard it, kept with the event once the task's scene is loaded
        (the clock starts again at a scene load: before, it is the last episode's), unless the executor stamped the
        event with its own (the robot's clock as the brain acted on it: the same on every run of a lock-step trial)."""
        rec = self._tasks.get(ev.task_id)
        if rec is None:
            return  # a task submitted through another gateway
        track = self._track[rec.id]
        if len(rec.events) < MAX_EVENTS_PER_TASK:
            booked = ev.model_dump(mode="json")
            if ev.sim_time is None:
                booked.pop("sim_time")
                if sim_time is not None and not rec.final and (rec.status in CLOCKED or ev.status in CLOCKED):
                    booked["sim_time"] = sim_time
            rec.events.append(booked)
        if ev.status != "queued" and track.picked_up_at is None and not rec.final:
            # Only the gateway says `queued`: anything else comes from the executor that picked the task up.
            track.picked_up_at, track.executor = time.time(), source
            self._await_result(rec.id, track.picked_up_at)
        if ev.status is not None and not rec.final and _RANK[ev.status] > _RANK[rec.status]:
            rec.status = ev.status  # events of two publishers may cross: the status never goes back
        if ev.status is not None:
            rec.timings.setdefault(f"{ev.status}_at", ev.time)
            if ev.status in TERMINAL_STATUSES and ev.status != "succeeded" and not rec.final:
                rec.reason = ev.message
        if ev.kind == "program":
            rec.program = str(ev.data.get("text", ""))
            rec.lines_of_code = int(ev.data.get("lines_of_code", 0))
            if ev.data.get("attempt") == 1 and isinstance(ev.data.get("plan_source"), dict):
                rec.plan_source = ev.data["plan_source"]
        self.save(rec)
        await self._notify()

    async def on_plan_request(self, req: PlanRequest) -> None:
        """The executor asked the cortex for a program: the task waits for the planner until the program comes."""
        rec = self._tasks.get(req.task_id)
        if rec is not None and not rec.final:
            self._track[rec.id].plans.add(req.attempt)
            self.save(rec)

    async def on_program(self, msg: ProgramMessage) -> None:
        rec = self._tasks.get(msg.task_id)
        if rec is not None:
            track = self._track[rec.id]
            track.plans.discard(msg.attempt)
            rec.vlm_calls = max(rec.vlm_calls, msg.vlm_calls)
            rec.timings["generation_s"] = msg.generation_s
            if msg.ok and msg.program is not None:
                rec.node_lines = {node_id: node.line for node_id, node in msg.program.nodes.items() if node.line}
                for m in msg.program.monitors:
                    known = track.monitors.setdefault(m.name, [])
                    known += [o for o in firing_objects(m.cond) if o not in known]
            self.save(rec)
            await self._notify()

    async def on_result(self, res: TaskResult) -> None:
        """The brain's run has ended: the record completes now, or once the referee has judged a simulated task."""
        rec = self._tasks.get(res.task_id)
        if rec is None:
            return
        track = self._track[rec.id]
        track.plans.clear()
        deadline = self._deadlines.pop(rec.id, None)
        if deadline is not None:
            deadline.cancel()
        rec.vlm_calls = res.vlm_calls
        rec.plan_source = res.plan_source or rec.plan_source
        rec.program = res.program or rec.program
        rec.anomalies = res.detections
        rec.timings.update(res.timings)
        rec.outcome = {"outcome": res.outcome, "reason": res.reason}
        track.result = res
        if rec.judged and track.verdict is None and res.outcome != "cancelled" and not rec.final:
            self._waits[res.task_id] = asyncio.create_task(self._await_verdict(res.task_id))
        await self._complete(rec)
        await self._freed(rec.robot)

    async def _freed(self, robot: str) -> None:
        if self.on_freed is not None:
            await self.on_freed(robot)

    async def on_vlm_request(self, req: VLMRequest) -> None:
        """A VLM call the cortex makes for a task: its messages' text (the image is not on the bus)."""
        await self._vlm(
            req.task_id,
            req.call_index,
            backend=req.backend,
            model=req.model,
            image=req.image,
            request=[{"role": str(m.get("role", "")), "text": message_text(m.get("content"))} for m in req.messages],
            requested_at=time.time(),
        )

    async def on_vlm_response(self, res: VLMResponse) -> None:
        """The answer to a VLM call: its text, token usage and latency, or the error."""
        await self._vlm(
            res.task_id,
            res.call_index,
            backend=res.backend,
            model=res.model,
            ok=res.ok,
            answer=clip(res.text),
            error=res.error,
            latency_s=res.latency_s,
            usage=dict(res.usage),
            attempts=res.attempts,
            response_format=res.response_format,
            image_sent=res.image_sent,
            image_refused=res.image_refused,
            answered_at=time.time(),
        )

    async def _vlm(self, task_id: str, index: int, **fields: Any) -> None:
        rec = self._tasks.get(task_id)
        call = self._vlm_call(rec, index) if rec is not None else None
        if rec is None or call is None:
            return
        call.update(fields)
        self.save(rec)
        await self._notify()

    @staticmethod
    def _vlm_call(rec: TaskRecord, index: int) -> dict[str, Any] | None:
        """The record's entry for the call with this index (request and answer may come in either order); None
        when it is new and the record holds MAX_VLM_CALLS_PER_TASK calls already."""
        known = next((c for c in rec.vlm if c["call"] == index), None)
        if known is not None or len(rec.vlm) >= MAX_VLM_CALLS_PER_TASK:
            return known
        fresh: dict[str, Any] = {"call": index}
        rec.vlm.append(fresh)
        rec.vlm.sort(key=lambda c: int(c["call"]))
        return fresh

    async def on_label(self, label: AnomalyLabel) -> None:
        rec = self._tasks.get(label.task_id or "")
        if rec is None:
            return
        labels = self._track[rec.id].labels
        if any(_same_label(label, had) for had in labels):  # had live, and again from a catch-up after a restart
            return
        if len(labels) < MAX_LABELS_PER_TASK:
            labels.append(label)
        rec.injected = pair(labels, rec.anomalies, self._track[rec.id].monitors)
        self.save(rec)
        await self._notify()

    async def on_verdict(self, verdict: Verdict) -> None:
        rec = self._tasks.get(verdict.task_id)
        if rec is None:
            return
        self._track[rec.id].verdict = verdict
        rec.verdict = {"success": verdict.success, "reason": verdict.reason, "details": verdict.details}
        wait = self._waits.pop(verdict.task_id, None)
        if wait is not None:
            wait.cancel()
        await self._complete(rec)

    def _await_result(self, task_id: str, picked_up_at: float) -> None:
        """Fail the task if its result has not come `result_wait_s` after it was picked up."""
        if self.result_wait_s is None:
            return
        wait_s = self.result_wait_s

        async def expire() -> None:
            await asyncio.sleep(max(0.0, picked_up_at + wait_s - time.time()))
            self._deadlines.pop(task_id, None)
            rec = self._tasks.get(task_id)
            if rec is not None and self._track[task_id].result is None:
                why = f" ({self.result_wait_is})" if self.result_wait_is else ""
                await self.finish(
                    task_id, "failed", f"no result from the executor within {wait_s:g} s of its start{why}"
                )

        self._deadlines[task_id] = asyncio.create_task(expire())

    async def _await_verdict(self, task_id: str) -> None:
        await asyncio.sleep(self.verdict_wait_s)
        self._waits.pop(task_id, None)
        rec = self._tasks.get(task_id)
        if rec is not None and not rec.final:
            rec.verdict = {"success": False, "reason": f"no verdict from the referee within {self.verdict_wait_s:g} s"}
            await self._complete(rec, verdict_lost=True)

    async def _complete(self, rec: TaskRecord, verdict_lost: bool = False) -> None:
        """Status and result, once everything the record waits for is in (a final record keeps its own)."""
        track = self._track[rec.id]
        res, verdict = track.result, track.verdict
        if (
            rec.final
            or res is None
            or (rec.judged and verdict is None and not verdict_lost and res.outcome != "cancelled")
        ):
            self.save(rec)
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
        await self.finish(rec.id, status, reason)

    async def finish(self, task_id: str, status: TaskStatus, reason: str) -> TaskRecord | None:
        """End a task now with `status` and `reason` (nothing later changes them); None if it is unknown or final."""
        rec = self._tasks.get(task_id)
        if rec is None or rec.final:
            return None
        rec.reason = reason
        track = self._track[rec.id]
        rec.injected = pair(track.labels, rec.anomalies, track.monitors)
        rec.result = {"status": status, "reason": reason, "outcome": rec.outcome, "verdict": rec.verdict}
        rec.status = status  # the result is final even if a status event is late or lost
        rec.timings.setdefault(f"{status}_at", time.time())
        track.plans.clear()
        if len(rec.events) < MAX_EVENTS_PER_TASK:  # the record's own last word, in its event list
            last = TaskEvent(task_id=rec.id, kind="status", status=status, message=reason or status)
            rec.events.append(last.model_dump(mode="json"))
        for pending in (self._waits, self._deadlines):
            wait = pending.pop(task_id, None)
            if wait is not None and wait is not asyncio.current_task():
                wait.cancel()
        self.save(rec)
        await self._notify()
        await self._freed(rec.robot)
        return rec


def clip(text: str, limit: int = VLM_TEXT_CHARS) -> str:
    """`text`, cut to `limit` characters with a note of what was left out."""
    return text if len(text) <= limit else f"{text[:limit]}\n[... {len(text) - limit} more characters]"


def message_text(content: Any) -> str:
    """The text of a chat message's content: a string, or its parts (an image part is written [image])."""
    if isinstance(content, str):
        return clip(content)
    if isinstance(content, list):
        parts = [
            str(p.get("text", "")) if p.get("type") == "text" else f"[{p.get('type', 'part')}]"
            for p in content
            if isinstance(p, dict)
        ]
        return clip("\n".join(parts))
    return ""
