"""Lock-step time: in the fast mode the simulation never runs more than a frame ahead of the brain.

Each camera frame and each primitive's result is a point (a number, `sync`, on the message). Once it has sent one,
the simulation does not step past the next point until every member that reacts to it has acknowledged it
(LockstepAck): a frame waits for perception (which acknowledges once it has published the frame's scene) and for
the executor (which acknowledges the scene once its monitors have looked and whatever they decided has been sent);
a result waits for the executor (once it has sent its next goal, or gone to wait for the world). What the brain
sends about a point is applied at a tick the points fix (a result's; the next point's after a frame, the engine
running ahead to it meanwhile: ahead.py, FB_SIM_LOCKSTEP_AHEAD), so a monitor that fires on a frame stops its
skill at the same tick on any machine, and a run repeats exactly whatever the load.

A member still thinking (the executor waiting for a program) says so (`hold`), which starts its timeout again. A
member that does not answer within the timeout is logged, reported (LockstepStall) and left out of later points
until it acknowledges again: a dead consumer never hangs the simulation.

Plain state: the engine calls it on the simulation's thread, and the clock is injected for the tests.
"""

from __future__ import annotations

import collections
import logging
import time
from collections.abc import Callable
from dataclasses import dataclass, field

log = logging.getLogger("fb.robot-sim")

PERCEPTION, EXECUTOR = "perception", "executor"
MEMBERS = (PERCEPTION, EXECUTOR)

Send = Callable[[int | None], None]  # sends the point's message with its sync number (None: nobody waits on it)


@dataclass
class Point:
    sync: int
    kind: str  # "frame" or "result"
    sim_time: float
    waiting: set[str]
    opened: float
    deadline: float


@dataclass(frozen=True)
class Stall:
    member: str
    sync: int
    kind: str
    sim_time: float
    waited_s: float


@dataclass
class Lockstep:
    """The points sent and the acknowledgements awaited; one point open at a time, the next queued behind it."""

    timeout_s: float
    on_stall: Callable[[Stall], None]
    clock: Callable[[], float] = time.monotonic
    point: Point | None = None
    absent: set[str] = field(default_factory=set)  # left out after a stall, until they acknowledge again
    stalls: int = 0
    points: int = 0
    _queue: collections.deque[tuple[str, float, Send]] = field(default_factory=collections.deque)
    _next: int = 1

    def members(self, kind: str) -> set[str]:
        """Who must acknowledge a point of this kind: a frame, perception and (through perception's scene) the
        executor; a result, the executor."""
        if kind == "frame":
            return set() if PERCEPTION in self.absent else {PERCEPTION, EXECUTOR} - self.absent
        return {EXECUTOR} - self.absent  # a result; a task's beginning

    def begin(self, sim_time: float) -> int | None:
        """A task begins (its scene just loaded): a point the executor acknowledges once it is done beginning, so
        nothing of the new episode happens before it has heard the episode began. Its number, for the reply."""
        sync: list[int | None] = []
        self.submit("begin", sim_time, sync.append)
        return sync[0] if sync else None

    def submit(self, kind: str, sim_time: float, send: Send) -> None:
        """Send a point's message now, or once the open point is acknowledged (in order)."""
        if self.point is not None or self._queue:
            self._queue.append((kind, sim_time, send))
            return
        self._open(kind, sim_time, send)

    def _open(self, kind: str, sim_time: float, send: Send) -> None:
        waiting = self.members(kind)
        if not waiting:
            send(None)
            return
        sync, self._next = self._next, self._next + 1
        now = self.clock()
        self.point = Point(sync, kind, sim_time, waiting, now, now + self.timeout_s)
        self.points += 1
        send(sync)

    @property
    def blocked(self) -> bool:
        return self.point is not None or bool(self._queue)

    @property
    def queued(self) -> bool:
        """A point waits behind the open one (the simulation ran ahead to it)."""
        return bool(self._queue)

    def ack(self, member: str, sync: int, hold: bool = False, scene: bool = True) -> None:
        """A member's acknowledgement (or hold) of point `sync`; one of an earlier point says nothing new.
        scene=False: perception could not perceive the frame, so the executor will see no scene of it."""
        if member not in MEMBERS:
            return
        if member in self.absent:
            log.info("lock-step: %s acknowledges again (point %d)", member, sync)
            self.absent.discard(member)
        p = self.point
        if p is None or sync < p.sync or member not in p.waiting:
            return
        if hold:
            p.deadline = self.clock() + self.timeout_s
            return
        p.waiting.discard(member)
        if member == PERCEPTION and not scene:
            p.waiting.discard(EXECUTOR)
        if not p.waiting:
            self._release()

    def _release(self) -> None:
        self.point = None
        while self.point is None and self._queue:
            self._open(*self._queue.popleft())

    def remaining(self) -> float | None:
        """Seconds of wall time until the open point's deadline (None: no point open). At the deadline, whoever has
        not acknowledged is reported, left out, and the point released: the caller steps on."""
        p = self.point
        if p is None:
            return None
        left = p.deadline - self.clock()
        if left > 0:
            return left
        waited = self.clock() - p.opened
        # Without perception's scene the executor cannot acknowledge a frame: only perception stalled.
        stalled = {PERCEPTION} if p.kind == "frame" and PERCEPTION in p.waiting else p.waiting
        for member in sorted(stalled):
            self.absent.add(member)
            self.stalls += 1
            log.warning(
                "lock-step: %s did not acknowledge %s %d (t=%.3f s) within %.1f s: the simulation goes on without it",
                member,
                p.kind,
                p.sync,
                p.sim_time,
                waited,
            )
            self.on_stall(Stall(member, p.sync, p.kind, p.sim_time, waited))
        self._release()
        return self.remaining() if self.point is not None else None

    def gone(self, member: str) -> None:
        """Every process of `member` is gone (its liveliness tokens withdrawn): it is left out at once, and the point
        waiting on it is reported and released, without waiting out the timeout."""
        if member not in MEMBERS or member in self.absent:
            return
        self.absent.add(member)
        p = self.point
        if p is None or member not in p.waiting:
            return
        self.stalls += 1
        log.warning("lock-step: %s is gone: %s %d (t=%.3f s) goes on without it", member, p.kind, p.sync, p.sim_time)
        self.on_stall(Stall(member, p.sync, p.kind, p.sim_time, self.clock() - p.opened))
        p.waiting.discard(member)
        if member == PERCEPTION and p.kind == "frame":
            p.waiting.discard(EXECUTOR)  # it sees frames through perception's scenes
        if not p.waiting:
            self._release()

    def back(self, member: str) -> None:
        """A process of `member` appeared: it is waited for again from the next point on."""
        self.absent.discard(member)

    def clear(self) -> None:
        """A new scene was loaded: the points of the old one are no one's concern (late acknowledgements of them are
        of earlier numbers, and say nothing), and every member is waited for again (one that died and came back
        acknowledges only points it is waited for)."""
        self.point = None
        self._queue.clear()
        self.absent.clear()
