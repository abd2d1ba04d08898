"""MAH tiers 2 and 3 for one task: where an anomaly the tree could not handle goes, within the task's budget.

Tier 2 is the local anomaly expert: it is asked for a diagnosis, and its recovery steps are edited into the
tree in place of the failed node. Tier 3 is the cortex replanning the task; the executor asks for the new
program, this module only counts the replans left.
"""

from __future__ import annotations

import time
from collections.abc import Awaitable, Callable
from dataclasses import dataclass
from typing import Any, Literal

from services.executor.het_runner import Anomaly, HetRunner
from shared.bus import Bus, keys
from shared.errors import BusError
from shared.messages import DiagnoseRequest, Diagnosis
from shared.program import HetEditError, HetProgram, SkillNode, fresh_ids, replace_node
from shared.timeouts import EXPERT_SETTINGS


@dataclass(frozen=True)
class Recovery:
    """Tier 2's answer: the edited tree, where to resume it, and what the expert said."""

    program: HetProgram
    first: str  # the id of the first recovery step
    reason: str
    skills: list[Any]  # the recovery steps' skills, as the expert named them


class Tiers:
    """One task's budget of tier-2 recoveries and tier-3 replans, and the way to the anomaly expert."""

    def __init__(
        self,
        bus: Bus,
        max_tier2: int,
        max_replans: int,
        expert_timeout_s: float,
        think: Callable[[float, float], Awaitable[object]] | None = None,
        clock: Callable[[], float] = lambda: 0.0,
    ) -> None:
        """think(seconds, since): the world goes on for a diagnosis's modelled latency (Senses.think); clock: the
        robot's simulated clock, when the expert is asked."""
        self.bus = bus
        self.think = think
        self.clock = clock
        self.tier2_left = max_tier2
        self.replans_left = max_replans
        self.expert_timeout_s = expert_timeout_s

    def local(self, anomaly: Anomaly, runner: HetRunner) -> bool:
        """Tier 2 first: when the failure is in the main traversal (its node is the runner's current one)."""
        return self.tier2_left > 0 and anomaly.node is not None and anomaly.node == runner.current

    async def recover(
        self,
        task_id: str,
        anomaly: Anomaly,
        program: HetProgram,
        held: str | None,
        record: dict[str, Any],
        objects: list[str] | None = None,
        backend: Literal["auto", "llm"] = "auto",
    ) -> Recovery | None:
        """Ask the expert and edit its steps into `program` in place of the anomaly's node; None: go to tier 3.

        The expert's reason (and why its steps could not be edited in) goes into the anomaly's `record`.
        """
        t0, asked = time.monotonic(), self.clock()
        try:
            diagnosis = await self.bus.query(
                keys.expert_diagnose(),
                DiagnoseRequest(
                    task_id=task_id,
                    skill=anomaly.skill or anomaly.kind,
                    params=anomaly.args,
                    reason=anomaly.reason,
                    held=held,
                    objects=list(objects or []),
                    backend=backend,
                ),
                Diagnosis,
                self.expert_timeout_s,
            )
        except BusError as exc:
            why = f"the anomaly expert did not answer: {exc}"
            if "within" in str(exc):  # timed out, not refused: say which settings bound the wait
                why += f" (the wait follows {EXPERT_SETTINGS}: a slow model needs a larger FB_EXPERT_TIMEOUT_S)"
            diagnosis = Diagnosis(action="escalate", reason=why, decided_by="none")
        record["expert_s"] = round(time.monotonic() - t0, 3)  # the wait for the decision (wall time)
        record["expert_modelled_s"] = round(diagnosis.modelled_s, 3)
        if self.think is not None:
            await self.think(diagnosis.modelled_s, asked)
        record["diagnosis"] = diagnosis.reason
        record["expert"] = diagnosis.decided_by
        if diagnosis.model_refused:
            record["expert_model_refused"] = diagnosis.model_refused
        if diagnosis.action == "escalate" or not diagnosis.steps:
            return None
        ids = fresh_ids(program, len(diagnosis.steps))
        steps = [
            SkillNode(
                id=i, skill=str(st["skill"]), args=dict(st.get("args", {})), description=f"recovery: {st['skill']}"
            )
            for i, st in zip(ids, diagnosis.steps, strict=True)
        ]
        assert anomaly.node is not None
        try:
            edited = replace_node(program, anomaly.node, steps)
        except HetEditError as exc:
            record["diagnosis"] += f" (could not edit the tree: {exc})"
            return None
        self.tier2_left -= 1
        return Recovery(edited, ids[0], diagnosis.reason, [st["skill"] for st in diagnosis.steps])

    def replan(self) -> bool:
        """Take one tier-3 replan from the budget; False when none is left."""
        if self.replans_left <= 0:
            return False
        self.replans_left -= 1
        return True
