"""button_pressing: press a spring-loaded button past 2/3 of its travel, then let it spring back."""

from __future__ import annotations

import numpy as np

from sim.fixtures import Button
from sim.robot_model import TABLE_Z
from sim.scenes.base import GroundTruth, Pose, Scene, SuccessCheck, yaw_quat
from sim.scenes.registry import register_scene

# Pressed past 2/3 of the 15 mm travel (10 mm; Meta-World's button-press counts ~2 cm of a longer
# stroke), then released: RoboCasa's button tasks require the button pressed and the gripper away
# (not touching it, and here the fingertips at least 2 cm above the cap's rest height).
PRESSED_FRACTION = 2 / 3
RELEASED_FRACTION = 0.2  # back up: within 20 % of its travel from rest
AWAY = 0.02
X_RANGE, Y_RANGE = (0.05, 0.30), (0.35, 0.60)


@register_scene("button_pressing")
class ButtonPressing(Scene):
    button = Button()
    objects = (button,)
    time_limit = 20.0
    default_target = "button"

    def __init__(self, target: str | None = None) -> None:
        super().__init__(target)
        self.max_depth = 0.0  # deepest press seen this episode (the predicate has memory)

    def sample_poses(self, rng: np.random.Generator) -> dict[str, Pose]:
        x, y = rng.uniform(*X_RANGE), rng.uniform(*Y_RANGE)
        return {"button": (np.array([x, y, TABLE_Z]), yaw_quat(float(rng.uniform(0, np.pi / 2))))}

    def check(self, gt: GroundTruth) -> SuccessCheck:
        b = self.button
        depth = -gt.joint_pos(b.joint)
        self.max_depth = max(self.max_depth, depth)
        rest_top = gt.object_pos("button")[2] + depth + 2 * b.CAP_HALF + 0.002
        fingertips = gt.tcp_pos()[2] - 0.015
        touching = gt.touching("button")
        details = {"depth": float(depth), "max_depth": float(self.max_depth), "gripper_touching": bool(touching)}
        if self.max_depth < PRESSED_FRACTION * b.travel:
            need = PRESSED_FRACTION * b.travel * 1000
            return SuccessCheck(
                False, f"button pressed at most {self.max_depth * 1000:.1f} mm, needs {need:.0f} mm", details
            )
        if depth > RELEASED_FRACTION * b.travel:
            return SuccessCheck(False, f"button was pressed but is still down {depth * 1000:.1f} mm", details)
        if touching or fingertips - rest_top < AWAY:
            return SuccessCheck(False, "button was pressed and is back up, but the gripper is not away", details)
        return SuccessCheck(True, f"button pressed {self.max_depth * 1000:.1f} mm and released", details)
