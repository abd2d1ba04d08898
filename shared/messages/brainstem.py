"""What a brainstem (robot) speaks: its state, the perceived scene, its skills as preemptible actions, e-stop."""

from __future__ import annotations

from typing import Any, Literal

from pydantic import Field

from shared.messages.base import Message, Quat, Scalar, Vec3


class ObjectPose(Message):
    SCHEMA = "fb.ObjectPose"
    name: str
    pos: Vec3
    quat: Quat


class PerceivedObject(Message):
    """An object as perception sees it in the camera frames (not ground truth)."""

    SCHEMA = "fb.PerceivedObject"
    name: str
    position: Vec3
    pixels: int
    yaw: float | None = Field(default=None, description="rotation about z in radians, where perception gives it")


class RobotState(Message):
    SCHEMA = "fb.RobotState"
    robot: str
    sim_time: float
    joints: list[float]
    gripper: float = Field(description="finger opening in metres")
    tcp: Vec3
    holding: str | None = None
    skill: str | None = None
    objects: list[ObjectPose] = Field(default_factory=list, description="ground truth, not perception")


class SceneMetadata(Message):
    """Low-dimensional scene metadata s_t from perception over the camera frames."""

    SCHEMA = "fb.SceneMetadata"
    robot: str
    sim_time: float
    scene: str | None
    objects: list[PerceivedObject]
    depth_noise: float | None = Field(
        default=None, description="frame quality: RMS residual (m) of the bare table's points from its plane"
    )


class ParamSpec(Message):
    """One parameter of a skill (or of an anomaly type a simulator injects): its name, type, default, range."""

    SCHEMA = "fb.ParamSpec"
    name: str
    type: Literal["object", "str", "float", "int", "bool"]
    required: bool = True
    default: Scalar = None
    description: str = ""
    minimum: float | None = Field(default=None, description="smallest value a number may take (none: no bound)")
    maximum: float | None = Field(default=None, description="largest value a number may take (none: no bound)")


class SkillSpec(Message):
    """A skill the brainstem offers: what the planner's prompt and the program parser know of it."""

    SCHEMA = "fb.SkillSpec"
    name: str
    description: str
    params: list[ParamSpec] = Field(default_factory=list)


class RobotInfo(Message):
    SCHEMA = "fb.RobotInfo"
    robot: str
    scenes: list[str]
    skills: list[SkillSpec]
    scene: str | None = None
    seed: int | None = None
    objects: list[str] = Field(default_factory=list)
    anomalies: list[str] = Field(default_factory=list, description="anomaly types this robot can inject")


class SkillGoal(Message):
    """Start a preemptible skill (an action goal)."""

    SCHEMA = "fb.SkillGoal"
    goal_id: str
    skill: str
    params: dict[str, Scalar] = Field(default_factory=dict)
    task_id: str | None = None


class SkillCancel(Message):
    SCHEMA = "fb.SkillCancel"
    goal_id: str
    reason: str = ""


class SkillFeedback(Message):
    SCHEMA = "fb.SkillFeedback"
    goal_id: str
    skill: str
    sim_time: float
    elapsed_s: float


SkillStatus = Literal["succeeded", "failed", "cancelled", "refused"]


class SkillResult(Message):
    SCHEMA = "fb.SkillResult"
    goal_id: str
    skill: str
    status: SkillStatus
    reason: str = ""
    data: dict[str, Any] = Field(default_factory=dict)
    sim_duration: float = 0.0
    wall_duration: float = 0.0
    sim_time: float = Field(default=0.0, description="the robot's simulated clock when the skill ended")


class EStop(Message):
    """Engage (or release) the robot's emergency stop: every motion halts at once."""

    SCHEMA = "fb.EStop"
    engaged: bool = True
    reason: str = ""


class ObserveRequest(Message):
    SCHEMA = "fb.ObserveRequest"
    image: bool = True


class Observation(Message):
    """What the cortex sees before it plans: the camera image and the perceived objects."""

    SCHEMA = "fb.Observation"
    robot: str
    sim_time: float
    scene: str | None
    objects: list[PerceivedObject]
    image_jpeg_b64: str | None = None
    width: int = 0
    height: int = 0
