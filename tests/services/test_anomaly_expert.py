"""The anomaly expert's rules: a failed grasp is reorganized, everything else escalated with a reason."""

from __future__ import annotations

import pytest

from services.anomaly_expert.core import diagnose
from shared.messages import DiagnoseRequest


@pytest.mark.parametrize("reason", ["nothing between the fingers", "red_block not grasped", "slipped during lift"])
def test_grasp_failures_are_reorganized(reason: str) -> None:
    d = diagnose(DiagnoseRequest(task_id="t1", skill="grasp", params={"object": "red_block"}, reason=reason))
    assert d.action == "reorganize"
    assert "red_block" in d.reason and reason in d.reason
    assert [s["skill"] for s in d.steps][-3:] == ["locate", "move_above", "grasp"]
    assert all(s["args"] == {"object": "red_block"} for s in d.steps[-3:])
    assert d.steps[0]["skill"] == "open_gripper"


@pytest.mark.parametrize(
    ("skill", "params", "reason"),
    [
        ("grasp", {"object": "red_block"}, "joint 3 limit"),
        ("grasp", {}, "nothing between the fingers"),  # no object to re-locate
        ("grasp", {"object": 3}, "nothing between the fingers"),
        ("lift", {}, "slipped"),
        ("move_above", {"object": "red_block"}, "target outside the workspace"),
        ("locate", {"object": "red_block"}, "not seen by the camera"),
    ],
)
def test_other_failures_escalate_with_a_reason(skill: str, params: dict[str, object], reason: str) -> None:
    d = diagnose(DiagnoseRequest(task_id="t1", skill=skill, params=params, reason=reason))  # type: ignore[arg-type]
    assert d.action == "escalate" and d.steps == []
    assert skill in d.reason and reason in d.reason


def test_an_object_lost_while_carried_is_picked_up_again_and_the_step_redone() -> None:
    d = diagnose(
        DiagnoseRequest(
            task_id="t",
            skill="place_on",
            params={"object": "red_block", "target": "blue_block"},
            reason="red_block is no longer held after place_on (post-condition holding('red_block') is false)",
            held="red_block",
        )
    )
    assert d.action == "reorganize"
    steps = [s["skill"] for s in d.steps]
    assert steps == [
        "open_gripper",
        "home",
        "locate",
        "move_above",
        "grasp",
        "lift",
        "place_on",
    ]  # lifted, then carried
    assert d.steps[-1]["args"] == {"object": "red_block", "target": "blue_block"}


def test_an_object_lost_in_its_lift_is_lifted_once() -> None:
    reason = "pen is no longer held after lift (post-condition holding('pen') is false)"
    d = diagnose(DiagnoseRequest(task_id="t", skill="lift", params={"height": 0.15}, reason=reason, held="pen"))
    assert [s["skill"] for s in d.steps] == ["open_gripper", "home", "locate", "move_above", "grasp", "lift"]
    assert d.steps[-1]["args"] == {"height": 0.15}


def test_a_place_that_lost_its_object_on_the_way_is_recovered_with_what_it_carried() -> None:
    """The skill's own failure (the gripper's signals after the carry) reads as the post-condition's does."""
    reason = (
        "toy is no longer held after the carry to above storage_box: the gripper reports nothing between its fingers"
    )
    d = diagnose(
        DiagnoseRequest(
            task_id="t",
            skill="place_in",
            params={"object": "toy", "container": "storage_box"},
            reason=reason,
            held="toy",
        )
    )
    assert d.action == "reorganize" and [s["skill"] for s in d.steps][-3:] == ["grasp", "lift", "place_in"]
