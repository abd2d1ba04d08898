"""Running ahead of the brain by a frame (FB_SIM_LOCKSTEP_AHEAD), and where the brain's commands land.

While the brain works on a frame, the simulation steps on to the next point (a frame, a primitive's result) and
waits there. What it sends meanwhile is held until the frame is acknowledged, so the brain hears of nothing after
the frame before it is done with it; the brain's commands that come meanwhile apply at that next point's tick.
Either way a command lands at a tick fixed by the points, one frame period (50 ms at 20 Hz) after the frame it is
about, on any machine. An acknowledgement waits for the commands its member says it sent before it (they come on
keys of their own, and may be handled after it).

Plain state, on the simulation's thread, beside the points themselves (lockstep.py); the engine says when it is in
lock-step and what an acknowledgement does once it applies.
"""

from __future__ import annotations

import collections
import logging
from collections.abc import Callable
from typing import Any

from services.robot_sim.lockstep import Lockstep
from shared.messages import LockstepAck, Message

log = logging.getLogger("fb.robot-sim")

Emit = Callable[[str, Message], None]
Done = Callable[[Any, BaseException | None], None]  # a command's reply: (result, None) or (None, the error)


class Gate:
    """What the simulation sends, held while it runs ahead of a frame, and the brain's commands, deferred meanwhile."""

    def __init__(
        self,
        lockstep: Lockstep,
        emit_now: Emit,
        ahead: bool,
        lockstepping: Callable[[], bool],
        apply: Callable[[LockstepAck], None],
    ) -> None:
        """ahead: FB_SIM_LOCKSTEP_AHEAD; lockstepping: whether the simulation is in lock-step now; apply: what an
        acknowledgement does once the commands it waits for have come."""
        self.lockstep = lockstep
        self._emit_now = emit_now
        self.ahead = ahead
        self._lockstepping = lockstepping
        self._apply = apply
        self._held: list[tuple[str, Message]] | None = None
        self._held_for = 0  # the point whose acknowledgement releases them
        self._deferring = False  # a frame was sent, and the next point is not reached yet
        self._deferred: list[tuple[Callable[[], Any], Done | None]] = []
        self._commands: collections.Counter[str] = collections.Counter()  # goals and cancels applied, by sender
        self._parked: collections.defaultdict[str, collections.deque[LockstepAck]] = collections.defaultdict(
            collections.deque
        )

    # ----- what the simulation sends -----------------------------------------------------------
    def hold_if_ahead(self) -> None:
        """A tick begins: past an open frame, what it sends is held until that frame is acknowledged."""
        p = self.lockstep.point
        if p is not None and self._held is None:
            self._held, self._held_for = [], p.sync

    def may_run_ahead(self) -> bool:
        """The open point is a frame with nothing queued behind it: the simulation may step on to the next one."""
        p = self.lockstep.point
        return self.ahead and p is not None and p.kind == "frame" and not self.lockstep.queued

    def emit(self, key: str, msg: Message) -> None:
        if self._held is not None:
            self._held.append((key, msg))
        else:
            self._emit_now(key, msg)

    def release(self, force: bool = False) -> None:
        """Send what was held, once the point it ran ahead of is released (force: now, as a capture or a load must)."""
        if self._held is None:
            return
        p = self.lockstep.point
        if force or p is None or p.sync != self._held_for:
            held, self._held = self._held, None
            for key, msg in held:
                self._emit_now(key, msg)

    def sent(self, kind: str, sync: int | None) -> None:
        """A point went out. After a frame, the brain's commands about it apply at the next point's tick, whenever
        they come; after one sent from the queue with another point behind it (the simulation is parked at that
        one's tick), they apply now, at that tick, since nothing steps until they have."""
        self._deferring = kind == "frame" and sync is not None and self.ahead and not self.lockstep.queued

    # ----- the brain's commands ----------------------------------------------------------------
    def at_point(self, fn: Callable[[], Any], done: Done | None = None) -> None:
        """A command of the brain's (a goal, a cancel, a task's end, a frame asked for): now, or, while the
        simulation runs ahead of a frame, at the next point's tick. done(result, error) replies."""
        if self._deferring and self._lockstepping():
            self._deferred.append((fn, done))
            return
        self._call(fn, done)

    def command(self, source: str, fn: Callable[[], None]) -> None:
        """A goal, a cancel or a task's end from `source`, at a point's tick, then counted (LockstepAck.commands)."""

        def apply() -> None:
            try:
                fn()
            finally:  # counted even if it failed: an acknowledgement that waits for it must not wait forever
                self.command_from(source)

        self.at_point(apply)

    def run_deferred(self) -> None:
        """A point is reached (or a scene loads): what waited for it applies now, and nothing more waits."""
        self._deferring = False
        deferred, self._deferred = self._deferred, []
        for fn, done in deferred:
            self._call(fn, done)

    @staticmethod
    def _call(fn: Callable[[], Any], done: Done | None) -> None:
        try:
            result = fn()
        except Exception as exc:  # one bad command must not stop the simulation at the point it was deferred to
            if done is None:
                log.exception("a command to the simulation failed")
            else:
                done(None, exc)
            return
        if done is not None:
            done(result, None)

    # ----- acknowledgements --------------------------------------------------------------------
    def ack(self, ack: LockstepAck, source: str) -> None:
        """A member's acknowledgement; applied once every goal and cancel it says it sent before it has come: until
        then it waits, and so does the simulation."""
        if self._commands[source] < ack.commands:
            self._parked[source].append(ack)
            return
        self._apply(ack)

    def command_from(self, source: str) -> None:
        """A goal or a cancel from `source` has been applied: an acknowledgement that waited for it applies now."""
        self._commands[source] += 1
        parked = self._parked.get(source)
        while parked and parked[0].commands <= self._commands[source]:
            self._apply(parked.popleft())

    def recount(self) -> None:
        """A task begins: commands are counted from its beginning (LockstepAck.commands)."""
        self._commands.clear()
        self._parked.clear()
