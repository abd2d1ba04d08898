"""trash_sorting: cans into the recycling bin, paper into the paper bin."""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from sim.fixtures import Container
from sim.robot_model import TABLE_Z, ObjectSpec
from sim.scenes.base import GroundTruth, Pose, Scene, SuccessCheck, sample_separated_xy, yaw_quat
from sim.scenes.registry import register_scene
from sim.scenes.toy_storing import stored

_CAN = ObjectSpec("can", "", (0, 0, 0, 1), half_size=(0.022, 0.022, 0.035), mass=0.04, shape="cylinder", kind="can")
_PAPER = ObjectSpec("paper", "", (0, 0, 0, 1), half_size=(0.022, 0.022, 0.018), mass=0.02, kind="paper")
CANS = (
    replace(_CAN, name="can_1", colour="silver", rgba=(0.75, 0.75, 0.78, 1.0)),
    replace(_CAN, name="can_2", colour="red", rgba=(0.8, 0.15, 0.15, 1.0)),
)
PAPERS = (
    replace(_PAPER, name="paper_1", colour="white", rgba=(0.95, 0.95, 0.93, 1.0)),
    replace(_PAPER, name="paper_2", colour="white", rgba=(0.92, 0.92, 0.85, 1.0)),
)
RECYCLING = Container("recycling_bin", "blue", (0.15, 0.35, 0.8, 1.0), inner_half=(0.07, 0.07), height=0.07, kind="bin")
PAPER_BIN = replace(RECYCLING, name="paper_bin", colour="green", rgba=(0.2, 0.6, 0.25, 1.0))
# Which bin each kind of item belongs in (also reported in the scene info).
SORTING = {"can": "recycling_bin", "paper": "paper_bin"}


@register_scene("trash_sorting")
class TrashSorting(Scene):
    objects = (*CANS, *PAPERS, RECYCLING, PAPER_BIN)
    time_limit = 80.0

    def info(self, seed: int) -> dict:
        return super().info(seed) | {"sorting": dict(SORTING)}

    def goal_of(self, obj: str) -> str | None:
        kind = next((o.kind for o in (*CANS, *PAPERS) if o.name == obj), None)
        return SORTING.get(kind) if kind else None

    def sample_poses(self, rng: np.random.Generator) -> dict[str, Pose]:
        # Bins at the back, 17 cm or more apart (outer half width 7.8 cm); items in front, 9 cm
        # apart so the open fingers (± 5.3 cm) clear the neighbours.
        poses = {
            "recycling_bin": (np.array([rng.uniform(0.0, 0.05), rng.uniform(0.60, 0.64), TABLE_Z]), yaw_quat(0.0)),
            "paper_bin": (np.array([rng.uniform(0.22, 0.27), rng.uniform(0.60, 0.64), TABLE_Z]), yaw_quat(0.0)),
        }
        items = (*CANS, *PAPERS)
        xys = sample_separated_xy(rng, len(items), (0.0, 0.32), (0.28, 0.45), 0.09)
        for o, xy in zip(items, xys, strict=True):
            poses[o.name] = (
                np.array([xy[0], xy[1], TABLE_Z + o.half_size[2]]),
                yaw_quat(float(rng.uniform(0, np.pi / 2))),
            )
        return poses

    def check(self, gt: GroundTruth) -> SuccessCheck:
        details: dict = {}
        for bin_ in (RECYCLING, PAPER_BIN):
            items = tuple(o.name for o in (*CANS, *PAPERS) if SORTING[o.kind] == bin_.name)
            r = stored(gt, items, bin_)
            details.update(r.details)
            if not r.ok:
                return SuccessCheck(False, r.reason, details)
        return SuccessCheck(True, "every can is in recycling_bin and every paper in paper_bin, at rest", details)
