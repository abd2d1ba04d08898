"""toy_storing: put the toy into the open storage box."""

from __future__ import annotations

import numpy as np

from sim.fixtures import Container
from sim.robot_model import TABLE_Z, ObjectSpec
from sim.scenes.base import REST_SPEED, GroundTruth, Pose, Scene, SuccessCheck, in_container, yaw_quat
from sim.scenes.registry import register_scene

# A toy house: a 5 cm base block with a 3 cm cabin on top (bounding box 5 x 5 x 5 cm).
TOY = ObjectSpec(
    "toy",
    "yellow",
    (0.95, 0.8, 0.1, 1.0),
    half_size=(0.025, 0.025, 0.025),
    mass=0.06,
    shape="composite",
    kind="toy",
    parts=(("box", (0.025, 0.025, 0.015), (0, 0, -0.01)), ("box", (0.015, 0.015, 0.01), (0, 0, 0.015))),
)
STORAGE_BOX = Container(
    "storage_box", "blue", (0.25, 0.4, 0.8, 1.0), inner_half=(0.07, 0.07), height=0.07, kind="storage_box"
)


def _pose(x: float, y: float, z: float, yaw: float = 0.0) -> Pose:
    return np.array([x, y, TABLE_Z + z]), yaw_quat(yaw)


@register_scene("toy_storing")
class ToyStoring(Scene):
    objects = (TOY, STORAGE_BOX)
    default_target = "toy"

    def sample_poses(self, rng: np.random.Generator) -> dict[str, Pose]:
        # Separate bands keep them apart: box at the back, toy in front (toy ≤ 3.5 cm radius).
        box = _pose(rng.uniform(0.0, 0.3), rng.uniform(0.56, 0.66), 0.0)
        toy = _pose(rng.uniform(0.0, 0.3), rng.uniform(0.30, 0.44), TOY.half_size[2], rng.uniform(0, np.pi / 2))
        return {"storage_box": box, "toy": toy}

    def goal_of(self, obj: str) -> str | None:
        return STORAGE_BOX.name if obj == TOY.name else None

    def check(self, gt: GroundTruth) -> SuccessCheck:
        return stored(gt, ("toy",), STORAGE_BOX)


def stored(gt: GroundTruth, items: tuple[str, ...], box: Container) -> SuccessCheck:
    """Every item inside the container, released and at rest (RoboCasa PnP: in receptacle, gripper far)."""
    details: dict = {}
    for it in items:
        inside, why = in_container(gt, it, box)
        details[f"{it}_inside"] = inside
        if not inside:
            return SuccessCheck(False, why, details)
        if gt.is_held(it) or gt.touching(it):
            return SuccessCheck(False, f"{it} is in {box.name} but the gripper still touches it", details)
        if gt.object_speed(it) > REST_SPEED:
            return SuccessCheck(False, f"{it} is in {box.name} but still moving", details)
    names = ", ".join(items)
    return SuccessCheck(True, f"{names} in {box.name} and at rest", details)
