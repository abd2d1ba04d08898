"""HELLO's state machine: a pre-order traversal of the HET with jumps, bounded loops, composite frames, and the
program's monitors running concurrently (MAH tier 1). What the tree cannot handle is returned as an Anomaly.

The traversal contract is the one documented in shared/program/tree.py. This module imports nothing from Zenoh: skills,
the world view and events come in as callables, so the runner is tested in milliseconds.
"""

from __future__ import annotations

import asyncio
import contextlib
import time
from collections.abc import Awaitable, Callable
from dataclasses import dataclass, field, replace
from typing import Any, Literal

from shared.messages import SkillResult
from shared.program import (
    CallNode,
    EscalateNode,
    EvaluationError,
    ExitNode,
    HetProgram,
    IfNode,
    JumpNode,
    LabelNode,
    Node,
    ParamRef,
    RetryNode,
    SceneView,
    SkillNode,
    condition,
)

AnomalyKind = Literal[
    "skill_failed",
    "loop_bound",
    "jump_bound",
    "escalate",
    "handler_exhausted",
    "no_handler",
    "step_bound",
    "bad_program",
]

RunSkill = Callable[[str, dict[str, Any], str], Awaitable[SkillResult]]
Emit = Callable[..., Awaitable[None]]


@dataclass(frozen=True)
class Anomaly:
    """Something the tree could not handle; the executor routes it to tier 2 (and from there maybe tier 3)."""

    kind: AnomalyKind
    reason: str
    node: str | None = None
    skill: str | None = None
    args: dict[str, Any] = field(default_factory=dict)
    monitor: str | None = None
    data: dict[str, Any] = field(default_factory=dict)  # the failed skill's result data


@dataclass(frozen=True)
class RunEnd:
    status: Literal["done", "exit", "anomaly"]
    anomaly: Anomaly | None = None


@dataclass
class Frame:
    function: str
    bindings: dict[str, Any]
    return_to: str | None


@dataclass
class Detection:
    """A monitor that fired: tier 1's record, for the task's anomaly list."""

    monitor: str
    at: float  # the runner's clock when it fired
    node: str | None
    handled: bool = False
    escalated: bool = False  # its handler handed the anomaly to the cortex: tier 3 books it, with this monitor
    handler_s: float = 0.0  # on the runner's clock (the executor's is simulated time)
    wall_time: float = field(default_factory=time.time)
    handler_wall_s: float = 0.0


class _Stop(Exception):
    def __init__(self, end: RunEnd) -> None:
        self.end = end


class HetRunner:
    """Runs one HetProgram; `resume` continues after a tier-2 edit of the tree."""

    def __init__(
        self,
        program: HetProgram,
        run_skill: RunSkill,
        world: Callable[[], SceneView],
        emit: Emit,
        clock: Callable[[], float] = time.monotonic,
        next_world: Callable[[float], Awaitable[None]] | None = None,
    ) -> None:
        """
        Args:
            clock: the time detections and handler durations are measured on (the executor's: simulated time).
            next_world: waits until the world view may have changed and `every` seconds (on `clock`) have
                passed since the monitor last looked; by default a wall-clock sleep of `every`.
        """
        self.program = program
        self.next_world = next_world
        self.run_skill = run_skill
        self.world = world
        self.emit = emit
        self.clock = clock
        self.current: str | None = program.entry
        self.stack: list[Frame] = [Frame("main", {}, None)]
        self.loop_counters: dict[str, int] = {}
        self.jump_counts: dict[str, int] = {}
        self.handler_runs: dict[str, int] = {}
        self.detections: list[Detection] = []
        self.steps = 0
        self._arrival: str | None = None  # the loop head a loop/continue jump is arriving at
        self._fired: str | None = None
        self._fired_event = asyncio.Event()
        self._paused = False
        # The main traversal's stage: its run of locates (node ids, in order), and the call (frame) it ran in.
        self._stage: tuple[list[str], Frame] | None = None
        self._last_main: str | None = None  # the skill the main traversal ran last

    # ------------------------------------------------------------------ tier-2 edits
    def stage_start(self, at: str | None) -> str | None:
        """Where the stage of node `at` starts: the first of the main traversal's last run of locates (a stage
        locates what it handles, one after the other, then acts), where it ran in the same function call as `at`
        (naive rollback goes back there, so its objects are located afresh), leaving out a locate of what the
        gripper holds now (it was guarded so, and the camera cannot see it in the fingers); else `at` itself."""
        if self._stage is None or not self.stack or self._stage[1] is not self.stack[-1]:
            return at
        held = self.world().holding
        for node_id in self._stage[0]:
            node = self.program.nodes.get(node_id)
            if isinstance(node, SkillNode) and (held is None or node.args.get("object") != held):
                return node_id
        return at

    def resume(self, program: HetProgram, at: str | None) -> None:
        """Continue with an edited tree, at node `at` (the call stack and counters are kept)."""
        self.program = program
        self.current = at

    # ------------------------------------------------------------------ monitors
    async def _monitor(self, name: str, every: float, cond: Any) -> None:
        while True:
            if self.next_world is not None:
                await self.next_world(every)
            else:
                await asyncio.sleep(every)
            if self._paused or self._fired is not None:
                continue
            try:
                fired = condition(cond, self.world())
            except EvaluationError:
                fired = False  # a monitor over unbound names never fires; the parser rejects those
            if fired:
                self._fired = name
                self.detections.append(Detection(monitor=name, at=self.clock(), node=self.current))
                self._fired_event.set()

    # ------------------------------------------------------------------ the traversal
    async def run(self) -> RunEnd:
        monitors = [
            asyncio.create_task(self._monitor(m.name, m.every, m.cond), name=f"monitor:{m.name}")
            for m in self.program.monitors
        ]
        try:
            return await self._loop()
        except _Stop as stop:
            return stop.end
        finally:
            for t in monitors:
                t.cancel()
            for t in monitors:
                with contextlib.suppress(asyncio.CancelledError):
                    await t
            # A firing this run did not handle (no_handler, handler_exhausted, a skill that failed as its monitor
            # fired) must not replay when `resume` runs an edited tree.
            self._fired = None
            self._fired_event.clear()
            self._paused = False

    async def _loop(self) -> RunEnd:
        while True:
            if self._fired is not None:
                await self._handle(self._fired)
                continue
            if self.current is None:
                frame = self.stack.pop()
                if not self.stack:
                    return RunEnd("done")
                self.current = frame.return_to
                continue
            self._count_step()
            self.current = await self._exec(self.program.nodes[self.current], self.stack, preemptible=True)

    def _count_step(self) -> None:
        self.steps += 1
        if self.steps > self.program.max_steps:
            raise _Stop(RunEnd("anomaly", Anomaly("step_bound", f"more than {self.program.max_steps} steps")))

    def _resolve(self, args: dict[str, Any], frame: Frame) -> dict[str, Any]:
        out = {}
        for k, v in args.items():
            if isinstance(v, ParamRef):
                if v.name not in frame.bindings:
                    raise _Stop(RunEnd("anomaly", Anomaly("bad_program", f"parameter {v.name!r} is not bound")))
                out[k] = frame.bindings[v.name]
            else:
                out[k] = v
        return out

    async def _exec(self, node: Node, stack: list[Frame], preemptible: bool) -> str | None:
        """Run one node; return the id of the next one (the same id when a monitor preempted it)."""
        frame = stack[-1]
        if isinstance(node, SkillNode):
            if preemptible:  # a stage starts where the main traversal begins to locate
                if node.skill == "locate":
                    stage = self._stage
                    if self._last_main == "locate" and stage is not None and stage[1] is frame:
                        stage[0].append(node.id)  # the stage's run of locates goes on
                    else:
                        self._stage = ([node.id], frame)
                self._last_main = node.skill
            return await self._skill(node, frame, preemptible)
        if isinstance(node, CallNode):
            spec = self.program.functions.get(node.function)
            if spec is None:
                raise _Stop(RunEnd("anomaly", Anomaly("bad_program", f"no function {node.function!r}", node.id)))
            args = self._resolve(node.args, frame)
            stack.append(Frame(node.function, args, node.next))
            await self.emit("node", node.description or f"{node.function}()", node=node.id, state="entered")
            return spec.entry
        if isinstance(node, IfNode):
            return await self._if(node, frame)
        if isinstance(node, JumpNode):
            return self._jump(node, stack)
        if isinstance(node, LabelNode):
            return node.next
        if isinstance(node, ExitNode):
            await self.emit("node", "exit()", node=node.id, state="exit")
            raise _Stop(RunEnd("exit"))
        if isinstance(node, EscalateNode):
            reason = node.reason or "the program escalated"
            raise _Stop(RunEnd("anomaly", Anomaly("escalate", reason, node.id)))
        if isinstance(node, RetryNode):  # the parser allows retry() in handlers only
            raise _Stop(RunEnd("anomaly", Anomaly("bad_program", "retry() outside a handler", node.id)))
        raise _Stop(RunEnd("anomaly", Anomaly("bad_program", f"unknown node {node!r}")))

    async def _skill(self, node: SkillNode, frame: Frame, preemptible: bool) -> str | None:
        args = self._resolve(node.args, frame)
        label = f"{node.id}:{node.description or node.skill}"
        call = asyncio.ensure_future(self.run_skill(node.skill, args, label))
        if preemptible and self.program.monitors:
            fired = asyncio.ensure_future(self._fired_event.wait())
            try:
                await asyncio.wait({call, fired}, return_when=asyncio.FIRST_COMPLETED)
            except asyncio.CancelledError:  # the run itself is cancelled: asyncio.wait leaves the skill running
                fired.cancel()
                call.cancel()
                await asyncio.wait({call})
                raise
            if not call.done():
                call.cancel()  # the skill client cancels the goal on the robot: a monitor stops a motion mid-way
                try:
                    late = await call
                except asyncio.CancelledError:
                    task = asyncio.current_task()
                    if task is not None and task.cancelling():
                        raise  # the run itself was cancelled meanwhile, not just the skill
                    return node.id  # re-run from its start after the handler's retry()
                # The robot had finished the step when the cancel reached it: after the handler, the next one.
                return node.next if late.status == "succeeded" else node.id
            fired.cancel()
        result = await call
        if result.status == "succeeded":
            return node.next
        reason = result.reason or f"{node.skill} {result.status}"
        raise _Stop(RunEnd("anomaly", Anomaly("skill_failed", reason, node.id, node.skill, args, data=result.data)))

    async def _if(self, node: IfNode, frame: Frame) -> str | None:
        try:
            truth = condition(node.cond, self.world(), frame.bindings)
        except EvaluationError as exc:
            raise _Stop(RunEnd("anomaly", Anomaly("bad_program", str(exc), node.id))) from None
        if node.loop is None:
            await self.emit("node", node.description or "if", node=node.id, state="then" if truth else "else")
            branch = node.then if truth else node.orelse
            return branch if branch is not None else node.next
        if self._arrival != node.id:
            self.loop_counters[node.id] = 0  # entering the loop afresh
        self._arrival = None
        if not truth:
            return node.next
        count = self.loop_counters.get(node.id, 0)  # never set: a jump to a label inside the body counts as 0
        if count < node.loop.max_iterations:
            self.loop_counters[node.id] = count + 1
            return node.then if node.then is not None else node.id
        if node.loop.on_bound == "exit_loop":
            return node.next
        raise _Stop(
            RunEnd(
                "anomaly",
                Anomaly(
                    "loop_bound",
                    f"{node.description or 'loop'}: still true after {node.loop.max_iterations} rounds",
                    node.id,
                ),
            )
        )

    def _jump(self, node: JumpNode, stack: list[Frame]) -> str:
        if node.role == "jump":
            count = self.jump_counts.get(node.id, 0) + 1
            self.jump_counts[node.id] = count
            if node.max_jumps is not None and count > node.max_jumps:
                reason = f"jump({node.label or node.target!r}) taken more than {node.max_jumps} times"
                raise _Stop(RunEnd("anomaly", Anomaly("jump_bound", reason, node.id)))
        elif node.role in ("loop", "continue"):
            self._arrival = node.target
        target = self.program.nodes.get(node.target)
        if isinstance(target, LabelNode) and target.scope != stack[-1].function:
            # A jump into another scope (a handler into main): unwind to main's frame.
            if stack is self.stack:
                del self.stack[1:]
            else:
                raise _JumpOut(node.target)
        return node.target

    # ------------------------------------------------------------------ tier 1: handlers
    async def _handle(self, monitor: str) -> None:
        handler = self.program.handlers.get(monitor)
        if handler is None:
            raise _Stop(
                RunEnd("anomaly", Anomaly("no_handler", f"monitor {monitor} fired and has no handler", monitor=monitor))
            )
        runs = self.handler_runs.get(monitor, 0) + 1
        self.handler_runs[monitor] = runs
        if runs > handler.max_runs:
            raise _Stop(
                RunEnd(
                    "anomaly",
                    Anomaly(
                        "handler_exhausted",
                        f"monitor {monitor} still fires after its handler ran {handler.max_runs} times",
                        self.current,
                        monitor=monitor,
                    ),
                )
            )
        detection = self.detections[-1] if self.detections else Detection(monitor, self.clock(), self.current)
        t0 = self.clock()
        self._paused = True
        await self.emit("node", f"monitor {monitor} fired: running {handler.name}", monitor=monitor, state="handler")
        stack = [Frame(handler.name, {}, None)]
        current = handler.entry
        try:
            while current is not None:
                node = self.program.nodes[current]
                if isinstance(node, RetryNode):
                    break
                self._count_step()
                try:
                    current = await self._exec(node, stack, preemptible=False)
                except _JumpOut as out:
                    self.current = out.target
                    del self.stack[1:]
                    break
                except _Stop as stop:
                    anomaly = stop.end.anomaly
                    if anomaly is None or anomaly.kind != "escalate" or anomaly.monitor is not None:
                        raise
                    # The monitor detected it and its handler escalated: one anomaly, detected by this monitor.
                    detection.escalated = True
                    raise _Stop(replace(stop.end, anomaly=replace(anomaly, monitor=monitor))) from None
                while current is None and len(stack) > 1:  # the end of a composite called from the handler
                    current = stack.pop().return_to
        finally:
            self._paused = False
            self._fired = None
            self._fired_event.clear()
        detection.handled = True
        detection.handler_s = self.clock() - t0
        detection.handler_wall_s = time.time() - detection.wall_time


class _JumpOut(Exception):
    """A handler's jump to a label of main: the handler ends and main continues there."""

    def __init__(self, target: str) -> None:
        self.target = target
