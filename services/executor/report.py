"""What the task record says of a run: the anomalies each tier saw, paired with the injections, and the result.

Pure: the executor adds to a `TaskReport` as the task runs and builds the TaskResult from it at the end.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any

from services.executor.het_runner import Anomaly, HetRunner
from shared.messages import AnomalyLabel, TaskRequest, TaskResult


@dataclass
class TaskReport:
    anomalies: list[dict[str, Any]] = field(default_factory=list)
    timings: dict[str, float] = field(default_factory=dict)
    labels: list[AnomalyLabel] = field(default_factory=list)  # ground truth of the injections, from the robot
    tier1_seen: dict[int, int] = field(default_factory=dict)  # per runner: its detections already reported

    def anomaly(self, anomaly: Anomaly, sim_now: float) -> dict[str, Any]:
        """The record of an anomaly the tree could not handle (tier 2 until it goes on to tier 3)."""
        record = {
            "type": anomaly.kind,
            "node": anomaly.node,
            "skill": anomaly.skill,
            "reason": anomaly.reason,
            "monitor": anomaly.monitor,
            "tier": 2,
            "resolved": False,
            "detected_at": time.time(),
            "detected_sim_s": sim_now,
        }
        self.anomalies.append(record)
        return record

    def note_tier1(self, runner: HetRunner) -> None:
        """Monitors that fired and whose handler ran: anomalies resolved by tier 1."""
        for d in runner.detections[self.tier1_seen.get(id(runner), 0) :]:
            self.anomalies.append(
                {
                    "type": "monitor",
                    "monitor": d.monitor,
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
        for a in self.anomalies:
            if a.get("tier") in (2, 3) and a.get("open"):
                a["resolved"] = resolved
                a.pop("open")

    def match_injections(self) -> None:
        """Pair each anomaly the tiers saw with the injection before it: its type, class and detection latency."""
        unmatched = sorted(self.labels, key=lambda lb: lb.wall_time)
        for record in sorted(self.anomalies, key=lambda a: a.get("detected_at", 0.0)):
            before = [lb for lb in unmatched if lb.wall_time <= record.get("detected_at", 0.0)]
            if not before:
                continue
            label = before[-1]
            unmatched.remove(label)
            record["detector"] = record["type"]
            record["type"] = label.type
            record["class"] = label.cls
            record["latency_s"] = record["detected_at"] - label.wall_time
            record["latency_sim_s"] = record.get("detected_sim_s", label.sim_time) - label.sim_time

    def result(
        self,
        req: TaskRequest,
        status: str,
        reason: str,
        program: str,
        vlm_calls: int,
        success: dict[str, Any],
    ) -> TaskResult:
        return TaskResult(
            task_id=req.task_id,
            robot=req.robot,
            instruction=req.instruction,
            status=status,  # type: ignore[arg-type]
            reason=reason,
            program=program,
            vlm_calls=vlm_calls,
            success=success,
            timings=self.timings,
            anomalies=self.anomalies,
            injected=[lb.model_dump(mode="json") for lb in self.labels],
        )
