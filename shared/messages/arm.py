"""What a UR e-Series controller with a Robotiq 2F-85 offers the brain: motion primitives as goals with a
result and cancel, in the shape of ur_rtde's RTDEControlInterface (docs/brainstem.md maps each to its call).

A goal carries one primitive. The controller runs one at a time; it answers every goal with one ArmResult
(arrived, stopped by its stop condition, failed with the reason its signals showed, cancelled or refused) that
carries the robot's state as the goal ended, so that whoever composes primitives plans the next from what the
robot measured. Nothing here names an object: the controller knows joints, the tool and forces.
"""

from __future__ import annotations

from typing import Annotated, Literal

from pydantic import BaseModel, ConfigDict, Field

from shared.messages.base import Message, Vec3
from shared.messages.brainstem import RobotState

Joints = tuple[float, float, float, float, float, float]
Vec6 = tuple[float, float, float, float, float, float]


class _Primitive(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid")


class MoveJ(_Primitive):
    """Joint-space move to q (rad) on a speed-limited trajectory (ur_rtde moveJ). Arrives once the tool is
    within 5 mm of where q puts it and every joint is still."""

    kind: Literal["moveJ"] = "moveJ"
    q: Joints
    speed: float = Field(default=1.0, gt=0.0, le=1.0, description="share of each joint's speed limit")


class MoveL(_Primitive):
    """Straight tool line to a pose (ur_rtde moveL): the tool position (m, base frame) and its orientation
    (rotation vector, rad, as RTDE's TCP pose), turning about one fixed axis along the way, on one min-jerk
    timing. With stop_force it is a move until contact (ur_rtde moveUntilContact): it stops, and the arm holds
    where it is, as soon as the wrist's force passes stop_force, or ends at the pose, whichever comes first."""

    kind: Literal["moveL"] = "moveL"
    position: Vec3
    rotvec: Vec3
    speed: float = Field(default=0.2, gt=0.0, le=1.0, description="peak tool speed (m/s)")
    duration: float | None = Field(
        default=None, gt=0.0, le=30.0, description="the move's time (s), instead of the one speed gives"
    )
    tolerance: float = Field(
        default=0.005, gt=0.0, le=0.05, description="arrived: the tool this close (m) to the pose, and still"
    )
    stop_force: float | None = Field(default=None, gt=0.0, le=150.0, description="stop at this wrist force (N)")


class SpeedL(_Primitive):
    """Tool velocity for a while (ur_rtde speedL): linear (m/s) and angular (rad/s) in the base frame, for
    tracking a target the brain sees move. Stops at stop_force like MoveL."""

    kind: Literal["speedL"] = "speedL"
    velocity: Vec6
    seconds: float = Field(gt=0.0, le=10.0)
    stop_force: float | None = Field(default=None, gt=0.0, le=150.0)


class ForceMode(_Primitive):
    """Press along a base-frame axis with a force (ur_rtde forceMode with one compliant axis): the tool moves
    along `axis` until the wrist reads `force` (N), keeps that force for `seconds`, at most `max_speed` (m/s)
    and `max_travel` (m) from where it started; pressing, inserting, wiping."""

    kind: Literal["forceMode"] = "forceMode"
    axis: Vec3 = (0.0, 0.0, -1.0)
    force: float = Field(gt=0.0, le=60.0)
    seconds: float = Field(gt=0.0, le=10.0)
    max_speed: float = Field(default=0.02, gt=0.0, le=0.1)
    max_travel: float = Field(default=0.05, gt=0.0, le=0.2)


class Hold(_Primitive):
    """Hold the last commanded pose for a while (the controller's servo loop keeps it); the result reports the
    largest wrist force read meanwhile."""

    kind: Literal["hold"] = "hold"
    seconds: float = Field(ge=0.0, le=10.0)


class Stop(_Primitive):
    """Brake and hold where the arm is now (ur_rtde stopJ / stopL)."""

    kind: Literal["stop"] = "stop"


class Gripper(_Primitive):
    """A Robotiq 2F-85 goal (registers rPR, rSP, rFR): the finger opening (m), speed and force as shares of the
    gripper's range. Ends when the fingers stop: at the position, or stopped by contact (gOBJ)."""

    kind: Literal["gripper"] = "gripper"
    opening: float = Field(ge=0.0, le=0.09, description="commanded finger opening (m); this model's stroke is 90 mm")
    speed: float = Field(default=1.0, gt=0.0, le=1.0)
    force: float = Field(default=1.0, gt=0.0, le=1.0)
    max_seconds: float = Field(default=1.0, gt=0.0, le=5.0, description="fail if the fingers are still moving")


class GripperActivate(_Primitive):
    """Activate the gripper (rACT): it must be active before it takes a goal."""

    kind: Literal["gripper_activate"] = "gripper_activate"


Primitive = Annotated[
    MoveJ | MoveL | SpeedL | ForceMode | Hold | Stop | Gripper | GripperActivate, Field(discriminator="kind")
]
PRIMITIVE_KINDS = ("moveJ", "moveL", "speedL", "forceMode", "hold", "stop", "gripper", "gripper_activate")

ArmStatus = Literal["arrived", "stopped", "failed", "cancelled", "refused"]


class ArmGoal(Message):
    """One primitive for the controller to run (fb/robot/<r>/arm/goal); a goal while another runs is refused."""

    SCHEMA = "fb.ArmGoal"
    goal_id: str = Field(min_length=1, max_length=120)
    primitive: Primitive
    task_id: str | None = None
    watch: bool = Field(
        default=True,
        description="the brain watches the scene while it runs: perception at its full rate (else at the rest rate, "
        "and the scene it left just ahead of its result)",
    )


class ArmCancel(Message):
    """Stop the running goal now (the arm brakes and holds; the gripper stops where it is)."""

    SCHEMA = "fb.ArmCancel"
    goal_id: str
    reason: str = ""


class ArmResult(Message):
    """How a goal ended, with the robot's state then. `peak_force`: the largest wrist force (N) read while it ran."""

    SCHEMA = "fb.ArmResult"
    VERSION = 2
    robot: str
    goal_id: str
    kind: str
    status: ArmStatus
    reason: str = ""
    peak_force: float = 0.0
    sim_duration: float = 0.0
    state: RobotState | None = None
    sync: int | None = Field(
        default=None, description="a lock-step point for the executor to acknowledge (None: the wall clock)"
    )
