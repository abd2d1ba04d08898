"""Pairing injections with detections, outside the brain: a detection counts only if it is about the injection."""

from __future__ import annotations

from typing import Any

from services.gateway.attribution import pair
from shared.messages import AnomalyLabel


def label(kind: str, objects: list[str], at: float, applied: bool = True) -> AnomalyLabel:
    return AnomalyLabel(
        robot="r",
        task_id="t",
        type=kind,
        cls="predictable",
        sim_time=at,
        objects=objects,
        applied=applied,
        wall_time=at,
    )


def monitor(name: str, objects: list[str], at: float, perception: bool = False, tier: int = 1) -> dict[str, Any]:
    return {
        "detector": "monitor",
        "name": name,
        "objects": objects,
        "perception": perception,
        "tier": tier,
        "resolved": True,
        "detected_sim_s": at,
        "detected_at": at,
        "penalty_sim_s": 0.2,
    }


def test_a_monitor_about_another_object_is_not_a_detection_of_the_displacement() -> None:
    """The old pairing booked any detection after an injection as that injection: no more."""
    [entry] = pair([label("object_displacement", ["blue_block"], 1.0)], [monitor("red_moved", ["red_block"], 3.0)])
    assert entry["status"] == "undetected"


def test_the_first_detection_about_the_object_at_or_after_it_pairs() -> None:
    detections = [
        monitor("red_moved_early", ["red_block"], 0.5),  # before the injection: not about it
        monitor("red_moved", ["red_block"], 1.2),
        monitor("red_moved_again", ["red_block"], 1.5),
    ]
    [entry] = pair([label("object_displacement", ["red_block"], 1.0)], detections)
    assert (entry["status"], entry["name"], entry["tier"]) == ("detected", "red_moved", 1)
    assert abs(entry["latency_sim_s"] - 0.2) < 1e-9
    assert entry["penalty_sim_s"] == 0.2


def test_noise_pairs_with_a_detector_of_the_whole_view_only() -> None:
    detections = [monitor("red_nudged", ["red_block"], 1.1), monitor("noisy", [], 1.3, perception=True)]
    [entry] = pair([label("sensor_noise", [], 1.0)], detections)
    assert (entry["status"], entry["name"]) == ("detected", "noisy")


def test_each_detection_pairs_with_one_injection() -> None:
    labels = [label("object_displacement", ["red_block"], 1.0), label("pose_deviation", ["red_block"], 1.1)]
    first, second = pair(labels, [monitor("red_moved", ["red_block"], 1.2)])
    assert first["status"] == "detected" and second["status"] == "undetected"


def test_an_obstacle_pairs_through_what_it_obstructs() -> None:
    escalation = {"detector": "escalation", "objects": ["blue_block"], "tier": 3, "detected_sim_s": 5.0}
    [entry] = pair([label("mid_task_obstruction", ["obstacle_2", "blue_block"], 4.0)], [escalation])
    assert (entry["status"], entry["tier"], entry["detector"]) == ("detected", 3, "escalation")


def test_an_injection_that_did_nothing_is_not_applied_and_takes_no_detection() -> None:
    labels = [label("gripper_slip", ["red_block"], 1.0, applied=False), label("partial_drop", ["red_block"], 1.5)]
    slip, drop = pair(labels, [{"detector": "postcondition", "objects": ["red_block"], "detected_sim_s": 2.0}])
    assert slip["status"] == "not_applied" and drop["status"] == "detected"
