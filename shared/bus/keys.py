"""Every Zenoh key expression FrankenBot uses, built in one place.

Keys carry the robot id (or task id) so that a fleet is a matter of configuration.
"""

from __future__ import annotations

import re

import zenoh

ROOT = "fb"
ALL = f"{ROOT}/**"
# Every key below is fb/<namespace>/...: a key under a new namespace needs it here. The router lets the brain's
# user use these namespaces, the simulator's excepted, and nothing else (shared.bus.access).
NAMESPACES = (
    "robot",
    "perception",
    "executor",
    "sim",
    "task",
    "vlm",
    "memory",
    "expert",
    "svc",
    "heartbeat",
    "log",
    "rpc",
)

# A chunk is one '/'-separated part of a key: no wildcards, no reserved characters.
_CHUNK = re.compile(r"^[A-Za-z0-9_.\-]+$")


def chunk(value: str) -> str:
    """Validate one id that goes into a key (robot id, task id, service name)."""
    # fullmatch: with match(), '$' also matches before a trailing newline, so "id\n" slipped through.
    if not isinstance(value, str) or not _CHUNK.fullmatch(value):
        raise ValueError(f"{value!r} cannot be part of a key: use letters, digits, '_', '-' or '.'")
    return value


ANY = "*"


def _id(value: str) -> str:
    """An id in a key function: a valid chunk, or ANY to build a subscription's key expression."""
    return value if value == ANY else chunk(value)


# --- robot (brainstem) ---
def robot_state(robot: str) -> str:
    return f"{ROOT}/robot/{_id(robot)}/state"


def robot_info(robot: str) -> str:
    return f"{ROOT}/robot/{_id(robot)}/info"


def camera_rgb(robot: str) -> str:
    """The camera's colour image as JPEG (foxglove.CompressedImage), for people: the dashboard, Foxglove."""
    return f"{ROOT}/robot/{_id(robot)}/camera/rgb"


def camera_depth(robot: str) -> str:
    """The camera's depth image (foxglove.RawImage, 16UC1 millimetres), for people."""
    return f"{ROOT}/robot/{_id(robot)}/camera/depth"


def camera_frames(robot: str) -> str:
    """The camera's aligned colour and depth frames, lossless (CameraFrames): perception's input."""
    return f"{ROOT}/robot/{_id(robot)}/camera/frames"


def camera_capture(robot: str) -> str:
    """Queryable: the camera's next frame, now (CaptureRequest -> CameraFrames)."""
    return f"{ROOT}/robot/{_id(robot)}/camera/capture"


def lockstep_ack(robot: str) -> str:
    """A lock-step member's acknowledgement of a point (LockstepAck); a simulated robot in lock-step waits on it."""
    return f"{ROOT}/robot/{_id(robot)}/lockstep/ack"


def lockstep_stall(robot: str) -> str:
    """A lock-step member that did not acknowledge in time (LockstepStall)."""
    return f"{ROOT}/robot/{_id(robot)}/lockstep/stall"


# --- perception (a brain service: the scene from the camera's frames) ---
def perception_scene(robot: str) -> str:
    """Scene metadata s_t (SceneMetadata), one per camera frame: what the executor's monitors watch."""
    return f"{ROOT}/perception/{_id(robot)}/scene"


def perception_scene_3d(robot: str) -> str:
    """The perceived objects as boxes with their names (foxglove.SceneUpdate), for a 3-D view."""
    return f"{ROOT}/perception/{_id(robot)}/scene_3d"


def perception_observe(robot: str) -> str:
    """Queryable: the camera's next frame perceived now, with its image if asked (ObserveRequest -> Observation)."""
    return f"{ROOT}/perception/{_id(robot)}/observe"


def arm_goal(robot: str) -> str:
    """One primitive of the arm's controller or the gripper for the robot to run (shared.messages.arm.ArmGoal)."""
    return f"{ROOT}/robot/{_id(robot)}/arm/goal"


def arm_cancel(robot: str) -> str:
    return f"{ROOT}/robot/{_id(robot)}/arm/cancel"


def arm_result(robot: str) -> str:
    """How each primitive ended, with the robot's state then (ArmResult)."""
    return f"{ROOT}/robot/{_id(robot)}/arm/result"


def skill_result(robot: str) -> str:
    """How each skill the executor ran on this robot ended (SkillResult): the cerebellum's record, not the robot's."""
    return f"{ROOT}/executor/{_id(robot)}/skill/result"


def robot_begin(robot: str) -> str:
    """Queryable: a task begins on this robot (in simulation, the scene set up for it is loaded now)."""
    return f"{ROOT}/robot/{_id(robot)}/begin"


def camera_calibration(robot: str) -> str:
    """The camera's intrinsics, as a camera driver publishes them."""
    return f"{ROOT}/robot/{_id(robot)}/camera/calibration"


def camera_transform(robot: str) -> str:
    """The pose of the camera's optical frame in the world frame (its extrinsic calibration)."""
    return f"{ROOT}/robot/{_id(robot)}/camera/transform"


def robot_transforms(robot: str) -> str:
    """The pose of each of the arm's links and of its tool (foxglove.FrameTransform), from the joints it reports."""
    return f"{ROOT}/robot/{_id(robot)}/tf"


def robot_estop(robot: str) -> str:
    """Emergency stop: engage or release."""
    return f"{ROOT}/robot/{_id(robot)}/estop"


# --- the simulator: what only a simulator knows, for the referee, the recorder, the gateway and the benches ---
# The brain never subscribes to, queries, serves, publishes or watches anything under SIM_ALL (shared.bus.roles).
SIM_ALL = f"{ROOT}/sim/**"
# The brain's processes by name, for what checks a running cluster by its heartbeats (the e2e tests). The bus
# never reads it: a service's role is its class's (shared.bus.roles), whatever its name.
BRAIN_SERVICES = frozenset({"planner", "executor", "anomaly-expert", "memory", "perception"})


def sim_setup(robot: str) -> str:
    """Queryable: the scene (name, seed, target) and the anomalies to inject for a task, loaded when it begins."""
    return f"{ROOT}/sim/{_id(robot)}/setup"


def sim_inject(robot: str) -> str:
    """Queryable: inject an anomaly now."""
    return f"{ROOT}/sim/{_id(robot)}/inject"


def sim_anomaly(robot: str) -> str:
    """Ground-truth labels of injected anomalies."""
    return f"{ROOT}/sim/{_id(robot)}/anomaly"


def sim_refereed(robot: str) -> str:
    """Queryable: a task's injections and verdict, lately published (for a gateway that was down when they were)."""
    return f"{ROOT}/sim/{_id(robot)}/refereed"


def sim_truth(robot: str) -> str:
    """Ground truth: true poses, what the grasp weld holds."""
    return f"{ROOT}/sim/{_id(robot)}/truth"


def sim_truth_3d(robot: str) -> str:
    """Ground truth as a 3-D scene (foxglove.SceneUpdate): every object's true shape and pose."""
    return f"{ROOT}/sim/{_id(robot)}/truth_3d"


def sim_verdict(robot: str) -> str:
    """The referee's verdict on each task: the scene's success predicate, judged after the brain's run."""
    return f"{ROOT}/sim/{_id(robot)}/verdict"


def sim_info(robot: str) -> str:
    """What the simulator offers: its scenes, the scene loaded now, the anomaly types it can inject."""
    return f"{ROOT}/sim/{_id(robot)}/info"


def is_sim_key(key_expr: str) -> bool:
    """Whether a key expression reaches anything under SIM_ALL (the answer key), as Zenoh decides it: its chunk
    wildcards (`fb/s$*/**`) included, which `key_intersects` does not know. Raises zenoh.ZError on a key
    expression Zenoh refuses."""
    return bool(zenoh.KeyExpr(key_expr).intersects(zenoh.KeyExpr(SIM_ALL)))


# --- tasks ---
ANY_TASK = ANY  # a task id, or ANY_TASK in a key expression that subscribes to every task


def task_request(task: str) -> str:
    return f"{ROOT}/task/{_id(task)}/request"


def task_event(task: str) -> str:
    return f"{ROOT}/task/{_id(task)}/event"


def task_plan_request(task: str) -> str:
    return f"{ROOT}/task/{_id(task)}/plan_request"


def task_program(task: str) -> str:
    return f"{ROOT}/task/{_id(task)}/program"


def task_result(task: str) -> str:
    return f"{ROOT}/task/{_id(task)}/result"


def executor_tasks(robot: str) -> str:
    """Queryable: how a task stands with the robot's executor (queued, running, ended with its result)."""
    return f"{ROOT}/executor/{_id(robot)}/tasks"


def task_cancel(task: str) -> str:
    """Cancel a task: the executor drops it from its queue, or stops it (and the skill it runs) now."""
    return f"{ROOT}/task/{_id(task)}/cancel"


# --- cortex ---
def vlm_request(task: str) -> str:
    return f"{ROOT}/vlm/{_id(task)}/request"


def vlm_response(task: str) -> str:
    return f"{ROOT}/vlm/{_id(task)}/response"


# --- hippocampus, anomaly expert ---
def memory_context() -> str:
    """Queryable: memories relevant to an instruction."""
    return f"{ROOT}/memory/context"


def memory_reuse() -> str:
    """Queryable: a stored program for an instruction, to run with no VLM call (or why there is none)."""
    return f"{ROOT}/memory/reuse"


def memory_lessons_list() -> str:
    """Queryable: the lessons, by status or robot."""
    return f"{ROOT}/memory/lessons/list"


def memory_lessons_add() -> str:
    """Queryable: a lesson a person adds."""
    return f"{ROOT}/memory/lessons/add"


def memory_lessons_decide() -> str:
    """Queryable: a person approves, rejects or retires a lesson."""
    return f"{ROOT}/memory/lessons/decide"


def memory_skills() -> str:
    """Queryable: the skill pool (every version, with its statistics) and the kept templates."""
    return f"{ROOT}/memory/skills"


def expert_diagnose() -> str:
    """Queryable: the local anomaly expert's diagnosis."""
    return f"{ROOT}/expert/diagnose"


# --- services ---
def service_token(service: str, instance: str) -> str:
    """Liveliness token of one service instance."""
    return f"{ROOT}/svc/{chunk(service)}/{chunk(instance)}"


ALL_SERVICE_TOKENS = f"{ROOT}/svc/*/*"


def service_name_from_token(key: str) -> str:
    """The service part of a liveliness token key."""
    parts = key.split("/")
    if len(parts) != 4 or parts[0] != ROOT or parts[1] != "svc":
        raise ValueError(f"{key!r} is not a service token key")
    return parts[2]


def heartbeat(service: str, instance: str) -> str:
    return f"{ROOT}/heartbeat/{chunk(service)}/{chunk(instance)}"


ALL_HEARTBEATS = f"{ROOT}/heartbeat/*/*"


def log(service: str, instance: str) -> str:
    """Errors a service reports about what it received (bad messages, refused requests)."""
    return f"{ROOT}/log/{chunk(service)}/{chunk(instance)}"


def service_log(service: str) -> str:
    """A service's own log lines (Python logging, foxglove.Log), every instance of it on one key."""
    return f"{ROOT}/log/{chunk(service)}"


def is_log_key(key: str) -> bool:
    """Whether `key` is a service's log key (see log())."""
    return key.startswith(f"{ROOT}/log/")


def rpc_log(query_key: str) -> str:
    """Where a queryable publishes each request/reply pair it served, so recordings hold them.

    A simulator query's log stays under fb/sim/<robot>/ (fb/sim/<robot>/rpc/<rest>): it is the answer key too.
    """
    if not query_key.startswith(ROOT + "/"):
        raise ValueError(f"{query_key!r} is not a FrankenBot key")
    parts = query_key.split("/")
    if len(parts) >= 4 and parts[1] == "sim":
        return "/".join([ROOT, "sim", parts[2], "rpc", *parts[3:]])
    return f"{ROOT}/rpc/{query_key[len(ROOT) + 1 :]}"


def task_id_of(key: str) -> str:
    """The task id in a fb/task/<id>/... or fb/vlm/<id>/... key."""
    parts = key.split("/")
    if len(parts) < 3 or parts[0] != ROOT or parts[1] not in ("task", "vlm"):
        raise ValueError(f"{key!r} is not a task key")
    return parts[2]


def key_matches(key_expr: str, key: str) -> bool:
    """Zenoh-style matching: '*' is one chunk, '**' any number of chunks (including none)."""
    pattern, parts = key_expr.split("/"), key.split("/")

    def match(i: int, j: int) -> bool:
        if i == len(pattern):
            return j == len(parts)
        if pattern[i] == "**":
            return any(match(i + 1, k) for k in range(j, len(parts) + 1))
        if j == len(parts):
            return False
        return (pattern[i] == "*" or pattern[i] == parts[j]) and match(i + 1, j + 1)

    return match(0, 0)


def key_intersects(a: str, b: str) -> bool:
    """Whether two key expressions share at least one key ('*' is one chunk, '**' any number, none included)."""
    pa, pb = a.split("/"), b.split("/")

    def inter(i: int, j: int) -> bool:
        if i == len(pa) and j == len(pb):
            return True
        if i < len(pa) and pa[i] == "**":
            return inter(i + 1, j) or (j < len(pb) and inter(i, j + 1))
        if j < len(pb) and pb[j] == "**":
            return inter(i, j + 1) or (i < len(pa) and inter(i + 1, j))
        if i == len(pa) or j == len(pb):
            return False
        return (pa[i] == pb[j] or pa[i] == "*" or pb[j] == "*") and inter(i + 1, j + 1)

    return inter(0, 0)
