"""Post-conditions the executor checks after a skill: a skill that carries an object must still hold it.

Pure: `Grip` follows what the gripper should hold from the skills that succeeded (the brain's own memory of what
the last grasp closed on), and `Grip.holding` says what it holds now from the gripper's signals alone: the
fingers stopped by contact while closing, as a Robotiq 2F-85 reports it. The executor reads the robot's state a
moment after a carrying skill and asks `Grip.confirm` whether the object is still there. A slip or drop the
program's monitors did not catch becomes a failed skill here, for tier 2.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from shared.messages import RobotState, SkillResult

CARRYING_SKILLS = frozenset(
    {"lift", "move_above", "move_to", "rotate", "tilt", "pour", "insert", "approach", "home", "pick"}
)
RELEASING_SKILLS = frozenset({"release", "open_gripper", "place_on", "place_in", "place_at", "place_upright"})
# The gripper statuses that say it still holds what it closed on: fingers stopped by the object, or still moving
# (they settle within a few ticks). At their commanded position, or stopped while opening, they hold nothing.
HOLDING_STATUSES = frozenset({"object_detected", "moving"})
POSTCHECK_S = 0.1  # simulated seconds after a carrying skill before its post-condition is read
GRIPPER_SETTLE_S = 1.0  # at most this much longer for the fingers to stop moving before it is read


@dataclass
class Grip:
    held: str | None = None  # the object the last successful grasp took, until a release
    last_held: str | None = None  # the object a post-condition found missing

    def holding(self, state: RobotState | None) -> str | None:
        """What the gripper holds now: the object the last grasp closed on, while the fingers say something is
        between them. Moving fingers keep the last word (they settle within a few ticks); fingers at their
        commanded position, or stopped while opening, hold nothing."""
        if self.held is None or state is None:
            return None
        return self.held if state.gripper_status in HOLDING_STATUSES else None

    def to_check(self, skill: str, args: Mapping[str, Any]) -> str | None:
        """After `skill` succeeded: the object it must still hold, or None when there is nothing to check."""
        if skill == "grasp":
            self.held = str(args.get("object"))
            return None
        if skill == "pick":  # grasp and lift in one: it must still hold what it grasped
            self.held = str(args.get("object"))
        if skill in RELEASING_SKILLS:
            self.held = None
            return None
        if self.held is None or skill not in CARRYING_SKILLS:
            return None
        return self.held

    def confirm(self, skill: str, result: SkillResult, holding: str | None) -> SkillResult:
        """The post-condition holding(held) against what the robot says it holds: `result`, or a failure."""
        if holding == self.held:
            return result
        held, self.held = self.held, None
        self.last_held = held
        return result.model_copy(
            update={
                "status": "failed",
                "reason": f"{held} is no longer held after {skill} (post-condition holding({held!r}) is false)",
                "data": {**result.data, "held": held},
            }
        )
