"""pen_reorienting: pick up the pen lying on the table and stand it upright in the pen holder."""

from __future__ import annotations

import math

import numpy as np

from sim.fixtures import Container
from sim.robot_model import TABLE_Z, ObjectSpec
from sim.scenes.base import REST_SPEED, GroundTruth, Pose, Scene, SuccessCheck, yaw_quat
from sim.scenes.registry import register_scene

# A marker-sized pen, 14 cm long with a 2.2 cm square section, its long axis along body x so that it
# lies flat at any yaw. Square, not round: a lying cylinder rolls away at the first touch and gives
# perception no flat top face to measure. 2.2 cm thick because grasp closes 5 mm above an object's
# centre with the fingertips 1.5 cm below the tcp: on anything under 2 cm thick the pads rub the
# table, and with a 1.4 cm pen they stalled there in 3 of 6 tries.
PEN = ObjectSpec("pen", "blue", (0.1, 0.25, 0.85, 1.0), half_size=(0.07, 0.011, 0.011), mass=0.02, kind="pen")
# A square cup, 4 cm inside and 5.5 cm tall: the pen's lower end reaches its floor while the fingers,
# holding the pen at its middle, stay 9 mm above the rim.
HOLDER = Container(
    "pen_holder",
    "white",
    (0.9, 0.9, 0.88, 1.0),
    inner_half=(0.02, 0.02),
    height=0.055,
    wall=0.006,
    floor=0.006,
    kind="pen_holder",
)
# Upright as in ManiSkill's LiftPegUpright-v1 (the peg's long axis against the vertical; 0.08 rad
# there, for a peg standing free on the table), but a pen in a cup leans on the rim. Standing on this
# cup's floor it can lean up to 31.5 deg (foot in one corner, side on the opposite corner of the rim:
# w = t cos(a) + h tan(a) along the diagonal, w 5.7 cm, t 3.1 cm, h 4.9 cm); of 129 simulated drops
# that came to rest on the floor the steepest leaned 31.9 deg. Any of those counts; a pen wedged across
# the top of the cup with only its end dipped in (those rested at up to 64 deg) does not. Its lower
# end must be inside the cup, below the rim (RoboCasa's check_obj_in_receptacle, applied to the end
# that stands in it), the pen released and at rest (RoboCasa: gripper far from the object).
UPRIGHT_TOL = math.radians(32.0)
X_RANGE, Y_RANGE = (0.0, 0.28), (0.56, 0.64)  # holder
PEN_X, PEN_Y = (0.02, 0.28), (0.30, 0.42)  # pen centre: 2 cm or more clear of the holder


def lower_end(gt: GroundTruth, name: str, half_len: float) -> tuple[np.ndarray, float]:
    """Centre of a long object's lower end face (long axis = body x) and the axis' angle from vertical."""
    axis = gt.object_xmat(name)[:, 0]
    tilt = math.acos(min(1.0, abs(float(axis[2]))))
    return gt.object_pos(name) - half_len * axis * (1.0 if axis[2] >= 0 else -1.0), tilt


def upright_in(gt: GroundTruth, obj: str, half_len: float, holder: Container) -> SuccessCheck:
    """The object's long axis near vertical, its lower end inside the holder below the rim, released, at rest."""
    end, tilt = lower_end(gt, obj, half_len)
    c = gt.object_pos(holder.name)
    local = gt.object_xmat(holder.name).T @ (end - c)
    details = {"tilt_deg": math.degrees(tilt), "end_offset": [float(v) for v in local]}
    hx, hy = holder.inner_half
    if abs(local[0]) > hx or abs(local[1]) > hy:
        return SuccessCheck(
            False,
            f"the lower end of {obj} is not inside {holder.name} "
            f"(offset {local[0] * 100:.1f}, {local[1] * 100:.1f} cm from its centre)",
            details,
        )
    if local[2] > holder.height:
        return SuccessCheck(
            False, f"the lower end of {obj} is above the rim of {holder.name} ({local[2] * 100:.1f} cm up)", details
        )
    if tilt > UPRIGHT_TOL:
        return SuccessCheck(
            False,
            f"{obj} stands in {holder.name} but leans {math.degrees(tilt):.0f} deg from vertical "
            f"(max {math.degrees(UPRIGHT_TOL):.0f})",
            details,
        )
    if gt.is_held(obj) or gt.touching(obj):
        return SuccessCheck(False, f"{obj} is upright in {holder.name} but the gripper still touches it", details)
    if gt.object_speed(obj) > REST_SPEED:
        return SuccessCheck(False, f"{obj} is upright in {holder.name} but still moving", details)
    return SuccessCheck(
        True, f"{obj} stands in {holder.name}, {math.degrees(tilt):.0f} deg from vertical, at rest", details
    )


@register_scene("pen_reorienting")
class PenReorienting(Scene):
    objects = (PEN, HOLDER)
    default_target = "pen"

    def sample_poses(self, rng: np.random.Generator) -> dict[str, Pose]:
        holder = np.array([rng.uniform(*X_RANGE), rng.uniform(*Y_RANGE), TABLE_Z])
        pen = np.array([rng.uniform(*PEN_X), rng.uniform(*PEN_Y), TABLE_Z + PEN.half_size[2]])
        return {
            HOLDER.name: (holder, yaw_quat(float(rng.uniform(0, np.pi / 2)))),
            PEN.name: (pen, yaw_quat(float(rng.uniform(0, np.pi)))),
        }

    def goal_of(self, obj: str) -> str | None:
        return HOLDER.name if obj == PEN.name else None

    def check(self, gt: GroundTruth) -> SuccessCheck:
        return upright_in(gt, PEN.name, float(gt.object_half(PEN.name)[0]), HOLDER)
