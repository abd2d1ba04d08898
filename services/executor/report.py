"""What the brain reports of a run: each anomaly it detected, by whom, about which objects, handled by which tier.

Pure: the executor adds to a `TaskReport` as the task runs and builds the TaskResult from it at the end. It
records what it detected and nothing it was told: pairing a detection with an injected anomaly happens outside
the brain (the gateway, the benches), from these records and the simulator's labels.

A detection record: `detector` (monitor, postcondition, skill_failure, escalation, program), `name` (the monitor,
the skill), `objects` (what it concerns), `perception` (a frame-quality detector about no object in particular),
`node`, `tier`, `resolved`, `reason`, and its times: `detected_at` (wall) and `detected_sim_s` (the robot's
clock); a tier-1 record has its handler's time penalty (`penalty_s`, `penalty_sim_s`).
"""

from __future__ import annotations

import re
import time
from dataclasses import dataclass, field
from typing import Any

from services.executor.het_runner import Anomaly, HetRunner
from shared.messages import TaskRequest, TaskResult
from shared.program import HetProgram, MonitorSpec, firing_objects, uses_predicate

# The anomalies of the tree itself: a bound reached, a program the runner cannot follow.
PROGRAM_KINDS = frozenset({"loop_bound", "jump_bound", "step_bound", "bad_program"})


@dataclass
class TaskReport:
    detections: list[dict[str, Any]] = field(default_factory=list)
    timings: dict[str, float] = field(default_factory=dict)
    objects: list[str] = field(default_factory=list)  # the names the robot's perception knows
    tier1_seen: dict[int, int] = field(default_factory=dict)  # per runner: its detections already reported

    def anomaly(self, anomaly: Anomaly, sim_now: float, program: HetProgram) -> dict[str, Any]:
        """The record of an anomaly the tree could not handle (tier 2 until it goes on to tier 3)."""
        record: dict[str, Any] = {
            **self._detector(anomaly, program),
            "node": anomaly.node,
            "reason": anomaly.reason,
            "tier": 2,
            "resolved": False,
            "detected_at": time.time(),
            "detected_sim_s": sim_now,
        }
        self.detections.append(record)
        return record

    def _detector(self, anomaly: Anomaly, program: HetProgram) -> dict[str, Any]:
        if anomaly.monitor is not None:  # a monitor with no handler, or one whose handler gave up or escalated
            return monitor_detector(anomaly.monitor, program)
        if anomaly.kind == "skill_failed" and "held" in anomaly.data:  # the post-condition holding(...) failed
            return {"detector": "postcondition", "name": anomaly.skill, "objects": [str(anomaly.data["held"])]}
        if anomaly.kind == "skill_failed":
            named = [v for v in anomaly.args.values() if isinstance(v, str) and v in self.objects]
            return {"detector": "skill_failure", "name": anomaly.skill, "objects": list(dict.fromkeys(named))}
        if anomaly.kind == "escalate":
            return {"detector": "escalation", "name": None, "objects": self.named_in(anomaly.reason)}
        kind = "program" if anomaly.kind in PROGRAM_KINDS else anomaly.kind
        return {"detector": kind, "name": anomaly.kind, "objects": []}

    def named_in(self, text: str) -> list[str]:
        """The objects a reason names, in the order it names them."""
        found = [(m.start(), name) for name in self.objects if (m := re.search(rf"\b{re.escape(name)}\b", text))]
        return [name for _, name in sorted(found)]

    def note_tier1(self, runner: HetRunner) -> None:
        """Monitors that fired and whose handler ran: anomalies handled by tier 1."""
        for d in runner.detections[self.tier1_seen.get(id(runner), 0) :]:
            if d.escalated:  # handed on by its handler: the tier-3 record is this detection
                continue
            self.detections.append(
                {
                    **monitor_detector(d.monitor, runner.program),
                    "node": d.node,
                    "tier": 1,
                    "resolved": d.handled,
                    "detected_at": d.wall_time,
                    "detected_sim_s": d.at,
                    "penalty_s": d.handler_wall_s,
                    "penalty_sim_s": d.handler_s,
                }
            )
        self.tier1_seen[id(runner)] = len(runner.detections)

    def settle_open_anomalies(self, resolved: bool) -> None:
        """An anomaly handed to tier 2 or 3 is resolved once the program ran on without another one."""
        for a in self.detections:
            if a.get("open"):
                a["resolved"] = resolved
                a.pop("open")

    def result(
        self,
        req: TaskRequest,
        outcome: str,
        reason: str,
        program: str,
        vlm_calls: int,
        *,
        first_program: str = "",
        attempts: int = 1,
        plan_source: dict[str, Any] | None = None,
    ) -> TaskResult:
        """The brain's account; first_program (canonical), attempts and plan_source are what memory learns from."""
        return TaskResult(
            task_id=req.task_id,
            robot=req.robot,
            instruction=req.instruction,
            outcome=outcome,  # type: ignore[arg-type]
            reason=reason,
            program=program,
            vlm_calls=vlm_calls,
            timings=self.timings,
            detections=self.detections,
            first_program=first_program,
            attempts=attempts,
            plan_source=plan_source or {},
            objects=self.objects,
        )


def monitor_detector(name: str, program: HetProgram) -> dict[str, Any]:
    """A monitor as a detector: the objects its condition is about; a frame-quality monitor about none of them
    (depth_noise() alone) watches the whole view."""
    spec: MonitorSpec | None = next((m for m in program.monitors if m.name == name), None)
    if spec is None:
        return {"detector": "monitor", "name": name, "objects": []}
    # What its firing condition tests, not what its `and not ...` exemption names (shared.program.about).
    objects = firing_objects(spec.cond)
    perception = not objects and uses_predicate(spec.cond, "depth_noise")
    return {"detector": "monitor", "name": name, "objects": objects, "perception": perception}
