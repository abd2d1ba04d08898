"""Pairing injections with detections, outside the brain: a detection counts only if it is about what was
injected, of a kind that can see it, within that kind's window after the injection's effect, and free."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest

from services.gateway.attribution import concerns, pair
from services.gateway.book import TaskBook, TaskRecord
from services.gateway.sightings import CARRY_S, CHECK_S, CONTACT_S, SCENE_S, SIGHTS
from services.gateway.store import TaskStore
from shared.messages import AnomalyLabel, ProgramMessage, SceneSpec, TaskResult
from shared.program import parse_het
from sim.anomalies import ANOMALIES
from tests.services.util import OBJECTS, ROBOT, SKILLS


def label(kind: str, objects: list[str], at: float, applied: bool = True, **details: Any) -> AnomalyLabel:
    return AnomalyLabel(
        robot="r",
        task_id="t",
        type=kind,
        cls=SIGHTS[kind].cls,  # type: ignore[arg-type]
        sim_time=at,
        objects=objects,
        applied=applied,
        wall_time=at,
        details=details,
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


def failed(skill: str, objects: list[str], at: float, detector: str = "skill_failure") -> dict[str, Any]:
    return {"detector": detector, "name": skill, "objects": objects, "tier": 2, "detected_sim_s": at}


# What the executor records of a stacking monitor today: every object of its condition, its unless clause
# (`and not on_top("red_block", "blue_block")`) included; and what its firing condition tests.
STACKED = ["red_block", "blue_block"]
MONITORS = {"red_block_moved": ["red_block"], "blue_block_moved": ["blue_block"], "sensor_noisy": []}


def test_a_monitor_about_another_object_is_not_a_detection_of_the_displacement() -> None:
    [entry] = pair([label("object_displacement", ["blue_block"], 1.0)], [monitor("red_moved", ["red_block"], 1.2)])
    assert entry["status"] == "undetected"


def test_the_objects_of_a_monitors_unless_clause_do_not_count() -> None:
    """In stacking every monitor's record names both blocks: the red block's monitor is no sighting of the
    blue block's displacement, the blue block's is."""
    moved_blue = label("object_displacement", ["blue_block"], 1.0)
    red = monitor("red_block_moved", STACKED, 1.1)
    assert concerns(red, moved_blue)  # the record alone: the lenient reading
    assert not concerns(red, moved_blue, MONITORS)
    [entry] = pair([moved_blue], [red], MONITORS)
    assert entry["status"] == "undetected"
    [entry] = pair([moved_blue], [red, monitor("blue_block_moved", STACKED, 1.2)], MONITORS)
    assert (entry["status"], entry["name"]) == ("detected", "blue_block_moved")


def test_the_earliest_fitting_detection_pairs() -> None:
    detections = [
        monitor("red_moved_early", ["red_block"], 0.5),  # before the injection: not about it
        monitor("red_moved", ["red_block"], 1.2),
        monitor("red_moved_again", ["red_block"], 1.5),
    ]
    [entry] = pair([label("object_displacement", ["red_block"], 1.0)], detections)
    assert (entry["status"], entry["name"], entry["tier"]) == ("detected", "red_moved", 1)
    assert entry["latency_sim_s"] == pytest.approx(0.2) and entry["penalty_sim_s"] == 0.2


def test_a_kind_that_cannot_see_the_anomaly_does_not_pair() -> None:
    """A hold check failing is about the held object, never about an obstacle on the goal; a skill failure is
    no sighting of sensor noise."""
    obstruction = label("mid_task_obstruction", ["obstacle_2", "blue_block"], 4.0)
    [entry] = pair([obstruction], [failed("place_on", ["red_block", "blue_block"], 4.5, "postcondition")])
    assert entry["status"] == "undetected"
    assert entry["unpaired"][0]["why"] == "a postcondition detection cannot see mid_task_obstruction"
    [entry] = pair([obstruction], [failed("place_on", ["red_block", "blue_block"], 4.5)])
    assert (entry["status"], entry["detector"]) == ("detected", "skill_failure")
    noisy = {**failed("locate", [], 1.1), "perception": True}
    [entry] = pair([label("sensor_noise", [], 1.0, until=3.0)], [noisy])
    assert entry["status"] == "undetected"


@pytest.mark.parametrize(
    ("kind", "objects", "detection", "window"),
    [
        ("object_displacement", ["red_block"], lambda at: monitor("red_moved", ["red_block"], at), SCENE_S),
        ("object_displacement", ["red_block"], lambda at: failed("grasp", ["red_block"], at), CONTACT_S),
        ("gripper_slip", ["red_block"], lambda at: failed("lift", ["red_block"], at, "postcondition"), CARRY_S),
        (
            "cross_task_conflict",
            ["green_block", "blue_block"],
            lambda at: failed("place_on", ["blue_block"], at),
            CHECK_S,
        ),
    ],
)
def test_a_detection_counts_within_its_kinds_window_and_not_after(
    kind: str, objects: list[str], detection: Any, window: float
) -> None:
    inside = pair([label(kind, objects, 2.0)], [detection(2.0 + window - 0.01)])
    assert inside[0]["status"] == "detected" and inside[0]["latency_sim_s"] == pytest.approx(window - 0.01)
    [late] = pair([label(kind, objects, 2.0)], [detection(2.0 + window + 0.01)])
    assert late["status"] == "undetected" and late["unpaired"][0]["why"] == "0.01 s after its window closed"


def test_the_grasp_failure_steps_after_a_cross_task_conflict_is_not_its_detection() -> None:
    """What the issue saw: the conflict credited to the grasp of the intruder, 12 s later, on the way to the next
    item."""
    conflict = label("cross_task_conflict", ["paper_1", "recycling_bin"], 10.0)
    [entry] = pair([conflict], [failed("grasp", ["paper_1"], 22.14)])
    assert entry["status"] == "undetected"


def test_a_partial_drop_counts_from_the_drop() -> None:
    """The object hangs askew for `delay` first: its window and latency run from `drops_at`."""
    drop = label("partial_drop", ["red_block"], 1.0, drops_at=1.3)
    [entry] = pair([drop], [failed("lift", ["red_block"], 1.5, "postcondition")])
    assert entry["effect_sim_s"] == 1.3 and entry["latency_sim_s"] == pytest.approx(0.2)
    [entry] = pair([drop], [monitor("red_dropped", ["red_block"], 1.3 + SCENE_S - 0.01)])
    assert entry["status"] == "detected"  # 1.29 s after the injection, 0.99 s after the drop


def test_an_occlusion_is_seen_only_while_it_lasts() -> None:
    hidden = label("temporary_occlusion", ["red_block"], 1.0, until=2.0)
    [entry] = pair([hidden], [failed("locate", ["red_block"], 2.5)])
    assert entry["status"] == "detected"
    [entry] = pair([hidden], [failed("locate", ["red_block"], 3.5)])  # plate gone 1.5 s before: not it
    assert entry["status"] == "undetected"


def test_noise_pairs_with_a_detector_of_the_whole_view_only() -> None:
    detections = [monitor("red_nudged", ["red_block"], 1.1), monitor("noisy", [], 1.3, perception=True)]
    [entry] = pair([label("sensor_noise", [], 1.0, until=3.0)], detections)
    assert (entry["status"], entry["name"]) == ("detected", "noisy")


def test_each_detection_pairs_with_one_injection_and_each_injection_with_one_detection() -> None:
    labels = [label("object_displacement", ["red_block"], 1.0), label("pose_deviation", ["red_block"], 1.1)]
    first, second = pair(labels, [monitor("red_moved", ["red_block"], 1.2)])
    assert first["status"] == "detected" and second["status"] == "undetected"
    assert second["unpaired"][0]["why"] == "paired with an earlier injection"
    detections = [monitor("red_moved", ["red_block"], 1.2), monitor("red_nudged", ["red_block"], 1.3)]
    first, second = pair(labels, detections)
    assert (first["name"], second["name"]) == ("red_moved", "red_nudged")


def test_an_obstacle_pairs_through_what_it_obstructs() -> None:
    escalation = {"detector": "escalation", "objects": ["red_block", "blue_block"], "tier": 3, "detected_sim_s": 7.0}
    [entry] = pair([label("mid_task_obstruction", ["obstacle_2", "blue_block"], 4.0)], [escalation])
    assert (entry["status"], entry["tier"], entry["detector"]) == ("detected", 3, "escalation")


def test_an_injection_that_did_nothing_is_not_applied_and_takes_no_detection() -> None:
    labels = [label("gripper_slip", ["red_block"], 1.0, applied=False), label("partial_drop", ["red_block"], 1.5)]
    slip, drop = pair(labels, [failed("lift", ["red_block"], 2.0, "postcondition")])
    assert slip["status"] == "not_applied" and drop["status"] == "detected"


def test_a_type_the_table_does_not_know_pairs_with_nothing() -> None:
    odd = AnomalyLabel(robot="r", type="gremlins", cls="complex", sim_time=1.0, objects=["red_block"])
    [entry] = pair([odd], [monitor("red_moved", ["red_block"], 1.1)])
    assert entry["status"] == "undetected" and "gremlins" in entry["unpaired"][0]["why"]


def test_the_table_covers_every_type_the_simulator_injects_with_its_class() -> None:
    assert {name: s.cls for name, s in SIGHTS.items()} == {name: t.cls for name, t in ANOMALIES.items()}
    assert all(window <= SCENE_S for s in SIGHTS.values() for k, window in s.kinds.items() if k == "monitor")


# ---------------------------------------------------------------- the gateway's book: monitors from the programs
WATCH_BLUE = (
    "@monitor(every=0.05)\ndef blue_block_moved():\n"
    '    return not holding("blue_block") and moved("blue_block", 0.03) and not on_top("red_block", "blue_block")\n\n'
    "@monitor(every=0.05)\ndef red_block_moved():\n"
    '    return not holding("red_block") and moved("red_block", 0.03) and not on_top("red_block", "blue_block")\n\n'
    'def main():\n    locate("red_block")\n'
)


async def test_the_book_reads_what_each_monitor_fires_about_from_the_program_and_keeps_it(tmp_path: Path) -> None:
    """The executor's records name both blocks for every stacking monitor; the book pairs by the program's firing
    conditions, and still does after a restart (the monitors are kept with the task)."""
    book = TaskBook(TaskStore(tmp_path / "tasks.db"))
    book.add(TaskRecord(id="t", status="queued", instruction="stack", robot=ROBOT, scene=SceneSpec(name="s")))
    program = parse_het(WATCH_BLUE, SKILLS, OBJECTS)
    await book.on_program(ProgramMessage(task_id="t", ok=True, text=WATCH_BLUE, program=program))
    red = monitor("red_block_moved", ["red_block", "blue_block"], 2.1)
    result = TaskResult(task_id="t", robot=ROBOT, instruction="stack", outcome="completed", detections=[red])
    await book.on_result(result)
    await book.on_label(label("object_displacement", ["blue_block"], 2.0))
    rec = book.get("t")
    assert rec is not None and rec.injected[0]["status"] == "undetected"
    book.close()
    again = TaskBook(TaskStore(tmp_path / "tasks.db"))
    again.restore()
    track = again.track("t")
    assert track is not None and track.monitors == {
        "blue_block_moved": ["blue_block"],
        "red_block_moved": ["red_block"],
    }
    await again.finish("t", "succeeded", "")
    assert again.get("t").injected[0]["status"] == "undetected"  # type: ignore[union-attr]
    again.close()
