"""Which robot runs a task: allocation, each robot's queue, and what becomes of a robot's tasks when it is lost.

A task that names no robot is allocated when it is posted, the way a bid decides it: every robot that has announced
itself bids, one that cannot do the task (not connected, e-stopped, lost; without the controller's primitives the
brain's skills are made of; without the task's scene or an injected anomaly type in its simulator) bids nothing, and
the others bid the time until they would finish it: the rest of the task they run and the tasks queued for them, then
this one, each as long as such tasks took (`Durations`). The lowest bid wins, an idle robot's before a busy one's at
equal cost, then the lower id. Every bid and the reason for the choice are kept in the task's record (`allocation`).
A task that names its robot goes there.

The queue is the gateway's: a robot's executor is given one task at a time (dispatched), the next once the brain's
run of the last has ended. So a robot that is lost (its announcer's liveliness token is gone: a crash, a cut link)
holds nothing but the task it ran. That one fails, naming the robot; the tasks queued for it that were allocated are
allocated again among the robots still there, and those that named it wait for it. None is lost, none runs twice:
a task is handed to one executor, and is never handed to another once it may have started.
"""

from __future__ import annotations

import asyncio
import logging
import statistics
import time
from collections.abc import Awaitable, Callable
from dataclasses import asdict, dataclass
from typing import TYPE_CHECKING, Any, Literal

from shared.bus import keys
from shared.errors import BusError, RemoteError
from shared.messages import PRIMITIVE_KINDS, InjectSpec, SceneSpec, SetupReply, SetupRequest, TaskRequest

if TYPE_CHECKING:
    from services.gateway.book import TaskRecord
    from services.gateway.deps import GatewayState

log = logging.getLogger("fb.gateway")

DEFAULT_TASK_S = 30.0  # what a task is expected to take when no task like it has ended yet
HISTORY = 500  # the latest tasks whose durations the expectations are drawn from
RobotStatus = Literal["idle", "busy", "estopped", "lost"]
MIN_REST_S = 1.0  # a running task that has taken longer than expected is expected to need at least this much more
SIM_UNREACHABLE = "the simulator did not answer"
ESTOP_WAIT_S = 600.0  # what an e-stopped robot's bid counts for its release: any robot that can start wins
RESEND_S = 5.0  # a task handed to an executor and not picked up this long after it was sent is sent again


@dataclass(frozen=True)
class Bid:
    """One robot's answer to a task: what it would cost, or why it cannot take it."""

    robot: str
    capable: bool
    why_not: str  # "" when capable
    idle: bool
    estopped: bool  # its e-stop is engaged: what it is given waits for the release (ESTOP_WAIT_S in its cost)
    queued: int  # tasks waiting for it, beside the one it runs
    wait_s: float  # until it could begin this task
    cost_s: float  # until it would have finished it


class Durations:
    """How long a task is expected to take: the median of the latest such tasks (same instruction) that ended, else
    of all tasks that ended, else a guess."""

    def __init__(self, by_instruction: dict[str, list[float]]) -> None:
        self._median = {k: statistics.median(v) for k, v in by_instruction.items()}
        self._count = {k: len(v) for k, v in by_instruction.items()}
        every = [t for v in by_instruction.values() for t in v]
        self._all = statistics.median(every) if every else None
        self._n = len(every)

    def of(self, instruction: str) -> float:
        return self.explain(instruction)[0]

    def explain(self, instruction: str) -> tuple[float, str]:
        if instruction in self._median:
            n = self._count[instruction]
            return self._median[instruction], f"the median of {n} earlier task(s) with this instruction"
        if self._all is not None:
            return self._all, f"the median of {self._n} earlier task(s) (none with this instruction)"
        return DEFAULT_TASK_S, f"no task has ended yet: {DEFAULT_TASK_S:g} s"


class Fleet:
    """Allocation and dispatch over the robots the gateway knows (GatewayState.robots)."""

    def __init__(self, state: GatewayState) -> None:
        self.state = state
        # robots lost, and what went ("robot-sim": its announcer; "executor": the executor that ran its task):
        # nothing is handed to them until that is back
        self.lost: dict[str, str] = {}
        self._lock = asyncio.Lock()
        self._sent: dict[str, float] = {}  # task -> when it was last sent to its executor (not yet picked up)
        state.book.on_freed = self.dispatch

    # -- what things take
    def durations(self) -> Durations:
        """What tasks took, from the latest that ended (the executor's wall time from picking one up to its result)."""
        by: dict[str, list[float]] = {}
        for rec in self.state.book.latest(HISTORY):
            total = rec.timings.get("total_s")
            if rec.final and total is not None and rec.status != "cancelled":
                by.setdefault(rec.instruction, []).append(total)
        return Durations(by)

    def _queue(self, robot: str) -> tuple[TaskRecord | None, list[TaskRecord]]:
        """The robot's running task (handed to its executor, its run not ended) and the tasks waiting for it."""
        book = self.state.book
        running: TaskRecord | None = None
        waiting: list[TaskRecord] = []
        for rec in book.all():
            if rec.final or rec.robot != robot:
                continue
            track = book.track(rec.id)
            assert track is not None
            if track.dispatched_at is None and track.picked_up_at is None:
                waiting.append(rec)
            elif track.result is None and running is None:
                running = rec
        return running, waiting

    def glance(self, robot: str) -> tuple[RobotStatus, str | None, list[str]]:
        """What a viewer sees of the robot (GET /robots, GET /events): its status, the task it runs and the tasks
        waiting for it, oldest first, from one look at the book."""
        running, waiting = self._queue(robot)
        why = self._unavailable(robot)
        status: RobotStatus = "lost" if why == "lost" else "estopped" if why == "estopped" else "idle"
        if status == "idle" and running is not None:
            status = "busy"
        return status, (running.id if running else None), [rec.id for rec in waiting]

    def _unavailable(self, robot: str) -> str:
        """ "lost" (lost, or its announcer's token is gone), "estopped", or "" when it may be handed a task now. A
        robot announced by no known source is taken as it comes."""
        state = self.state
        if robot in self.lost or (robot in state.sources and not state.robot_connected(robot)):
            return "lost"
        estop = state.estops.get(robot)
        return "estopped" if estop is not None and estop.engaged else ""

    # -- allocation
    def why_not(self, robot: str, scene: SceneSpec | None, inject: list[InjectSpec]) -> str:
        """Why `robot` cannot take a task with this scene and these anomalies ("" when it can)."""
        state = self.state
        info = state.robots.get(robot)
        if info is None:
            return "it has not announced itself"
        if self._unavailable(robot) == "lost":
            return "it is not connected"  # (e-stopped, it takes tasks: they wait for the release, ESTOP_WAIT_S)
        missing = [p for p in PRIMITIVE_KINDS if p not in info.primitives]
        if missing:
            return f"its controller lacks {', '.join(missing)}, which the brain's skills are made of"
        if scene is not None or inject:
            sim = state.sims.get(robot)
            if sim is None:
                return "it is not simulated: a scene and anomalies need a simulator"
            if scene is not None and scene.name not in sim.scenes:
                return f"unknown scene {scene.name!r} (scenes: {', '.join(sim.scenes)})"
            cannot = [spec.type for spec in inject if spec.type not in sim.anomalies]
            if cannot:
                known = ", ".join(sim.anomalies) or "none"
                return f"it cannot inject {', '.join(map(repr, cannot))} (it can inject: {known})"
        return ""

    def bids(
        self,
        instruction: str,
        scene: SceneSpec | None,
        inject: list[InjectSpec],
        exclude: frozenset[str] = frozenset(),
        durations: Durations | None = None,
    ) -> list[Bid]:
        took = durations or self.durations()
        expected = took.of(instruction)
        now = time.time()
        out = []
        for robot in sorted(self.state.robots):
            why = "it was lost while the task waited for it" if robot in exclude else self.why_not(robot, scene, inject)
            running, waiting = self._queue(robot)
            wait = sum(took.of(r.instruction) for r in waiting)
            estopped = self._unavailable(robot) == "estopped"
            if estopped:
                wait += ESTOP_WAIT_S
            if running is not None:
                track = self.state.book.track(running.id)
                began = (track.picked_up_at or track.dispatched_at or now) if track else now
                wait += max(took.of(running.instruction) - (now - began), MIN_REST_S)
            out.append(
                Bid(
                    robot=robot,
                    capable=not why,
                    why_not=why,
                    idle=running is None and not waiting and not estopped,
                    estopped=estopped,
                    queued=len(waiting),
                    wait_s=round(wait, 3),
                    cost_s=round(wait + expected, 3),
                )
            )
        return out

    def allocate(
        self, instruction: str, scene: SceneSpec | None, inject: list[InjectSpec], exclude: frozenset[str] = frozenset()
    ) -> tuple[str | None, dict[str, Any]]:
        """The robot that should run a task with no robot named (None: no robot can), and the decision as the record
        keeps it: every bid, the winner and why."""
        t0 = time.perf_counter()
        took = self.durations()
        expected, basis = took.explain(instruction)
        bids = self.bids(instruction, scene, inject, exclude, took)
        able = [b for b in bids if b.capable]
        best = min(able, key=lambda b: (b.cost_s, not b.idle, b.robot)) if able else None
        if best is None:
            why = "; ".join(f"{b.robot}: {b.why_not}" for b in bids)
            reason = "no robot can take it: " + (why or "no robot is connected (none has announced itself)")
        elif best.estopped:
            reason = f"{best.robot} can do it once its e-stop is released: no robot that can start it is there"
        elif best.idle:
            reason = f"{best.robot} is idle and can do it" + (
                f" ({len([b for b in able if b.idle])} idle robots could: the lowest id)"
                if len([b for b in able if b.idle]) > 1
                else ""
            )
        else:
            reason = (
                f"no capable robot is idle: {best.robot} would finish it soonest (in about {best.cost_s:.0f} s, "
                f"{best.queued} task(s) ahead of it beside the one it runs)"
            )
        decision = {
            "robot": best.robot if best else None,
            "by": "allocation",
            "reason": reason,
            "expected_s": round(expected, 3),
            "expected_from": basis,
            "bids": [asdict(b) for b in bids],
            "at": time.time(),
            "decided_ms": round(1000 * (time.perf_counter() - t0), 3),
        }
        return (best.robot if best else None), decision

    # -- dispatch
    async def dispatch(self, robot: str) -> None:
        """Hand the robot's executor its next task, if its last run has ended and it is not lost: the oldest queued
        for it, else one it takes over from another robot's queue (`_take_over`)."""
        async with self._lock:  # one decision at a time: a task is never handed out twice, nor moved twice
            await self._dispatch(robot)

    async def _dispatch(self, robot: str) -> None:
        estop = self.state.estops.get(robot)
        if robot in self.lost or (estop is not None and estop.engaged):  # its queue waits (a skill would be refused)
            return
        running, waiting = self._queue(robot)
        if running is not None:
            return
        rec = waiting[0] if waiting else await self._take_over(robot)
        if rec is None:
            return
        track = self.state.book.track(rec.id)
        assert track is not None
        track.dispatched_at = time.time()
        self.state.book.save(rec)
        await self._send(rec)

    async def _send(self, rec: TaskRecord) -> None:
        request = TaskRequest(
            task_id=rec.id,
            instruction=rec.instruction,
            robot=rec.robot,
            submitted_at=rec.timings.get("submitted_at", 0.0),
            brain=rec.brain,
        )
        self._sent[rec.id] = time.time()
        try:
            await self.state.bus.publish(keys.task_request(rec.id), request)
        except BusError as exc:  # handed over all the same: sent again when an executor appears (redispatch)
            log.warning("task %s could not be handed to %s's executor: %s", rec.id, rec.robot, exc)

    async def resend_stale(self) -> None:
        """Send again each task handed over and not picked up within RESEND_S of its last sending: what is published
        while a link is down, or before the executor's subscription has reached the gateway's router, is lost (an
        executor ignores a task it has already)."""
        book, now = self.state.book, time.time()
        waiting = set()
        for rec in book.queued():
            track = book.track(rec.id)
            if track is None or track.dispatched_at is None or rec.robot in self.lost:
                continue
            waiting.add(rec.id)
            since = now - self._sent.get(rec.id, track.dispatched_at)
            if since >= RESEND_S:
                log.info(
                    "task %s: not picked up by %s's executor %.0f s after it was sent: sent again",
                    rec.id,
                    rec.robot,
                    since,
                )
                await self._send(rec)
        for task_id in set(self._sent) - waiting:
            del self._sent[task_id]

    async def _take_over(self, robot: str) -> TaskRecord | None:
        """An idle robot with nothing queued takes the longest-waiting task queued for another robot that was
        allocated (not named) and that it can do: a queue decided when the tasks came, on what tasks were expected
        to take, is not left waiting behind a busy robot while this one stands still."""
        if self.why_not(robot, None, []) or self._unavailable(robot):
            return None
        waiting = [
            rec
            for other in sorted(self.state.robots)
            if other != robot
            for rec in self._queue(other)[1]
            if (rec.allocation or {}).get("by") == "allocation"
        ]
        for rec in sorted(waiting, key=lambda r: r.timings.get("submitted_at", 0.0)):
            if self.why_not(robot, rec.scene, rec.inject):
                continue
            refused = await self.set_up(rec, robot)
            if refused:
                log.warning("task %s: %s's simulator refused it (%s): left where it waits", rec.id, robot, refused)
                if refused.startswith(SIM_UNREACHABLE):
                    return None  # every other task would go to the same simulator
                continue
            if rec.final or robot in self.lost:  # cancelled, or the robot went, while it was set up
                return None
            log.info("task %s moves from %s's queue to %s, idle first", rec.id, rec.robot, robot)
            reason = f"{robot} became idle with nothing queued before {rec.robot} was free: it takes the task over"
            history = _history(rec)
            rec.allocation = {
                "robot": robot,
                "by": "allocation",
                "reason": reason,
                "at": time.time(),
                "history": history,
            }
            rec.robot = robot
            return rec
        return None

    async def dispatch_all(self) -> None:
        for robot in sorted({rec.robot for rec in self.state.book.queued()}):
            await self.dispatch(robot)

    async def redispatch(self) -> None:
        """Send again the tasks handed to executors that have not picked them up (an executor that has just come may
        have missed them; one that has them ignores them), then dispatch what waits."""
        book = self.state.book
        for rec in book.queued():
            track = book.track(rec.id)
            if track is not None and track.dispatched_at is not None and rec.robot not in self.lost:
                await self._send(rec)
        await self.dispatch_all()

    # -- robots that go and come
    async def robot_lost(
        self, robot: str, why: str, fail: Callable[[TaskRecord, str], Awaitable[None]], cause: str = "robot-sim"
    ) -> None:
        """The robot is lost (`why`: "robot-sim (...), which drives it, died"). Nothing more is handed to it; the
        allocated tasks queued for it are allocated again, those that named it wait for it; the task it ran (handed
        over, or picked up) fails with `fail(rec, reason)`."""
        if robot in self.lost:
            return
        self.lost[robot] = cause
        log.warning("robot %s is lost: %s", robot, why)
        async with self._lock:
            running, waiting = self._queue(robot)
            for rec in waiting:
                if rec.allocation and rec.allocation.get("by") == "allocation":
                    lost = f"{robot} was lost while the task waited for it ({why})"
                    await self._reallocate(rec, why=lost, exclude={robot})
        if running is not None:
            await fail(running, f"{why} while the task ran: its liveliness token is gone")

    async def robot_back(self, robot: str, cause: str = "robot-sim") -> None:
        """What the robot was lost with (`cause`) is there again, or the robot is there for the first time: it takes
        what waits for it, or what it can take over."""
        if self.lost.get(robot) == cause:
            del self.lost[robot]
            log.info("robot %s is back", robot)
        await self.dispatch_all()
        await self.dispatch(robot)

    async def revive(self) -> None:
        """Each lost robot whose announcer is alive again, and what it was lost with (an executor, its perception)
        too, is back."""
        executors = any(s.startswith("executor/") for s in self.state.alive)
        for robot, cause in sorted(self.lost.items()):
            if not self.state.robot_connected(robot):
                continue
            if (cause != "executor" or executors) and (cause != "perception" or self.sees(robot)):
                await self.robot_back(robot, cause)

    def sees(self, robot: str) -> bool:
        """Whether a perception serves `robot`'s camera: one named after it (a fleet's are, FB_INSTANCE), or one
        named after no robot (it may serve any: the robot is blind only when none is left)."""
        instances = {s.split("/", 1)[1] for s in self.state.alive if s.startswith("perception/")}
        return robot in instances or any(i not in self.state.robots for i in instances)

    async def prompt_idle(self) -> None:
        """Every robot idle with nothing queued looks for a task to take over (after tasks were added or moved: two
        tasks posted at once may both have gone to one robot)."""
        for robot in sorted(self.state.robots):
            running, waiting = self._queue(robot)
            if running is None and not waiting:
                await self.dispatch(robot)

    async def _reallocate(self, rec: TaskRecord, why: str, exclude: set[str]) -> None:
        """Give a queued task another robot (set up there first, when it has a scene); it stays where it is when
        no robot can take it."""
        robot, decision = self.allocate(rec.instruction, rec.scene, rec.inject, frozenset(exclude))
        decision["reason"] = f"{why}; {decision['reason']}"
        history = _history(rec)
        if robot is None:
            log.warning("task %s: %s", rec.id, decision["reason"])
            rec.allocation = {**(rec.allocation or {}), "waiting": decision["reason"]}
            self.state.book.save(rec)
            return
        refused = await self.set_up(rec, robot)
        if refused:
            decision["reason"] += f"; but {robot}'s simulator refused it: {refused}"
            rec.allocation = {**decision, "robot": rec.robot, "history": history}
            self.state.book.save(rec)
            return
        log.info("task %s allocated again, to %s: %s", rec.id, robot, decision["reason"])
        rec.robot = robot
        rec.allocation = {**decision, "history": history}
        self.state.book.save(rec)
        await self._dispatch(robot)

    async def set_up(self, rec: TaskRecord, robot: str) -> str:
        """Give `robot`'s simulator the task's scene and anomalies; why it could not ("" when done or none needed)."""
        if rec.scene is None:
            return ""
        setup = SetupRequest(task_id=rec.id, scene=rec.scene, inject=rec.inject, instruction=rec.instruction)
        try:
            await self.state.bus.query(keys.sim_setup(robot), setup, SetupReply, self.state.settings.query_timeout_s)
        except RemoteError as exc:
            return exc.message
        except BusError as exc:
            return f"{SIM_UNREACHABLE}: {exc}"
        return ""


def _history(rec: TaskRecord) -> list[dict[str, Any]]:
    """The task's allocation decisions so far, oldest first: its history and its latest."""
    before = dict(rec.allocation or {})
    return [*before.pop("history", []), before]
