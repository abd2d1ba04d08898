"""A monitor's detection record names what its firing condition tests, not what its exemption names: in stacking,
the red block's displacement monitor is about the red block, though its `and not on_top(red, blue)` names both."""

from __future__ import annotations

from services.executor.report import monitor_detector
from shared.program import parse_het
from tests.services.util import SKILLS

PROGRAM = """
@monitor(every=0.05)
def red_moved():
    return not holding("red_block") and moved("red_block", 0.03) and not on_top("red_block", "blue_block")

@handler(red_moved)
def again():
    locate("red_block")
    retry()

def main():
    locate("red_block")
"""


def test_a_monitors_detection_is_about_what_it_fires_on() -> None:
    program = parse_het(PROGRAM, SKILLS, ["red_block", "blue_block"])
    assert monitor_detector("red_moved", program)["objects"] == ["red_block"]
