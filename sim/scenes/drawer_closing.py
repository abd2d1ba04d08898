"""drawer_closing: a cabinet drawer starts part-way open; push it shut and let go."""

from __future__ import annotations

import numpy as np

from sim.fixtures import Drawer
from sim.robot_model import TABLE_Z
from sim.scenes.base import GroundTruth, Pose, Scene, SuccessCheck, yaw_quat
from sim.scenes.registry import register_scene

# Closed = within 5 % of the travel (the brief; RoboCasa's drawer tasks normalise the joint to
# [0, 1] open and, like its button task, also require the gripper away). Meta-World's
# drawer-close is looser (within ~5.5 cm of shut).
CLOSED_FRACTION = 0.05
OPEN_RANGE = (0.06, 0.14)  # initial opening, m (of 0.15 travel)
CABINET_X = (0.08, 0.28)
CABINET_Y = (0.62, 0.68)


@register_scene("drawer_closing")
class DrawerClosing(Scene):
    drawer = Drawer()
    objects = (drawer,)
    default_target = "drawer"

    def sample_poses(self, rng: np.random.Generator) -> dict[str, Pose]:
        x, y = rng.uniform(*CABINET_X), rng.uniform(*CABINET_Y)
        return {"drawer": (np.array([x, y, TABLE_Z]), yaw_quat(0.0))}

    def initial_joints(self, rng: np.random.Generator) -> dict[str, float]:
        return {self.drawer.joint: float(rng.uniform(*OPEN_RANGE))}

    def check(self, gt: GroundTruth) -> SuccessCheck:
        q = gt.joint_pos(self.drawer.joint)
        frac = q / self.drawer.travel
        touching = gt.touching("drawer")
        details = {"opening": float(q), "open_fraction": float(frac), "gripper_touching": bool(touching)}
        if frac > CLOSED_FRACTION:
            return SuccessCheck(
                False, f"drawer is {q * 100:.1f} cm ({frac:.0%}) open, needs <= 5 % of its travel", details
            )
        if touching:
            return SuccessCheck(False, "drawer is closed but the gripper still touches it", details)
        return SuccessCheck(True, f"drawer closed ({q * 1000:.1f} mm open) and the gripper is clear", details)
