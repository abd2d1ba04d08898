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

When the gateway's own router goes (it died, or the gateway's link to it), every other service's token is withdrawn
at once, though the services may run on: a fleet's robot hosts keep their own routers and their tasks. Those
withdrawals are not deaths. A withdrawal is acted on `WITHDRAWN_HOLD_S` after it came, and it is the gateway's own
link that went when the bus said so (`Bus.linked`, at the withdrawal or then) or the gateway's own token was
withdrawn meanwhile. Its services are unseen (not alive, so nothing is handed to them) until the gateway is linked
again; then each has `RELINK_GRACE_S` to be seen again, and one that is not is gone as above. Once they are back,
the gateway catches up as it does at its start: what ended or was judged while it saw nothing, it asks for.
"""

from __future__ import annotations

import asyncio
import logging
from collections.abc import Coroutine
from typing import Any

from services.gateway.book import TaskRecord
from services.gateway.deps import GatewayState
from services.gateway.fleet import RESEND_S, SIM_UNREACHABLE
from shared.bus import keys
from shared.errors import BadMessage, BusError
from shared.messages import (
    PlanRequest,
    TaskCancel,
    TaskQuery,
    TaskRefereed,
    TaskStanding,
)

log = logging.getLogger("fb.gateway")

RELINK_GRACE_S = 6.0  # after the gateway's link is back, how long an unseen service has to be seen again
WITHDRAWN_HOLD_S = 0.25  # a withdrawal is acted on this long after it came: was it the gateway's own link?
LINK_POLL_S = 0.25  # how often, while unlinked, the gateway looks whether its link is back


def source_of(token: str) -> str:
    """'<service>/<instance>' of a liveliness token key fb/svc/<service>/<instance>."""
    parts = token.split("/")
    if len(parts) != 4 or parts[:2] != [keys.ROOT, "svc"]:
        raise ValueError(f"{token!r} is not a service token key")
    return f"{parts[2]}/{parts[3]}"


class Lifelines:
    def __init__(self, state: GatewayState, relink_grace_s: float = RELINK_GRACE_S) -> None:
        self.state = state
        self.relink_grace_s = relink_grace_s
        # (token key, True: appeared | False: withdrawn | None: unseen, withdrawn as the gateway's own link went |
        # "settle": a withdrawal held WITHDRAWN_HOLD_S is acted on)
        self._changes: asyncio.Queue[tuple[str, bool | str | None]] = asyncio.Queue()
        self._held: dict[str, float] = {}  # source -> when its withdrawal came, not acted on yet
        self._link_lost_at = -1e9  # the loop's time the gateway last saw its own link go
        self.own = f"{state.bus.service}/{state.bus.instance}"  # the gateway's own token's source
        self._worker: asyncio.Task[None] | None = None
        self._tasks: set[asyncio.Task[None]] = set()
        self.unseen: set[str] = set()  # sources withdrawn with the gateway's link, not seen again yet
        self._relinking: asyncio.Task[None] | None = None
        self._acting = asyncio.Lock()  # one change acted on at a time

    async def start(self) -> None:
        """Watch the tokens, then act on who is alive now (a snapshot: the watch's history has no end marker)."""
        bus = self.state.bus
        watch = getattr(bus, "watch_alive", None)  # ZenohBus and MemoryBus have it
        if watch is None:
            raise BusError(f"{type(bus).__name__} cannot watch liveliness tokens")
        watch(
            keys.ALL_SERVICE_TOKENS,
            lambda key, alive: self._changes.put_nowait((key, alive)),
            lambda key: self._changes.put_nowait((key, None)),
        )
        self.state.alive |= {source_of(k) for k in await bus.alive(keys.ALL_SERVICE_TOKENS)}
        self._spawn(self.catch_up())
        if self.state.is_alive("executor"):
            await self.requeue()
        if self.state.is_alive("robot-sim"):
            self._spawn(self.set_up_again())
        self._worker = asyncio.create_task(self._work())
        self._spawn(self._resend())

    async def _resend(self) -> None:
        """What was handed over and not picked up is sent again after a while (fleet.py's RESEND_S)."""
        while True:
            await asyncio.sleep(RESEND_S / 2)
            try:
                await self.state.fleet.resend_stale()
            except BusError as exc:
                log.warning("sending again what was not picked up: %s", exc)

    async def stop(self) -> None:
        for task in [self._worker, self._relinking, *self._tasks]:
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
                async with self._acting:
                    await self._take(key, source, alive)
            except BusError as exc:  # the next change is still acted on
                what = "up" if alive is True else "unseen" if alive is None else "gone"
                log.warning("acting on %s %s: %s", source, what, exc)

    async def _take(self, key: str, source: str, change: bool | str | None) -> None:
        """A change as it comes: a withdrawal is held (WITHDRAWN_HOLD_S), and settled before what follows it."""
        loop = asyncio.get_running_loop()
        if change is False:
            if source == self.own or not self.state.bus.linked():  # the gateway's own link went
                self._link_lost_at = loop.time()
                change = None
            elif source in self.state.alive or source in self.unseen:
                self._held[source] = loop.time()
                loop.call_later(WITHDRAWN_HOLD_S, self._changes.put_nowait, (key, "settle"))
                return
        elif change is None:
            self._link_lost_at = loop.time()
        if source in self._held:  # what came before this change: settled first
            came = self._held.pop(source)
            own_link = not self.state.bus.linked() or self._link_lost_at >= came - WITHDRAWN_HOLD_S
            await self._act(source, None if own_link else False)
        if isinstance(change, str):  # "settle": done above, or already by a later change
            return
        await self._act(source, change)

    async def _act(self, source: str, alive: bool | None) -> None:
        alive_now = self.state.alive
        if source == self.own and alive is not True:
            return  # the gateway's own token withdrawn: what it says of the link was taken in _take
        if alive:
            self.unseen.discard(source)
            if source not in alive_now:
                alive_now.add(source)
                await self._appeared(source)
        elif alive is None:  # the gateway's link went: not a death
            if source in alive_now:
                alive_now.discard(source)
                self.unseen.add(source)
                if self._relinking is None:
                    log.warning("the gateway lost its router: every service is unseen until its link is back")
                    self._relinking = asyncio.create_task(self._relink())
        elif source in alive_now or source in self.unseen:
            alive_now.discard(source)
            self.unseen.discard(source)
            await self._gone(source)

    async def _relink(self) -> None:
        """Once the link is back, each unseen service has `relink_grace_s` to be seen again; one that is not is gone.
        Then what the gateway missed meanwhile is asked for (`catch_up`)."""
        bus, loop = self.state.bus, asyncio.get_running_loop()
        while True:
            while not bus.linked():
                await asyncio.sleep(LINK_POLL_S)
            linked_at = loop.time()
            log.info("the gateway's link is back: %d service(s) to be seen again", len(self.unseen))
            while self.unseen and bus.linked() and loop.time() - linked_at < self.relink_grace_s:
                await asyncio.sleep(LINK_POLL_S)
            await self._acting.acquire()
            if bus.linked():
                break
            self._acting.release()  # lost again meanwhile: wait for the link once more
        try:
            self._relinking = None  # what is unseen from now on waits for the next relink
            for source in sorted(self.unseen):
                self.unseen.discard(source)
                log.warning("%s was not seen again within %.1f s of the gateway's relink", source, self.relink_grace_s)
                try:
                    await self._gone(source)
                except BusError as exc:
                    log.warning("acting on %s gone: %s", source, exc)
        finally:
            self._acting.release()
        self._spawn(self.catch_up())

    async def _appeared(self, source: str) -> None:
        service = source.split("/", 1)[0]
        log.info("%s is up", source)
        if service in ("executor", "robot-sim", "perception"):  # a robot lost with such a service may be back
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
        elif service == "perception":  # its robot sees nothing: a task handed to it would fail, as the one it ran
            for robot in sorted(r for r in self.state.robots if not self.state.fleet.sees(r)):
                why = f"perception ({source}) died: the brain sees nothing of {robot}"
                await self.state.fleet.robot_lost(robot, why, self.fail, cause="perception")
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
        for rec in self.state.book.queued():
            refused = await self.state.fleet.set_up(rec, rec.robot)
            if refused.startswith(SIM_UNREACHABLE):
                log.warning("task %s: its scene could not be set up again on %s: %s", rec.id, rec.robot, refused)
            elif refused:
                await self.fail(rec, f"the simulator refuses the task's scene now: {refused}")
