"""What a monitor is about: the objects of its firing condition, not of its `unless` clause."""

from __future__ import annotations

import pytest

from services.planner.offline import program_for
from shared.messages import SkillSpec
from shared.program import Expr, extract_program_text, firing_objects, objects_in, parse_het
from tests.services.test_offline_planner import SKILLS

BLOCKS = ["red_block", "blue_block", "green_block"]


def cond(text: str) -> Expr:
    program = parse_het(
        f"@monitor(every=0.05)\ndef m():\n    return {text}\n\ndef main():\n    home()\n",
        [SkillSpec(name="home", description="")],
        BLOCKS,
    )
    return program.monitors[0].cond


def test_every_stacking_monitor_is_about_its_own_block_not_the_stack_of_its_unless() -> None:
    """The offline planner ends each stacking monitor in `and not on_top(red, blue)`: both blocks are in every
    condition, yet each monitor watches one block."""
    text = extract_program_text(program_for("stack the red block on the blue block", BLOCKS))
    program = parse_het(text, SKILLS, BLOCKS)
    about = {m.name: firing_objects(m.cond) for m in program.monitors}
    whole = {m.name: objects_in(m.cond) for m in program.monitors}
    assert whole["blue_block_moved"] == ["blue_block", "red_block"]  # all it names, its exemption's included
    assert about == {
        "sensor_noisy": [],
        "red_block_moved": ["red_block"],
        "blue_block_moved": ["blue_block"],
        "red_block_nudged": ["red_block"],
        "blue_block_nudged": ["blue_block"],
        "red_block_hidden": ["red_block"],
        "red_block_crowded": ["red_block"],
        "blue_block_on_red_block": ["blue_block", "red_block"],  # the structure: both, in its firing condition
    }


@pytest.mark.parametrize(
    ("text", "about"),
    [
        ('moved("red_block", 0.02)', ["red_block"]),
        # the unless clause names both blocks: it narrows when the monitor fires, not what it is about
        ('not holding("blue_block") and moved("blue_block") and not on_top("red_block", "blue_block")', ["blue_block"]),
        # all under `not`, the firing test (not visible) among them
        (
            'not holding("red_block") and not visible("red_block") and not on_top("red_block", "blue_block")',
            ["red_block"],
        ),
        # no object shared: the unnegated clause fires, the negated one exempts
        ('moved("red_block") and not holding("blue_block")', ["red_block"]),
        ('moved("red_block") and moved("green_block")', ["red_block", "green_block"]),
        # an `or` fires on either branch, each read by the same rule
        (
            '(moved("red_block") and not on_top("red_block", "blue_block")) or moved("green_block")',
            ["red_block", "green_block"],
        ),
        ('distance(pose("red_block"), expected_pose("red_block")) > 0.02 and depth_noise() < 0.0015', ["red_block"]),
        ("depth_noise() > 0.0015", []),
    ],
)
def test_the_objects_a_condition_fires_about(text: str, about: list[str]) -> None:
    assert firing_objects(cond(text)) == about
