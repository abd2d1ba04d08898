"""What a brainstem (robot) speaks: its state, the perceived scene, its info, the e-stop; and the skills' specs and
results, which the brain's executor keeps (the controller's primitives are in arm.py)."""

from __future__ import annotations

from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field

from shared.messages.base import Message, Scalar, Vec3


class PerceivedObject(Message):
    """An object as perception sees it in the camera frames (not ground truth)."""

    SCHEMA = "fb.PerceivedObject"
    name: str
    position: Vec3
    pixels: int
    yaw: float | None = Field(default=None, description="rotation about z in radians, where perception gives it")
    extent: Vec3 | None = Field(
        default=None,
        description="half-sizes (m) of its box along the world axes, as perceived (a container: its depth)",
    )
    top: float | None = Field(default=None, description="height of its top face (m)")
    face: tuple[float, float] | None = Field(
        default=None, description="its top face's length along yaw and across it (m)"
    )
    bbox: tuple[float, float, float, float] | None = Field(
        default=None, description="its top face's x-y bounds (x0, y0, x1, y1)"
    )
    floor: float | None = Field(default=None, description="a container's floor: its lowest visible point inside (m)")


# The gripper's object detection, as a Robotiq 2F-85 reports it (gOBJ): 0 the fingers are moving; 1 they stopped
# by contact while opening; 2 they stopped by contact while closing, short of the commanded position (an object is
# between them); 3 they are at the commanded position (nothing between them when closing).
GripperStatus = Literal["moving", "stopped_opening", "object_detected", "at_position"]


class RobotState(Message):
    """What the arm and the gripper report: joints and their speeds, tool pose, finger opening, the object-detection
    status, and the emergency stop."""

    SCHEMA = "fb.RobotState"
    robot: str
    sim_time: float
    joints: list[float]
    gripper: float = Field(description="finger opening in metres")
    gripper_target: float | None = Field(default=None, description="the commanded finger opening in metres")
    gripper_status: GripperStatus = "at_position"
    tcp: Vec3
    skill: str | None = None
    velocities: list[float] | None = Field(
        default=None, description="joint speeds in rad/s, as the arm's controller reports them (actual_qd)"
    )
    estop: str | None = Field(default=None, description="why the emergency stop is engaged; None when it is not")
    tcp_rotvec: Vec3 | None = Field(
        default=None, description="the tool's orientation as a rotation vector (rad), as RTDE's actual_TCP_pose"
    )
    force: float = Field(default=0.0, description="the magnitude of the force the wrist reads (N), tool weight removed")
    safety: Literal["normal", "protective_stop", "emergency_stop"] = Field(
        default="normal", description="the controller's safety status: a protective stop follows a safety limit"
    )
    seq: int | None = Field(
        default=None,
        description="the controller's sample counter since it started (monotonic, as RTDE's timestamp is: a "
        "simulator's clock starts again at each scene it loads, this does not): a sample older than the task's "
        "beginning (TaskBegun.state) is of before it",
    )


class SceneMetadata(Message):
    """Low-dimensional scene metadata s_t from perception over the camera frames."""

    SCHEMA = "fb.SceneMetadata"
    VERSION = 3
    robot: str
    sim_time: float
    objects: list[PerceivedObject]
    depth_noise: float | None = Field(
        default=None, description="frame quality: RMS residual (m) of the bare table's points from its plane"
    )
    frame: int | None = Field(default=None, description="the camera frame's number (CameraFrames.seq) it is of")
    sync: int | None = Field(
        default=None,
        description="the lock-step point of its frame (CameraFrames.sync), for the monitors to acknowledge once "
        "they have looked (None: the robot runs on the wall clock)",
    )


class CameraFrames(Message):
    """One aligned colour and depth frame of the RGB-D camera, as its driver hands them over (a RealSense's
    frameset, depth aligned to colour): rgb8 and 16-bit depth, row-major, top row first, both base64."""

    SCHEMA = "fb.CameraFrames"
    robot: str
    seq: int = Field(description="the frame's number, counting from the robot's start")
    sim_time: float = Field(description="when it was taken, on the robot's clock")
    width: int
    height: int
    rgb: str = Field(description="base64 of width x height x 3 bytes (rgb8)")
    depth: str = Field(description="base64 of width x height little-endian uint16 counts of depth_unit; 0: no return")
    depth_unit: float = Field(default=1e-4, description="metres per depth count (a D435's depth_units option)")
    frame_id: str = "overhead_camera"
    sync: int | None = Field(
        default=None,
        description="a lock-step point: the simulation waits for perception (and the executor, through its scene) "
        "to acknowledge it before it steps on (None: the robot runs on the wall clock)",
    )


class CaptureRequest(Message):
    """Ask the camera for its next frame now (a streaming camera's next one; a simulated one renders it)."""

    SCHEMA = "fb.CaptureRequest"
    reason: str = Field(default="", description="who asks and why (the robot's debug log says it)")


class LockstepAck(Message):
    """A brain process has done with a lock-step point (CameraFrames.sync, SceneMetadata.sync, ArmResult.sync): it
    has acted on what it was told and waits for the world. `hold`: not yet, it is still thinking (a planner's or the
    expert's answer): keep waiting, the timeout starts again."""

    SCHEMA = "fb.LockstepAck"
    robot: str
    member: str = Field(description="who acknowledges: perception or executor")
    sync: int
    hold: bool = False
    commands: int = Field(
        default=0,
        description="how many goals, cancels and task results this member had sent since the task began when it "
        "acknowledged: the robot applies the acknowledgement once it has them all (they travel on keys of their own, "
        "and may be handled after it)",
    )
    scene: bool = Field(
        default=True,
        description="perception's: it published the frame's scene (False: it could not perceive the frame, so the "
        "executor, which acknowledges frames through their scenes, is not waited for)",
    )
    idle_until: float | None = Field(
        default=None,
        description="the executor's: it waits out a model's modelled latency until this simulated time, and no "
        "monitor looks meanwhile: the camera frames at its rest rate until then, and once at that instant",
    )


class LockstepStall(Message):
    """A lock-step member did not acknowledge a point within FB_SIM_LOCKSTEP_TIMEOUT_S: the simulation went on
    without it (logged), and leaves it out until it acknowledges again. The executor fails its task naming it."""

    SCHEMA = "fb.LockstepStall"
    robot: str
    member: str
    sync: int
    kind: str = Field(description="what the point was: frame or result")
    sim_time: float
    waited_s: float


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


class Workspace(BaseModel):
    """Where the tool may go, world frame (m): a box and a reach from the base axis. The robot refuses the rest."""

    model_config = ConfigDict(frozen=True, extra="forbid")
    x: tuple[float, float]
    y: tuple[float, float]
    z: tuple[float, float]
    max_radius: float = Field(description="the farthest the tool reaches from the base axis, horizontally")


class RobotInfo(Message):
    """What the robot offers: its controller's primitives (shared.messages.arm) and its workspace. No skills (the
    brain composes them of the primitives) and nothing of a scene: what is on the table the brain learns from
    perception, what the task is from its instruction."""

    SCHEMA = "fb.RobotInfo"
    VERSION = 4
    robot: str
    primitives: list[str] = Field(default_factory=list)
    workspace: Workspace | None = None
    clock: Literal["wall", "lockstep"] = Field(
        default="wall",
        description="the robot's time: the wall clock (a real arm; a simulator in real time), or a simulator's in "
        "lock-step with the brain (it waits at each frame and result for the brain's acknowledgement)",
    )


class BeginTask(Message):
    """A task begins on the robot: it may prepare (in simulation, the task's scene is loaded now)."""

    SCHEMA = "fb.BeginTask"
    task_id: str


class TaskBegun(Message):
    """The robot is ready for the task: its clock reads sim_time (a simulator's starts again at a reset)."""

    SCHEMA = "fb.TaskBegun"
    VERSION = 4
    robot: str
    task_id: str
    sim_time: float = 0.0
    state: RobotState | None = Field(default=None, description="the robot's state as the task begins")
    frame: int | None = Field(
        default=None,
        description="the number its camera's next frame will have (CameraFrames.seq): a scene of an earlier frame is "
        "of before the task",
    )
    sync: int | None = Field(
        default=None,
        description="a lock-step point: the simulation does not step until the executor, done with beginning, "
        "acknowledges it (None: the robot runs on the wall clock)",
    )


SkillStatus = Literal["succeeded", "failed", "cancelled", "refused"]


class SkillResult(Message):
    """How a skill the executor ran ended (the cerebellum's record of it; the robot knows only primitives)."""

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
    VERSION = 2
    robot: str
    sim_time: float
    objects: list[PerceivedObject]
    image_jpeg_b64: str | None = None
    width: int = 0
    height: int = 0
