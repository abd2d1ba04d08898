"""block_picking: lift the target block (default red) off the table among two distractors."""

from __future__ import annotations

import numpy as np

from sim.robot_model import TABLE_Z, ObjectSpec
from sim.scenes.base import GroundTruth, Pose, Scene, SuccessCheck, sample_separated_xy, yaw_quat
from sim.scenes.registry import register_scene

# robosuite's Lift task counts a cube as lifted once it is 4 cm above the table
# (robosuite/environments/manipulation/lift.py, `cube_height > table_height + 0.04`).
LIFT_THRESHOLD = 0.04

# Block area: in front of the arm, inside comfortable top-down reach, visible to the overhead
# camera with the arm at home.
X_RANGE = (0.0, 0.35)
Y_RANGE = (0.32, 0.60)
MIN_SEPARATION = 0.08

# The three blocks of the block tasks (block_stacking lists them in another order).
RED = ObjectSpec("red_block", "red", (0.85, 0.1, 0.1, 1.0))
GREEN = ObjectSpec("green_block", "green", (0.1, 0.75, 0.15, 1.0))
BLUE = ObjectSpec("blue_block", "blue", (0.1, 0.25, 0.9, 1.0))


def sample_blocks(rng: np.random.Generator, blocks: tuple[ObjectSpec, ...]) -> dict[str, Pose]:
    """The blocks on the table in the block area, apart from each other, each at a random yaw."""
    xys = sample_separated_xy(rng, len(blocks), X_RANGE, Y_RANGE, MIN_SEPARATION)
    poses: dict[str, Pose] = {}
    for obj, xy in zip(blocks, xys, strict=True):
        # A cube's yaw is only meaningful modulo 90°.
        yaw = float(rng.uniform(0.0, np.pi / 2))
        poses[obj.name] = (np.array([xy[0], xy[1], TABLE_Z + obj.half_size[2]]), yaw_quat(yaw))
    return poses


@register_scene("block_picking")
class BlockPicking(Scene):
    objects = (RED, GREEN, BLUE)
    default_target = "red_block"

    def sample_poses(self, rng: np.random.Generator) -> dict[str, Pose]:
        return sample_blocks(rng, self.objects)

    def check(self, gt: GroundTruth) -> SuccessCheck:
        target = self.target or self.default_target
        assert target is not None
        lift = gt.object_bottom_z(target) - TABLE_Z
        held = gt.is_held(target)
        details = {"target": target, "bottom_above_table": float(lift), "held": bool(held)}
        if lift < LIFT_THRESHOLD:
            return SuccessCheck(
                False,
                f"{target} bottom is {lift * 100:.1f} cm above the table, needs >= {LIFT_THRESHOLD * 100:.0f} cm",
                details,
            )
        if not held:
            return SuccessCheck(False, f"{target} is raised but not held by the gripper", details)
        return SuccessCheck(True, f"{target} lifted {lift * 100:.1f} cm and held", details)
