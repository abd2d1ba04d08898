"""Which object a task is judged about: scene.target, else what the instruction names, else the scene's default."""

from __future__ import annotations

import pytest

from sim.scenes import get_scene
from tests.sim.util import referee


@pytest.mark.parametrize(
    ("scene", "instruction", "target", "base"),
    [
        ("block_picking", "pick up the green block", "green_block", None),
        ("block_picking", "Grab the BLUE cube!", "blue_block", None),
        ("block_picking", "pick it up", "red_block", None),  # names none: the default
        ("block_stacking", "stack the blue block on the red block", "blue_block", "red_block"),
        ("block_stacking", "stack the green cube onto the blue cube", "green_block", "blue_block"),
        ("block_stacking", "stack the red block on the blue block", "red_block", "blue_block"),
        ("block_stacking", "place the red cube onto the green one", "red_block", "green_block"),
        ("block_stacking", "put the blue one on top of the red cube", "blue_block", "red_block"),
        ("block_stacking", "stack green on red", "green_block", "red_block"),
        ("toy_storing", "put the toy in the box", "toy", None),
    ],
)
def test_the_instruction_names_the_target(scene: str, instruction: str, target: str, base: str | None) -> None:
    sc = get_scene(scene).for_task(None, instruction)
    assert sc.target == target
    if base is not None:
        assert sc.base == base  # type: ignore[attr-defined]


def test_an_explicit_target_wins_and_nonsense_is_refused() -> None:
    assert get_scene("block_picking").for_task("blue_block", "pick up the green block").target == "blue_block"
    with pytest.raises(ValueError, match="unknown target"):
        get_scene("block_picking").for_task("purple_block", None)
    with pytest.raises(ValueError, match="stacked on itself"):
        get_scene("block_stacking").for_task("blue_block", None)  # onto the default base, blue


def test_the_green_block_task_is_judged_about_the_green_block(bs) -> None:
    info = bs.reset("block_picking", 2, instruction="pick up the green block")
    assert info["target"] == "green_block"
    for skill in ("locate", "move_above", "grasp"):
        assert bs.run_skill(skill, {"object": "green_block"}).status == "succeeded"
    assert bs.run_skill("lift").status == "succeeded"
    verdict = referee(bs)
    assert verdict.status == "succeeded", verdict.reason
    assert "green_block" in verdict.data["reason"]
