"""What the gateway does when a service comes or goes, from the services' Zenoh liveliness tokens.

A task whose service dies under it ends `failed` with a reason naming the service: the executor that ran it; the
robot-sim that drives its robot; the planner, while the task waits for a program (a task that does not need the
planner at that moment runs on). The executor is told to drop the task (fb/task/<id>/cancel), so it moves on.
Tasks no executor has picked up stay `queued`: when an executor appears, those handed to executors are sent again (an
executor ignores a task it already has) and each idle robot is handed its next; when a robot-sim appears their scenes
are set up on it again. A robot whose robot-sim is gone is lost (fleet.py): its queued tasks that were allocated go
to other robots, and nothing more is handed to it until it announces itself again. Both also happen
when the gateway starts, so the tasks it restored from its SQLite file run as if it had never stopped; and for
each task it restored as running, it asks the executor how the task stands, and the simulator what it injected
and judged: a result, labels or verdict published while the gateway was down would otherwise be lost to it.
"""

from __future__ import annotations

import asyncio
import logging
from collections.abc import Coroutine
from typing import Any

from services.gateway.book import TaskRecord
from services.gateway.deps import GatewayState
from shared.bus import keys
from shared.errors import BadMessage, BusError, RemoteError
from shared.messages import (
    PlanRequest,
    SetupReply,
    SetupRequest,
    TaskCancel,
    TaskQuery,
    TaskRefereed,
    TaskStanding,
)

log = logging.getLogger("fb.gateway")


def source_of(token: str) -> str:
    """'<service>/<instance>' of a liveliness token key fb/svc/<service>/<instance>."""
    parts = token.split("/")
    if len(parts) != 4 or parts[:2] != [keys.ROOT, "svc"]:
        raise ValueError(f"{token!r} is not a service token key")
    return f"{parts[2]}/{parts[3]}"


class Lifelines:
    def __init__(self, state: GatewayState) -> None:
        self.state = state
        self._changes: asyncio.Queue[tuple[str, bool]] = asyncio.Queue()
        self._worker: asyncio.Task[None] | None = None
        self._tasks: set[asyncio.Task[None]] = set()

    async def start(self) -> None:
        """Watch the tokens, then act on who is alive now (a snapshot: the watch's history has no end marker)."""
        bus = self.state.bus
        watch = getattr(bus, "watch_alive", None)  # ZenohBus and MemoryBus have it
        if watch is None:
            raise BusError(f"{type(bus).__name__} cannot watch liveliness tokens")
        watch(keys.ALL_SERVICE_TOKENS, lambda key, alive: self._changes.put_nowait((key, alive)))
        self.state.alive |= {source_of(k) for k in await bus.alive(keys.ALL_SERVICE_TOKENS)}
        self._spawn(self.catch_up())
        if self.state.is_alive("executor"):
            await self.requeue()
        if self.state.is_alive("robot-sim"):
            self._spawn(self.set_up_again())
        self._worker = asyncio.create_task(self._work())

    async def stop(self) -> None:
        for task in [self._worker, *self._tasks]:
            if task is not None:
                task.cancel()

    def _spawn(self, coro: Coroutine[Any, Any, None]) -> None:
        task = asyncio.create_task(coro)
        self._tasks.add(task)
        task.add_done_callback(self._tasks.discard)

    async def _work(self) -> None:
        while True:
            key, alive = await self._changes.get()
            try:
                source = source_of(key)
            except ValueError:
                log.warning("ignoring a liveliness token that is not a service's: %r", key)
                continue
            try:
                if alive and source not in self.state.alive:
                    self.state.alive.add(source)
                    await self._appeared(source)
                elif not alive and source in self.state.alive:
                    self.state.alive.discard(source)
                    await self._gone(source)
            except BusError as exc:  # the next change is still acted on
                log.warning("acting on %s %s: %s", source, "up" if alive else "gone", exc)

    async def _appeared(self, source: str) -> None:
        service = source.split("/", 1)[0]
        log.info("%s is up", source)
        if service in ("executor", "robot-sim"):  # a robot lost with such a service may be back
            await self.state.fleet.revive()
        if service == "executor":
            await self.requeue()
        elif service == "robot-sim":
            self._spawn(self.set_up_again())
            for robot in [r for r, s in self.state.sources.items() if s == source]:  # announced before its token came
                await self.state.fleet.robot_back(robot)

    async def _gone(self, source: str) -> None:
        service = source.split("/", 1)[0]
        log.warning("%s is gone (its liveliness token was withdrawn)", source)
        book = self.state.book
        # First: nothing more is handed to the robot it served, and what waits for it moves on (fleet.py).
        if service == "robot-sim":
            for robot in [r for r, s in self.state.sources.items() if s == source]:
                await self.state.fleet.robot_lost(robot, f"robot-sim ({source}), which drives {robot}, died", self.fail)
        elif service == "executor":  # the robot whose task it ran: a task handed to it now would wait in vain
            for robot in sorted(
                {r.robot for r in book.picked_up() if (t := book.track(r.id)) and t.executor == source}
            ):
                await self.state.fleet.robot_lost(robot, f"the executor ({source}) died", self.fail, cause="executor")
        for rec in book.picked_up():
            track = book.track(rec.id)
            assert track is not None
            if service == "executor" and track.executor == source:
                await self.fail(
                    rec, f"the executor ({source}) died while it ran the task: its liveliness token is gone"
                )
            elif service == "robot-sim" and self.state.sources.get(rec.robot) == source:
                await self.fail(
                    rec, f"robot-sim ({source}), which drives {rec.robot}, died while the task ran: its token is gone"
                )
            elif service == "perception" and not self.state.is_alive("perception"):
                await self.fail(rec, f"perception ({source}) died while the task ran: the brain sees nothing")
            elif service == "planner" and track.plans and not self.state.is_alive("planner"):
                await self.fail(rec, f"the planner ({source}) died while the task waited for its program")

    async def catch_up(self) -> None:
        """At start, for each task restored as running: what it missed while the gateway was down (the bus keeps no
        samples), and whether what ran it is still there. Its executor is asked how it stands (the result, if it
        ended); the simulator, what it injected and judged. A liveliness snapshot taken just after the gateway's
        session opened can lack a service that is alive, so the executor's answer decides, not the snapshot."""
        book, bus, timeout = self.state.book, self.state.bus, self.state.settings.query_timeout_s
        for rec in book.queued():  # handed over before the gateway stopped: it may have run to its end meanwhile
            track = book.track(rec.id)
            if track is None or track.dispatched_at is None:
                continue
            try:
                standing = await bus.query(
                    keys.executor_tasks(rec.robot), TaskQuery(task_id=rec.id), TaskStanding, timeout
                )
            except BusError as exc:  # its executor is not there: it is handed over again when one appears
                log.warning("task %s: could not ask the executor it was handed to how it stands: %s", rec.id, exc)
                continue
            if standing.standing == "ended" and standing.result is not None:
                log.info("task %s ran to its end while the gateway was down: %s", rec.id, standing.result.outcome)
                await book.on_result(standing.result)
        for rec in book.picked_up():
            track = book.track(rec.id)
            assert track is not None
            if track.result is None and track.executor:
                try:
                    standing = await bus.query(
                        keys.executor_tasks(rec.robot), TaskQuery(task_id=rec.id), TaskStanding, timeout
                    )
                except BusError as exc:
                    if track.executor not in self.state.alive:
                        await self.fail(
                            rec,
                            f"the executor that ran it ({track.executor}) is gone: it stopped while the gateway was "
                            f"down (asked how the task stands: {exc})",
                        )
                        continue
                    log.warning("task %s: could not ask its executor how it stands: %s", rec.id, exc)
                else:
                    if standing.standing == "ended" and standing.result is not None:
                        log.info("task %s ended while the gateway was down: %s", rec.id, standing.result.outcome)
                        await book.on_result(standing.result)
                    elif standing.standing == "unknown":
                        await self.fail(
                            rec,
                            f"the executor that ran it ({track.executor}) is gone: the executor of {rec.robot} now "
                            "does not know the task (it restarted while the gateway was down)",
                        )
                        continue
            if rec.judged and not rec.final:
                try:
                    refereed = await bus.query(
                        keys.sim_refereed(rec.robot),
                        TaskQuery(task_id=rec.id),
                        TaskRefereed,
                        timeout,
                        check=self.state.check_sealed,  # the simulator's answer alone
                    )
                except BadMessage as exc:
                    log.warning("task %s: %s", rec.id, exc)
                    continue
                except BusError as exc:  # the verdict's own wait decides
                    log.warning("task %s: could not ask the simulator what it injected and judged: %s", rec.id, exc)
                    continue
                for label in refereed.labels:
                    await book.on_label(label)
                if refereed.verdict is not None:
                    await book.on_verdict(refereed.verdict)
        # A task that waited for its program while no planner lives would wait in vain. Asked after the queries
        # above, when the liveliness watch has had time to report the services that are alive.
        planners = {
            s for s in {source_of(k) for k in await bus.alive(keys.ALL_SERVICE_TOKENS)} if s.startswith("planner/")
        }
        for rec in book.picked_up():
            track = book.track(rec.id)
            if track is not None and track.plans and not planners and not self.state.is_alive("planner"):
                await self.fail(rec, "no planner is alive: the task waited for its program while the gateway was down")

    async def on_plan_request(self, req: PlanRequest) -> None:
        """A program asked for while no planner is alive would never come: the task fails now."""
        rec = self.state.book.get(req.task_id)
        if rec is not None and not rec.final and not self.state.is_alive("planner"):
            await self.fail(rec, "no planner is alive: nobody can write the task's program (is the planner running?)")

    async def fail(self, rec: TaskRecord, reason: str) -> None:
        if await self.state.book.finish(rec.id, "failed", reason) is None:
            return
        log.warning("task %s failed: %s", rec.id, reason)
        try:
            await self.state.bus.publish(keys.task_cancel(rec.id), TaskCancel(task_id=rec.id, reason=reason))
        except BusError as exc:
            log.warning("could not tell the executor to drop task %s: %s", rec.id, exc)

    async def requeue(self) -> None:
        """Send the tasks handed to executors and not picked up again, and hand each idle robot its next (fleet.py)."""
        await self.state.fleet.redispatch()

    async def set_up_again(self) -> None:
        """Give the simulators the scenes of the tasks still queued (a robot-sim that restarted lost them)."""
        timeout = self.state.settings.query_timeout_s
        for rec in self.state.book.queued():
            if rec.scene is None:
                continue
            setup = SetupRequest(task_id=rec.id, scene=rec.scene, inject=rec.inject, instruction=rec.instruction)
            try:
                await self.state.bus.query(keys.sim_setup(rec.robot), setup, SetupReply, timeout)
            except RemoteError as exc:
                await self.fail(rec, f"the simulator refuses the task's scene now: {exc.message}")
            except BusError as exc:
                log.warning("task %s: its scene could not be set up again on %s: %s", rec.id, rec.robot, exc)
