"""Every payload on the FrankenBot bus: frozen pydantic models, JSON-encoded, each with a schema name and version."""

from __future__ import annotations

import math
import time
from typing import Any, ClassVar, Literal

from pydantic import BaseModel, ConfigDict, Field, StrictInt, field_validator, model_validator

from shared.het import HetProgram

Vec3 = tuple[float, float, float]
Quat = tuple[float, float, float, float]
Scalar = str | int | float | bool | None

TaskStatus = Literal["queued", "planning", "running", "succeeded", "failed", "cancelled"]
TERMINAL_STATUSES: frozenset[str] = frozenset({"succeeded", "failed", "cancelled"})

_REGISTRY: dict[str, type[Message]] = {}


class Message(BaseModel):
    """Base of every bus payload. Subclasses set SCHEMA (a unique name) and VERSION."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    SCHEMA: ClassVar[str] = ""
    VERSION: ClassVar[int] = 1

    @classmethod
    def __pydantic_init_subclass__(cls, **kwargs: Any) -> None:
        super().__pydantic_init_subclass__(**kwargs)
        if not cls.SCHEMA:
            raise TypeError(f"{cls.__name__} must set SCHEMA")
        if cls.SCHEMA in _REGISTRY and _REGISTRY[cls.SCHEMA] is not cls:
            raise TypeError(f"schema name {cls.SCHEMA!r} is used twice")
        _REGISTRY[cls.SCHEMA] = cls

    @classmethod
    def schema_id(cls) -> str:
        """Schema name with version, as carried in every sample's attachment."""
        return f"{cls.SCHEMA}/{cls.VERSION}"

    @classmethod
    def json_schema(cls) -> dict[str, Any]:
        """The JSON Schema the recorder registers in MCAP; its title is the schema name."""
        schema = cls.model_json_schema()
        schema["title"] = cls.SCHEMA
        schema["$comment"] = f"FrankenBot {cls.schema_id()}"
        return schema

    def to_bytes(self) -> bytes:
        return self.model_dump_json().encode()


def message_types() -> dict[str, type[Message]]:
    """Every registered message model by schema name."""
    return dict(_REGISTRY)


def message_type(schema_id: str) -> type[Message] | None:
    """The model for a 'name/version' schema id, or None when it is unknown."""
    name, _, version = schema_id.partition("/")
    cls = _REGISTRY.get(name)
    if cls is None or (version and version != str(cls.VERSION)):
        return None
    return cls


# ---------------------------------------------------------------- services
class Heartbeat(Message):
    SCHEMA = "fb.Heartbeat"
    service: str
    instance: str
    pid: int
    started_at: float
    uptime_s: float
    counters: dict[str, int] = Field(default_factory=dict)


class LogEntry(Message):
    """A problem a service saw in what it received; never a traceback."""

    SCHEMA = "fb.LogEntry"
    service: str
    instance: str
    level: Literal["info", "warning", "error"]
    message: str
    key: str | None = None
    time: float = Field(default_factory=time.time)


class ErrorReply(Message):
    """The reply to a query that could not be served."""

    SCHEMA = "fb.ErrorReply"
    code: str
    message: str


class QueryLog(Message):
    """A request/reply pair served by a queryable, published so recordings hold it."""

    SCHEMA = "fb.QueryLog"
    key: str
    request_schema: str
    request: dict[str, Any]
    reply_schema: str
    reply: dict[str, Any]
    latency_s: float


# ---------------------------------------------------------------- brainstem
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


class FoxgloveTime(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid")
    sec: int
    nsec: int

    @classmethod
    def from_seconds(cls, t: float) -> FoxgloveTime:
        # floor, and carry a rounded-up nanosecond part: 1.9999999999 is (2, 0), not (1, 0); -0.5 is (-1, 5e8).
        sec = math.floor(t)
        nsec = round((t - sec) * 1e9)
        if nsec >= 1_000_000_000:
            sec, nsec = sec + 1, nsec - 1_000_000_000
        return cls(sec=sec, nsec=nsec)


class CompressedImage(Message):
    """Camera RGB frame; Foxglove's well-known schema so recordings show images natively."""

    SCHEMA = "foxglove.CompressedImage"
    timestamp: FoxgloveTime
    frame_id: str
    data: str = Field(description="base64 JPEG")
    format: str = "jpeg"


class RawImage(Message):
    """Camera depth frame (16UC1, millimetres); Foxglove's well-known schema."""

    SCHEMA = "foxglove.RawImage"
    timestamp: FoxgloveTime
    frame_id: str
    width: int
    height: int
    encoding: str = "16UC1"
    step: int
    data: str = Field(description="base64 of little-endian uint16 depth in millimetres")


class SkillParam(Message):
    SCHEMA = "fb.SkillParam"
    name: str
    type: Literal["object", "str", "float", "int", "bool"]
    required: bool = True
    default: Scalar = None
    description: str = ""


class SkillSpec(Message):
    """A skill the brainstem offers: what the planner's prompt and the program parser know of it."""

    SCHEMA = "fb.SkillSpec"
    name: str
    description: str
    params: list[SkillParam] = Field(default_factory=list)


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


class SceneSpec(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid")
    name: str = Field(min_length=1, max_length=64, description="a registered scene, e.g. block_picking")
    seed: StrictInt = Field(default=0, ge=0, le=2**31 - 1, description="randomizes initial poses; a trial is a seed")
    target: str | None = Field(default=None, max_length=64, description="the object the success predicate is about")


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


class InjectSpec(BaseModel):
    """An anomaly to inject in the simulator: after a skill's first completion, or at a simulated time."""

    model_config = ConfigDict(frozen=True, extra="forbid")
    type: str = Field(min_length=1, max_length=64, description="one of the robot's anomaly types")
    after: str | None = Field(default=None, max_length=64, description="fire right after this skill first completes")
    at_s: float | None = Field(default=None, ge=0.0, le=3600.0, allow_inf_nan=False, description="simulated seconds")
    params: dict[str, Scalar] = Field(default_factory=dict, description="magnitudes, object, ... (type-specific)")

    @model_validator(mode="after")
    def _one_trigger(self) -> InjectSpec:
        if (self.after is None) == (self.at_s is None):
            raise ValueError("give exactly one of 'after' (a skill name) or 'at_s' (simulated seconds)")
        return self


class ResetRequest(Message):
    SCHEMA = "fb.ResetRequest"
    scene: SceneSpec
    inject: list[InjectSpec] = Field(default_factory=list, max_length=16)
    task_id: str | None = None
    instruction: str | None = Field(
        default=None, max_length=4096, description="picks the success target when scene.target is not given"
    )


class InjectRequest(Message):
    """Inject an anomaly now (the bus route, beside scheduling them with the task)."""

    SCHEMA = "fb.InjectRequest"
    type: str
    params: dict[str, Scalar] = Field(default_factory=dict)
    task_id: str | None = None


class AnomalyLabel(Message):
    """Ground truth of an injected anomaly: what, which class, when (simulated time)."""

    SCHEMA = "fb.AnomalyLabel"
    robot: str
    task_id: str | None = None
    type: str
    cls: Literal["predictable", "recoverable", "complex"]
    sim_time: float
    object: str | None = None
    details: dict[str, Any] = Field(default_factory=dict)
    wall_time: float = Field(default_factory=time.time)


class EStop(Message):
    """Engage (or release) the robot's emergency stop: every motion halts at once."""

    SCHEMA = "fb.EStop"
    engaged: bool = True
    reason: str = ""


class ResetReply(Message):
    SCHEMA = "fb.ResetReply"
    robot: str
    scene: str
    seed: int
    objects: list[str]
    time_limit_s: float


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


# ---------------------------------------------------------------- tasks
class TaskRequest(Message):
    SCHEMA = "fb.TaskRequest"
    task_id: str
    instruction: str
    robot: str
    scene: SceneSpec | None = None
    inject: list[InjectSpec] = Field(default_factory=list, max_length=16)
    submitted_at: float = Field(default_factory=time.time)


class TaskEvent(Message):
    """One thing that happened to a task: a status change, a node of the tree, a note."""

    SCHEMA = "fb.TaskEvent"
    task_id: str
    kind: Literal["status", "program", "node", "info", "error"]
    status: TaskStatus | None = None
    message: str = ""
    data: dict[str, Any] = Field(default_factory=dict)
    time: float = Field(default_factory=time.time)


class PlanRequest(Message):
    SCHEMA = "fb.PlanRequest"
    task_id: str
    robot: str
    instruction: str
    scene: str | None = None
    skills: list[SkillSpec] = Field(default_factory=list)
    objects: list[str] = Field(default_factory=list)
    attempt: int = Field(default=1, ge=1, description="1: the task's plan; 2 and up: a replan (MAH tier 3)")
    previous_program: str = Field(default="", description="the program that ran into the anomaly (replans)")
    anomaly: str = Field(default="", description="what the local tiers could not handle (replans)")
    history: list[str] = Field(default_factory=list, description="the nodes executed so far, in order (replans)")
    calls_before: int = Field(default=0, ge=0, description="VLM calls this task has made already")


class ProgramMessage(Message):
    """The cortex's answer: a validated program, or why there is none."""

    SCHEMA = "fb.Program"
    task_id: str
    ok: bool
    attempt: int = Field(default=1, ge=1, description="answers the PlanRequest with this attempt")
    text: str = ""
    program: HetProgram | None = None
    error: str = ""
    vlm_calls: int = 0
    generation_s: float = 0.0


class TaskResult(Message):
    SCHEMA = "fb.TaskResult"
    task_id: str
    robot: str
    instruction: str
    status: Literal["succeeded", "failed", "cancelled"]
    reason: str = ""
    program: str = ""
    vlm_calls: int = 0
    success: dict[str, Any] = Field(default_factory=dict)
    timings: dict[str, float] = Field(default_factory=dict)
    anomalies: list[dict[str, Any]] = Field(default_factory=list)
    injected: list[dict[str, Any]] = Field(default_factory=list, description="ground-truth labels of injections")
    finished_at: float = Field(default_factory=time.time)


# ---------------------------------------------------------------- cortex
class VLMRequest(Message):
    SCHEMA = "fb.VLMRequest"
    task_id: str
    call_index: int
    backend: str
    model: str
    messages: list[dict[str, Any]]


class VLMResponse(Message):
    SCHEMA = "fb.VLMResponse"
    task_id: str
    call_index: int
    backend: str
    model: str
    ok: bool
    text: str = ""
    error: str = ""
    latency_s: float = 0.0
    usage: dict[str, int] = Field(default_factory=dict)
    attempts: int = Field(default=1, description="HTTP attempts behind this call, retries included")
    response_format: str = Field(default="text", description="json_schema, json_object or text: how it answered")


# ---------------------------------------------------------------- hippocampus, anomaly expert
class ContextRequest(Message):
    SCHEMA = "fb.ContextRequest"
    instruction: str
    robot: str | None = None
    limit: int = Field(default=5, ge=0, le=50)


class MemoryEntry(Message):
    SCHEMA = "fb.MemoryEntry"
    task_id: str
    instruction: str
    program: str
    status: str
    reason: str = ""
    anomalies: list[dict[str, Any]] = Field(default_factory=list)
    finished_at: float


class MemoryContext(Message):
    SCHEMA = "fb.MemoryContext"
    entries: list[MemoryEntry]
    total_tasks: int


class DiagnoseRequest(Message):
    SCHEMA = "fb.DiagnoseRequest"
    task_id: str
    skill: str
    params: dict[str, Scalar] = Field(default_factory=dict)
    reason: str
    held: str | None = Field(default=None, description="the object the gripper should be holding, if any")


class Diagnosis(Message):
    SCHEMA = "fb.Diagnosis"
    action: Literal["retry", "reorganize", "escalate"]
    reason: str
    steps: list[dict[str, Any]] = Field(default_factory=list)

    @field_validator("reason")
    @classmethod
    def _reason_not_empty(cls, v: str) -> str:
        if not v.strip():
            raise ValueError("a diagnosis must say why")
        return v
