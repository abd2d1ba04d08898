"""What only a simulator knows, on fb/sim/<robot>/... and nowhere else: the scene set up for a task, anomaly
injection and its labels, the true poses, and the referee's verdict. The brain never reads any of it."""

from __future__ import annotations

import time
from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field, StrictInt, field_validator, model_validator

from shared.messages.base import Message, Quat, Scalar, Vec3

Unit = Annotated[float, Field(ge=0.0, le=1.0, allow_inf_nan=False)]


def _optional(lo: float, hi: float, description: str) -> Any:
    """A perturbation's field: a finite number within [lo, hi], or none (as modelled)."""
    return Field(default=None, ge=lo, le=hi, allow_inf_nan=False, description=description)


class Perturb(BaseModel):
    """How the scene differs from its model, along the axes benchmarks of robustness use (The Colosseum's): every
    field optional, none of them as modelled. Random parts (which way a colour or the calibration is off) are drawn
    from the scene's seed, from a stream of their own: the objects' poses are those of the seed unperturbed. The
    brain is told none of it; what it knows (the known objects' colours, the table's, the camera's calibration) stays
    what it was."""

    model_config = ConfigDict(frozen=True, extra="forbid")
    lighting: float | None = _optional(
        0.2, 2.0, "a factor on every light's intensity, the headlight's included (0.3: a dim room, 1.5: a bright one)"
    )
    light_azimuth_deg: float | None = _optional(
        -180.0,
        180.0,
        "the side light turned about the vertical by this much (0: from the front right, as modelled; the key light "
        "shines straight down)",
    )
    colour_jitter: float | None = _optional(
        0.0,
        0.3,
        "each object's colour moved: each of its RGB channels (0-1, the model's rgba) by a uniform draw within plus "
        "or minus this, clipped to 0-1 (0.1: a different batch of paint)",
    )
    table_rgb: tuple[Unit, Unit, Unit] | None = Field(
        default=None, description="the table's colour (RGB 0-1; modelled: 0.72 0.62 0.5, a light wood)"
    )
    camera_error_cm: float | None = _optional(
        0.0,
        10.0,
        "the calibration the brain is given puts the camera this far (cm, in a direction drawn from the seed) from "
        "its true position",
    )
    camera_error_deg: float | None = _optional(
        0.0,
        10.0,
        "the calibration the brain is given turns the camera this much (degrees, about an axis drawn from the seed) "
        "from its true orientation",
    )
    friction_scale: float | None = _optional(
        0.2,
        2.0,
        "a factor on the objects' and fixtures' sliding friction (the gripper's pads and the table keep theirs)",
    )
    mass_scale: float | None = _optional(0.2, 5.0, "a factor on every object's mass (and inertia)")
    size_scale: float | None = _optional(
        0.5,
        1.5,
        "a factor on each object's size, every dimension, at the same density (0.8: a smaller set of blocks); the "
        "USB plug and the teapot keep theirs (a port and the beads must fit)",
    )
    distractors: StrictInt | None = Field(
        default=None,
        ge=0,
        le=4,
        description="this many objects no task names put on the table among the scene's (0-4; which, and where, "
        "drawn from the seed): a yellow cube and a grey can the workcell's catalogue knows (as the toy and can_1), a "
        "pink cube and an olive cylinder it does not",
    )

    @field_validator("*", mode="before")
    @classmethod
    def _no_booleans(cls, v: Any) -> Any:
        if isinstance(v, bool) or (isinstance(v, list | tuple) and any(isinstance(x, bool) for x in v)):
            raise ValueError("a number, not true or false")
        return v


class SceneSpec(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid")
    name: str = Field(min_length=1, max_length=64, description="a registered scene, e.g. block_picking")
    seed: StrictInt = Field(default=0, ge=0, le=2**31 - 1, description="randomizes initial poses; a trial is a seed")
    target: str | None = Field(default=None, max_length=64, description="the object the success predicate is about")
    perturb: Perturb | None = Field(
        default=None, description="how the scene differs from its model (docs/benchmarks.md, Perturbations)"
    )


ANOMALY_TYPES = (
    "object_displacement",
    "sensor_noise",
    "pose_deviation",
    "expected_collision",
    "temporary_occlusion",
    "gripper_slip",
    "partial_drop",
    "mid_task_obstruction",
    "topology_change",
    "cross_task_conflict",
)


TriggerEvent = Literal["grasped", "released", "lifted", "motion_started", "motion_ended", "region"]


class InjectSpec(BaseModel):
    """An anomaly to inject in the simulator: at a simulated time, or at the n-th time something it sees of the robot
    happens (the gripper closing on an object, letting go of one, the held object raised and the arm at rest, the
    arm starting to move or coming to rest, the tool entering a box). Never on a skill's name: the simulator does
    not know the brain's skills."""

    model_config = ConfigDict(frozen=True, extra="forbid")
    type: str = Field(min_length=1, max_length=64, description="one of the robot's anomaly types")
    at_s: float | None = Field(default=None, ge=0.0, le=3600.0, allow_inf_nan=False, description="simulated seconds")
    on: TriggerEvent | None = Field(default=None, description="fire at this event of the robot (its count-th)")
    count: int | None = Field(default=None, ge=1, le=100, description="with `on`: which occurrence (default 1)")
    delay_s: float | None = Field(
        default=None,
        ge=0.0,
        le=60.0,
        allow_inf_nan=False,
        description="with `on`: this many simulated seconds after the event (default 0: at it)",
    )
    region: dict[Literal["x", "y", "z"], tuple[float, float]] | None = Field(
        default=None, description="with on=region: the box (metres, world frame) the tool enters, any axes"
    )
    after: str | None = Field(default=None, max_length=64, description="no longer a trigger: refused (use `on`)")
    params: dict[str, Scalar] = Field(default_factory=dict, description="magnitudes, object, ... (type-specific)")

    @model_validator(mode="after")
    def _one_trigger(self) -> InjectSpec:
        if self.after is not None:
            raise ValueError(
                "'after' (a skill's name) is no trigger: the simulator sees the robot, not the brain's skills; give "
                "'on' (grasped, released, lifted, motion_started, motion_ended or region) or 'at_s'"
            )
        if (self.on is None) == (self.at_s is None):
            raise ValueError("give exactly one of 'on' (an event of the robot) or 'at_s' (simulated seconds)")
        if (self.on == "region") != (self.region is not None):
            raise ValueError("'region' goes with on='region', and only with it")
        if self.count is not None and self.on is None:
            raise ValueError("'count' goes with an 'on' trigger")
        if self.delay_s is not None and self.on is None:
            raise ValueError("'delay_s' goes with an 'on' trigger (with 'at_s', add it to the time)")
        return self


def injections() -> Any:
    """The `inject` field of a task and of a simulator setup: the anomalies to inject, at most 16."""
    return Field(default_factory=list, max_length=16)


class SetupRequest(Message):
    """The scene and anomalies of a task, loaded when the task begins on the robot (fb/robot/<r>/begin)."""

    SCHEMA = "fb.SetupRequest"
    task_id: str
    scene: SceneSpec
    inject: list[InjectSpec] = injections()
    instruction: str | None = Field(
        default=None, max_length=4096, description="picks the success target when scene.target is not given"
    )


class SetupReply(Message):
    SCHEMA = "fb.SetupReply"
    robot: str
    task_id: str
    scene: str
    seed: int
    objects: list[str]
    time_limit_s: float


# A name, its params, the task: no goal id, no feedback, no result.
class InjectRequest(Message):
    """Inject an anomaly now (the bus route, beside scheduling them with the task)."""

    SCHEMA = "fb.InjectRequest"
    type: str
    params: dict[str, Scalar] = Field(default_factory=dict)
    task_id: str | None = None


class AnomalyLabel(Message):
    """Ground truth of an injected anomaly: what, which class, when (simulated time), and what it concerns."""

    SCHEMA = "fb.AnomalyLabel"
    robot: str
    task_id: str | None = None
    type: str
    cls: Literal["predictable", "recoverable", "complex"]
    sim_time: float
    object: str | None = None
    objects: list[str] = Field(
        default_factory=list, description="every object it concerns (empty: the whole view, as sensor noise)"
    )
    applied: bool = Field(default=True, description="false: the injection found nothing to act on and did nothing")
    trigger: dict[str, Any] = Field(default_factory=dict)
    details: dict[str, Any] = Field(default_factory=dict)
    wall_time: float = Field(default_factory=time.time)


class SimInfo(Message):
    """What the simulator offers, announced periodically."""

    SCHEMA = "fb.SimInfo"
    robot: str
    scenes: list[str]
    scene: str | None = None
    seed: int | None = None
    task_id: str | None = None
    anomalies: list[str] = Field(default_factory=list, description="anomaly types this simulator can inject")
    perturbed: dict[str, Any] = Field(
        default_factory=dict,
        description="what the scene's perturbation drew from its seed (colour shifts, the "
        "calibration's error), as the scene loaded now has it",
    )


class ObjectPose(Message):
    SCHEMA = "fb.ObjectPose"
    name: str
    pos: Vec3
    quat: Quat


class SimTruth(Message):
    """Ground truth: where every object really is, and what the grasp weld holds."""

    SCHEMA = "fb.SimTruth"
    robot: str
    sim_time: float
    task_id: str | None = None
    objects: list[ObjectPose] = Field(default_factory=list)
    held: str | None = Field(default=None, description="the object welded to the gripper, if any")


class Verdict(Message):
    """The referee's judgement of a task: the scene's success predicate (its hold included), after the brain's run."""

    SCHEMA = "fb.Verdict"
    robot: str
    task_id: str
    success: bool
    reason: str = ""
    details: dict[str, Any] = Field(default_factory=dict)
    sim_time: float = 0.0
    wall_time: float = Field(default_factory=time.time)


class TaskRefereed(Message):
    """What the simulator knows of a task lately run on it: the anomalies injected into it and, once judged, the
    referee's verdict. A gateway that was down while they were published asks for them (fb/sim/<robot>/verdicts)."""

    SCHEMA = "fb.TaskRefereed"
    task_id: str
    labels: list[AnomalyLabel] = Field(default_factory=list)
    verdict: Verdict | None = None
