"""Who measures is not who is measured: each injected anomaly paired with the brain's detection of it.

Pure, and outside the brain: the gateway pairs when it builds a task record, and the benchmarks read that record.
A detection pairs with an injection only when all three hold:

- it is about what was injected (`concerns`): the label names the objects the injection acted on (what it moved,
  hid, dropped or brought in, and the object or goal an obstacle was put beside or on), and the detection names
  one of them; a monitor names what its firing condition tests, not what its `unless` clause does
  (shared.program.about: in stacking every monitor's condition ends in `and not on_top(top, base)`, which is no
  reason to credit the top block's monitor with what happened to the base). An injection about the whole view
  (sensor noise) pairs with a detector of the whole view (a frame-quality monitor) only;
- its kind can see that anomaly, and it came within that kind's window after the injection's effect
  (sightings.py: the table of kinds and windows, and why each window is what it is);
- neither is paired already: each label, in injection order, takes the earliest detection that fits and is
  still free, so a detection pairs with one injection at most and an injection with one detection.

A label whose injection did nothing is listed as not applied; an injection no detection fits is undetected,
whether or not the task succeeded; its entry lists, for the reader, the detections about its objects that came
after it and why each did not pair (`unpaired`).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

from services.gateway.sightings import EPS_S, Sight, sight
from shared.messages import AnomalyLabel

MAX_UNPAIRED = 3  # of the detections about an undetected injection's objects, how many its entry lists

Monitors = Mapping[str, Sequence[str]]  # a program's monitors by name -> the objects their firing condition tests


def label_objects(label: AnomalyLabel) -> list[str]:
    """What the injection acted on, as the simulator labelled it (a label from before `objects`: its object)."""
    return list(label.objects) or ([label.object] if label.object else [])


def detection_objects(detection: Mapping[str, Any], monitors: Monitors | None = None) -> list[str]:
    """What a detection is about. A monitor's: what its firing condition tests, from the program's monitors
    (`monitors`); the record's own list, which the executor takes from the whole condition, only for a monitor
    no program of the task names (a record from before programs were kept)."""
    if detection.get("detector") == "monitor" and monitors is not None and detection.get("name") in monitors:
        return list(monitors[str(detection["name"])])
    return list(detection.get("objects") or ())


def concerns(detection: Mapping[str, Any], label: AnomalyLabel, monitors: Monitors | None = None) -> bool:
    """Whether a detection is about what the label's injection acted on (its kind and time aside)."""
    injected = label_objects(label)
    if not injected:
        return bool(detection.get("perception")) and not detection_objects(detection, monitors)
    return bool(set(detection_objects(detection, monitors)) & set(injected))


def _why_not(detection: Mapping[str, Any], label: AnomalyLabel, how: Sight | None, taken: bool) -> str | None:
    """Why a detection about the label's objects does not pair with it (None: it pairs)."""
    at = float(detection.get("detected_sim_s", 0.0))
    if how is None:
        return f"no detection can pair with an anomaly of type {label.type}"
    closes = how.closes(label, str(detection.get("detector")))
    if closes is None:
        return f"a {detection.get('detector')} detection cannot see {label.type}"
    if at > closes + EPS_S:
        return f"{at - closes:.2f} s after its window closed"
    if taken:
        return "paired with an earlier injection"
    return None


def pair(
    labels: list[AnomalyLabel], detections: list[dict[str, Any]], monitors: Monitors | None = None
) -> list[dict[str, Any]]:
    """One entry per label, in injection order: the label, `status` (detected, undetected or not_applied), the
    effect's time (`effect_sim_s`), and for a detected one the detection's detector, name, tier, resolved,
    latency (`latency_sim_s`: simulated, from the effect; `latency_s`: wall, from the injection, the only wall
    time a label has) and penalty. `monitors`: the task's programs' monitors by name -> the objects their firing
    condition tests."""
    taken: set[int] = set()
    by_time = sorted(enumerate(detections), key=lambda item: float(item[1].get("detected_sim_s", 0.0)))
    out = []
    for label in sorted(labels, key=lambda lb: lb.sim_time):
        how = sight(label)
        effect = how.effect_time(label) if how is not None else label.sim_time
        entry: dict[str, Any] = {
            "type": label.type,
            "class": label.cls,
            "objects": list(label.objects),
            "injected_sim_s": label.sim_time,
            "effect_sim_s": effect,
            "injected_at": label.wall_time,
            "trigger": label.trigger,
            "details": label.details,
        }
        if not label.applied:
            out.append({**entry, "status": "not_applied"})
            continue
        about = [
            (i, d)
            for i, d in by_time
            if float(d.get("detected_sim_s", 0.0)) >= label.sim_time - EPS_S and concerns(d, label, monitors)
        ]
        match = next(((i, d) for i, d in about if _why_not(d, label, how, i in taken) is None), None)
        if match is None:
            unpaired = [
                {
                    "detector": d.get("detector"),
                    "name": d.get("name"),
                    "tier": d.get("tier"),
                    "latency_sim_s": float(d.get("detected_sim_s", 0.0)) - effect,
                    "why": _why_not(d, label, how, i in taken),
                }
                for i, d in about[:MAX_UNPAIRED]
            ]
            out.append({**entry, "status": "undetected", "unpaired": unpaired})
            continue
        i, d = match
        taken.add(i)
        found = {
            "status": "detected",
            "detector": d.get("detector"),
            "name": d.get("name"),
            "tier": d.get("tier"),
            "resolved": d.get("resolved"),
            "latency_sim_s": float(d.get("detected_sim_s", effect)) - effect,
            "latency_s": d.get("detected_at", label.wall_time) - label.wall_time,
        }
        for k in ("penalty_s", "penalty_sim_s"):
            if k in d:
                found[k] = d[k]
        out.append({**entry, **found})
    return out
