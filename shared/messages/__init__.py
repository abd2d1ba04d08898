"""Every payload on the FrankenBot bus: frozen pydantic models, JSON-encoded, each with a schema name and version.

One module per speaker: `service` (what every service says of itself), `brainstem` (a robot's state, perceived
scene, skills), `sim` (what only a simulator knows: scene loading, injection, ground truth), `task` (a task's
request, events, result), `cortex` (plans, programs, VLM calls), `memory`, `expert`, and `foxglove` (Foxglove's
well-known schemas). Importing this package registers every model (`message_types()`), which is what the
recorder and replay need; code imports the names from here.
"""

from shared.messages.base import Message, Quat, Scalar, Vec3, message_type, message_types
from shared.messages.brainstem import (
    BeginTask,
    EStop,
    GripperStatus,
    Observation,
    ObserveRequest,
    ParamSpec,
    PerceivedObject,
    RobotInfo,
    RobotState,
    SceneMetadata,
    SkillCancel,
    SkillFeedback,
    SkillGoal,
    SkillResult,
    SkillSpec,
    SkillStatus,
    TaskBegun,
    Workspace,
)
from shared.messages.cortex import PlanRequest, ProgramMessage, VLMRequest, VLMResponse
from shared.messages.expert import DiagnoseRequest, Diagnosis
from shared.messages.foxglove import CameraCalibration, CompressedImage, FoxgloveTime, FrameTransform, RawImage
from shared.messages.memory import ContextRequest, MemoryContext, MemoryEntry, ReuseAnswer, ReuseRequest
from shared.messages.service import ErrorReply, Heartbeat, LogEntry, QueryLog
from shared.messages.sim import (
    ANOMALY_TYPES,
    AnomalyLabel,
    InjectRequest,
    InjectSpec,
    ObjectPose,
    SceneSpec,
    SetupReply,
    SetupRequest,
    SimInfo,
    SimTruth,
    Verdict,
)
from shared.messages.task import TERMINAL_STATUSES, Outcome, TaskEvent, TaskRequest, TaskResult, TaskStatus

__all__ = [
    "ANOMALY_TYPES",
    "TERMINAL_STATUSES",
    "AnomalyLabel",
    "BeginTask",
    "CameraCalibration",
    "CompressedImage",
    "ContextRequest",
    "DiagnoseRequest",
    "Diagnosis",
    "EStop",
    "ErrorReply",
    "FoxgloveTime",
    "FrameTransform",
    "GripperStatus",
    "Heartbeat",
    "InjectRequest",
    "InjectSpec",
    "LogEntry",
    "MemoryContext",
    "MemoryEntry",
    "Message",
    "ObjectPose",
    "Observation",
    "ObserveRequest",
    "Outcome",
    "ParamSpec",
    "PerceivedObject",
    "PlanRequest",
    "ProgramMessage",
    "Quat",
    "QueryLog",
    "RawImage",
    "ReuseAnswer",
    "ReuseRequest",
    "RobotInfo",
    "RobotState",
    "Scalar",
    "SceneMetadata",
    "SceneSpec",
    "SetupReply",
    "SetupRequest",
    "SimInfo",
    "SimTruth",
    "SkillCancel",
    "SkillFeedback",
    "SkillGoal",
    "SkillResult",
    "SkillSpec",
    "SkillStatus",
    "TaskBegun",
    "TaskEvent",
    "TaskRequest",
    "TaskResult",
    "TaskStatus",
    "VLMRequest",
    "VLMResponse",
    "Vec3",
    "Verdict",
    "Workspace",
    "message_type",
    "message_types",
]
