"""shoes_packing: put both shoes into the shoebox."""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from sim.fixtures import Container
from sim.robot_model import TABLE_Z, ObjectSpec
from sim.scenes.base import GroundTruth, Pose, Scene, SuccessCheck, sample_separated_xy, yaw_quat
from sim.scenes.registry import register_scene
from sim.scenes.toy_storing import stored

_SHOE = ObjectSpec("shoe", "", (0, 0, 0, 1), half_size=(0.06, 0.0225, 0.02), mass=0.08, kind="shoe")
LEFT = replace(_SHOE, name="left_shoe", colour="brown", rgba=(0.55, 0.3, 0.15, 1.0))
RIGHT = replace(_SHOE, name="right_shoe", colour="tan", rgba=(0.75, 0.55, 0.35, 1.0))
# Inside 17 x 15 cm: two 12 x 4.5 cm shoes side by side along its length.
SHOEBOX = Container("shoebox", "white", (0.9, 0.88, 0.82, 1.0), inner_half=(0.085, 0.075), height=0.06, kind="shoebox")


@register_scene("shoes_packing")
class ShoesPacking(Scene):
    objects = (LEFT, RIGHT, SHOEBOX)
    time_limit = 45.0

    def sample_poses(self, rng: np.random.Generator) -> dict[str, Pose]:
        box = rng.uniform(0.0, 0.22), rng.uniform(0.58, 0.65)
        # Shoes in front (≤ 6.4 cm from their centres at any yaw), 13 cm apart so they never touch.
        shoes = sample_separated_xy(rng, 2, (0.0, 0.32), (0.28, 0.42), 0.13)
        poses = {"shoebox": (np.array([box[0], box[1], TABLE_Z]), yaw_quat(0.0))}
        for o, xy in zip((LEFT, RIGHT), shoes, strict=True):
            poses[o.name] = (np.array([xy[0], xy[1], TABLE_Z + o.half_size[2]]), yaw_quat(float(rng.uniform(0, np.pi))))
        return poses

    def goal_of(self, obj: str) -> str | None:
        return SHOEBOX.name if obj in (LEFT.name, RIGHT.name) else None

    def check(self, gt: GroundTruth) -> SuccessCheck:
        return stored(gt, ("left_shoe", "right_shoe"), SHOEBOX)
