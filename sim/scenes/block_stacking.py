"""block_stacking: put the named block (default red) on another (default blue), released and steady."""

from __future__ import annotations

import numpy as np

from sim.scenes.base import GroundTruth, Pose, Scene, SuccessCheck
from sim.scenes.block_picking import BLUE, GREEN, RED, sample_blocks
from sim.scenes.registry import register_scene

# robosuite Stack: cubeA lifted, touching cubeB and not grasped (robosuite/environments/
# manipulation/stack.py, _check_success). We read "touching" as resting on top: bottom within
# 5 mm of the base's top; plus the brief's centring, x-y within 2 cm, held steady for 1 s.
CENTRE_TOL = 0.02
REST_TOL = 0.005


@register_scene("block_stacking")
class BlockStacking(Scene):
    objects = (RED, BLUE, GREEN)
    time_limit = 40.0
    hold_duration = 1.0
    default_target = "red_block"
    base = "blue_block"  # what the target goes on

    def __init__(self, target: str | None = None, base: str | None = None) -> None:
        super().__init__(target)
        if base is not None:
            self.base = base
        if self.base == self.target:
            raise ValueError("a block cannot be stacked on itself")

    @classmethod
    def for_task(cls, target: str | None = None, instruction: str | None = None) -> Scene:
        """ "stack the green block on the red block": the first block named goes on the second."""
        named = cls.named_in(instruction) if instruction else []
        top = target or (named[0] if named else None)
        base = next((n for n in named if n != (top or cls.default_target)), None)
        return cls(top, base)

    def goal_of(self, obj: str) -> str | None:
        return self.base if obj == self.target else None

    def info(self, seed: int) -> dict:
        return super().info(seed) | {"base": self.base}

    def sample_poses(self, rng: np.random.Generator) -> dict[str, Pose]:
        return sample_blocks(rng, self.objects)

    def check(self, gt: GroundTruth) -> SuccessCheck:
        top, base = self.target, self.base
        assert top is not None
        off = gt.object_pos(top)[:2] - gt.object_pos(base)[:2]
        base_top = gt.object_pos(base)[2] + gt.object_half(base)[2]
        gap = gt.object_bottom_z(top) - base_top
        held = gt.is_held(top)
        details = {"xy_offset": float(np.linalg.norm(off)), "gap": float(gap), "held": bool(held)}
        if abs(gap) > REST_TOL:
            return SuccessCheck(False, f"{top} is not resting on {base} (gap {gap * 100:.1f} cm)", details)
        if np.linalg.norm(off) > CENTRE_TOL:
            return SuccessCheck(
                False, f"{top} is {np.linalg.norm(off) * 100:.1f} cm off the centre of {base} (max 2 cm)", details
            )
        if held:
            return SuccessCheck(False, f"{top} is on {base} but still held", details)
        return SuccessCheck(True, f"{top} rests on {base}, {np.linalg.norm(off) * 100:.1f} cm off centre", details)
