"""Who measures is not who is measured: each injected anomaly paired with the brain's detection of it.

Pure, and outside the brain: the gateway pairs when it builds a task record, and the benchmarks read that record.
An injection pairs with the first detection at or after it (on the robot's clock) that concerns the same object;
an injection about the whole view (sensor noise) pairs with a detector of the whole view (a frame-quality
monitor). A label whose injection did nothing is listed as not applied; an injection no detection is about is
undetected, whether or not the task succeeded. Each detection pairs with one injection at most.
"""

from __future__ import annotations

from typing import Any

from shared.messages import AnomalyLabel

EPS_S = 1e-6  # a detection on the same tick as its injection counts as at or after it


def concerns(detection: dict[str, Any], label: AnomalyLabel) -> bool:
    """Whether a detection is about what the label's injection did."""
    if not label.objects:
        return bool(detection.get("perception"))
    return bool(set(detection.get("objects") or ()) & set(label.objects))


def pair(labels: list[AnomalyLabel], detections: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """One entry per label, in injection order: the label, `status` (detected, undetected or not_applied), and for
    a detected one the detection's detector, name, tier, resolved, latency (simulated and wall) and penalty."""
    taken: set[int] = set()
    out = []
    for label in sorted(labels, key=lambda lb: lb.sim_time):
        entry: dict[str, Any] = {
            "type": label.type,
            "class": label.cls,
            "objects": list(label.objects),
            "injected_sim_s": label.sim_time,
            "injected_at": label.wall_time,
            "trigger": label.trigger,
            "details": label.details,
        }
        if not label.applied:
            out.append({**entry, "status": "not_applied"})
            continue
        match = next(
            (
                i
                for i, d in sorted(enumerate(detections), key=lambda item: item[1].get("detected_sim_s", 0.0))
                if i not in taken and d.get("detected_sim_s", 0.0) >= label.sim_time - EPS_S and concerns(d, label)
            ),
            None,
        )
        if match is None:
            out.append({**entry, "status": "undetected"})
            continue
        taken.add(match)
        d = detections[match]
        found = {
            "status": "detected",
            "detector": d.get("detector"),
            "name": d.get("name"),
            "tier": d.get("tier"),
            "resolved": d.get("resolved"),
            "latency_sim_s": d.get("detected_sim_s", label.sim_time) - label.sim_time,
            "latency_s": d.get("detected_at", label.wall_time) - label.wall_time,
        }
        for k in ("penalty_s", "penalty_sim_s"):
            if k in d:
                found[k] = d[k]
        out.append({**entry, **found})
    return out
