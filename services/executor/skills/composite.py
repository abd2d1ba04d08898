"""Skills built from the others: pick (locate, move above, grasp, lift).

They validate what they can up front (SkillRefused with a reason) and then run the stages as one generator,
one yield per control tick, so they can be cancelled at any tick; a stage that fails ends the skill with that
stage's reason.
"""

from __future__ import annotations

from services.executor.skills.arm import Arm
from services.executor.skills.basic import PREGRASP_HEIGHT, check_graspable, grasp, lift, locate, move_above
from services.executor.skills.registry import OBJECT, SkillGen, fail, in_range, ok, skill
from shared.params import number


@skill("pick", OBJECT, number("height", 0.15, "lift (m)"))
def pick(arm: Arm, object: str, height: float) -> SkillGen:
    """Locate the object, move above it, grasp it and lift it (the four skills in one)."""
    check_graspable(arm, object)
    in_range("height", height, 0.0, 0.5)

    def run() -> SkillGen:
        stages = (
            ("locate", lambda: locate(arm, object)),
            ("move_above", lambda: move_above(arm, object, PREGRASP_HEIGHT)),
            ("grasp", lambda: grasp(arm, object)),
            ("lift", lambda: lift(arm, height)),
        )
        data: dict = {}
        for name, start in stages:
            status, reason, data = yield from start()  # a stage's SkillRefused ends the skill, refused
            if status != "succeeded":
                return fail(f"pick: {name} failed: {reason}", data)
        return ok({"object": object, "gripper": arm.gripper_signals()[2], "tcp": arm.tcp_pos().tolist()})

    return run()
