"""Every Zenoh key expression FrankenBot uses, built in one place.

Keys carry the robot id (or task id) so that a fleet is a matter of configuration.
"""

from __future__ import annotations

import re

ROOT = "fb"
ALL = f"{ROOT}/**"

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


def robot_scene(robot: str) -> str:
    return f"{ROOT}/robot/{_id(robot)}/scene"


def camera_rgb(robot: str) -> str:
    return f"{ROOT}/robot/{_id(robot)}/camera/rgb"


def camera_depth(robot: str) -> str:
    return f"{ROOT}/robot/{_id(robot)}/camera/depth"


def skill_goal(robot: str) -> str:
    return f"{ROOT}/robot/{_id(robot)}/skill/goal"


def skill_cancel(robot: str) -> str:
    return f"{ROOT}/robot/{_id(robot)}/skill/cancel"


def skill_feedback(robot: str) -> str:
    return f"{ROOT}/robot/{_id(robot)}/skill/feedback"


def skill_result(robot: str) -> str:
    return f"{ROOT}/robot/{_id(robot)}/skill/result"


def robot_reset(robot: str) -> str:
    """Queryable: load a scene with a seed."""
    return f"{ROOT}/robot/{_id(robot)}/reset"


def robot_inject(robot: str) -> str:
    """Queryable: inject an anomaly now."""
    return f"{ROOT}/robot/{_id(robot)}/inject"


def robot_anomaly(robot: str) -> str:
    """Ground-truth labels of injected anomalies."""
    return f"{ROOT}/robot/{_id(robot)}/anomaly"


def robot_estop(robot: str) -> str:
    """Emergency stop: engage or release."""
    return f"{ROOT}/robot/{_id(robot)}/estop"


def robot_observe(robot: str) -> str:
    """Queryable: the current camera image plus perceived scene metadata."""
    return f"{ROOT}/robot/{_id(robot)}/observe"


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


# --- cortex ---
def vlm_request(task: str) -> str:
    return f"{ROOT}/vlm/{_id(task)}/request"


def vlm_response(task: str) -> str:
    return f"{ROOT}/vlm/{_id(task)}/response"


# --- hippocampus, anomaly expert ---
def memory_context() -> str:
    """Queryable: memories relevant to an instruction."""
    return f"{ROOT}/memory/context"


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


def log(service: str, instance: str) -> str:
    """Errors a service reports about what it received (bad messages, refused requests)."""
    return f"{ROOT}/log/{chunk(service)}/{chunk(instance)}"


def is_log_key(key: str) -> bool:
    """Whether `key` is a service's log key (see log())."""
    return key.startswith(f"{ROOT}/log/")


def rpc_log(query_key: str) -> str:
    """Where a queryable publishes each request/reply pair it served, so recordings hold them."""
    if not query_key.startswith(ROOT + "/"):
        raise ValueError(f"{query_key!r} is not a FrankenBot key")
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
