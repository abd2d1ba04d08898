"""The referee: judges a task from the simulator's ground truth once the brain's program has ended.

The brain's run ends when its program ends; whether the task succeeded is the scene's success predicate, which
must hold for the scene's hold duration. The referee watches the world for up to `timeout` simulated seconds
after the run (the world goes on: a block set down may still roll off) and gives its verdict as soon as the
predicate has held long enough, or what it found when the time is up. It never talks to the brain.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from sim.brainstem import SimBrainstem

JUDGE_TIMEOUT_S = 3.0  # simulated seconds the referee waits for the predicate to hold long enough


@dataclass(frozen=True)
class Judgement:
    task_id: str | None
    success: bool
    reason: str
    details: dict[str, Any]
    sim_time: float


class Referee:
    """One judgement at a time: `begin` after the brain's run, then `update` every tick until it returns one."""

    def __init__(self, bs: SimBrainstem) -> None:
        self.bs = bs
        self.task_id: str | None = None
        self.active = False
        self._t0 = 0.0
        self._timeout = JUDGE_TIMEOUT_S

    def begin(self, task_id: str | None, timeout: float = JUDGE_TIMEOUT_S) -> None:
        self.task_id, self.active = task_id, True
        self._t0, self._timeout = self.bs.world.time, timeout

    def cancel(self) -> None:
        self.active = False

    def update(self) -> Judgement | None:
        """The verdict once the predicate has held for its hold duration, or once the time is up; else None."""
        if not self.active:
            return None
        r = self.bs.success()
        t = self.bs.world.time
        if not r["success"] and t - self._t0 < self._timeout - 1e-9:
            return None
        self.active = False
        reason = str(r.get("reason", "")) or ("the success predicate holds" if r["success"] else "it does not hold")
        return Judgement(self.task_id, bool(r["success"]), reason, r, t)
