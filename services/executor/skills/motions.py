"""The building blocks skills are made of: the controller's primitives as steps of a skill (a joint move, a
straight line, a move until contact, a turn, the fingers, a hold), and the checks many skills share (the
workspace, what is held, what is a container). Each step yields its primitive and returns what its result says.
"""

from __future__ import annotations

import math
from collections.abc import Generator
from typing import Any

import numpy as np

from services.executor.postconditions import HOLDING_STATUSES
from services.executor.skills.arm import Arm
from services.executor.skills.beliefs import Grasp
from shared import known_objects
from shared.arm import model as rm
from shared.arm.poses import rotvec_of
from shared.arm.workspace import workspace_violation
from shared.errors import SkillRefused
from shared.known_objects import KnownObject
from shared.messages.arm import ArmResult, Gripper, Hold, MoveJ, MoveL, Stop

POS_TOL = 0.005  # a motion ends with the tcp within 5 mm of its goal
PLACE_SPEED = 0.04  # m/s, guarded descents near contact
FAST_SPEED = 0.2  # m/s, free-space straight moves
CONTACT_FORCE = 2.0  # N: a placed object has touched its support
FINGERTIP_BELOW_TCP = 0.015
CLEARANCE = 0.05  # approach height above whatever is below the held object or the fingertips
TABLE_Z = rm.TABLE_Z
FINGER_OPEN = 2 * rm.FINGER_OPEN  # the opening (m) of the open gripper
FINGER_CLOSED = 2 * rm.FINGER_CLOSED

Step = Generator[Any, ArmResult, Any]
Outcome = Generator[Any, ArmResult, tuple[str, str]]  # ("arrived" | "stopped" | "failed", why)


# ----- checks ------------------------------------------------------------------------------------
def in_workspace(p: np.ndarray) -> np.ndarray:
    """p, when it is a permitted tcp target; else SkillRefused with the reason."""
    why = workspace_violation(p)
    if why:
        raise SkillRefused(why)
    return p


def held(arm: Arm, obj: str) -> Grasp:
    """The grasp of obj, when the gripper holds it; else SkillRefused."""
    g = arm.grasped
    if g is None or g.object != obj:
        last = f"the last grasp took {g.object}" if g is not None else "nothing has been grasped"
        raise SkillRefused(f"not holding {obj}; grasp it first ({last})")
    opening, _, status = arm.gripper_signals()
    if status != "object_detected":
        raise SkillRefused(
            f"not holding {obj}: the gripper reports nothing between its fingers ({status}, {opening * 100:.1f} cm)"
        )
    return g


def known(name: str) -> KnownObject | None:
    """What the known-objects file says of an object (None: perception does not know it by name)."""
    return known_objects.load().get(name)


def half_size(arm: Arm, name: str) -> tuple[float, float, float]:
    """An object's half extents standing as it is meant to: the known-objects file's, else what its locate saw
    (its top face, and its top's height above the table)."""
    k = known(name)
    if k is not None:
        return k.half
    b = arm.belief(name)
    return (b.extent[0] / 2, b.extent[1] / 2, max(b.top - TABLE_Z, 0.01) / 2)


def check_container(name: str) -> None:
    """SkillRefused unless the object is a known container (perception locates its opening)."""
    k = known(name)
    if k is None or k.locate != "opening":
        what = f"a known {k.kind}" if k is not None else "not a known object"
        raise SkillRefused(f"{name} is not a container ({what})")


def tcp_over_bottom(arm: Arm, g: Grasp) -> float:
    """How far (m) the tcp is above the bottom of the object it holds."""
    return g.tcp_above_centre + half_size(arm, g.object)[2]


def gripper_holds(arm: Arm) -> bool:
    """Whether the gripper reports an object between its fingers (gOBJ: stopped by contact while closing)."""
    return arm.gripper_signals()[2] == "object_detected"


def lost(arm: Arm) -> str | None:
    """Why the gripper no longer holds what it closed on, from its signals, or None while it does: fingers stopped
    by the object, or still moving (they settle within a few ticks), as the holding post-condition reads them. A
    held object that slips out lets the fingers close on nothing, to their commanded position."""
    opening, _, status = arm.gripper_signals()
    if status in HOLDING_STATUSES:
        return None
    return f"the gripper reports nothing between its fingers ({status}, {opening * 100:.1f} cm)"


def hands_free(arm: Arm, doing: str) -> None:
    """SkillRefused while the gripper reports an object between its fingers."""
    if gripper_holds(arm):
        opening = arm.gripper_signals()[0]
        what = arm.grasped.object if arm.grasped is not None else "something"
        raise SkillRefused(
            f"the gripper holds {what} (its fingers stopped closing at {opening * 100:.1f} cm); "
            f"release it before {doing}"
        )


def open_wide_enough(g: Grasp) -> float:
    """Finger opening that lets go of the held object: a little wider than it, never fully open (a full opening
    would hit a container's walls)."""
    return min(FINGER_OPEN, g.opening + 0.012)


# ----- planning (the arm's own kinematic model) ----------------------------------------------------
def plan(arm: Arm, pos: np.ndarray, yaw: float, q_start: np.ndarray | None = None) -> np.ndarray:
    """Joint goal putting the tcp at pos, pointing down with the given yaw; SkillRefused if not."""
    why = workspace_violation(pos)
    if why:
        raise SkillRefused(why)
    res = arm.ik.solve(arm.arm_q() if q_start is None else q_start, pos, arm.down(yaw))
    if not res.ok:
        raise SkillRefused(
            f"target ({pos[0]:.3f}, {pos[1]:.3f}, {pos[2]:.3f}) is out of reach: inverse kinematics "
            f"left {res.pos_error * 1000:.1f} mm / {math.degrees(res.rot_error):.1f}° of error"
        )
    return res.q


def lowest_link(arm: Arm, q: np.ndarray, links: tuple[str, ...]) -> float:
    """Height of the lowest of these links' origins at arm posture q (the arm's kinematic model)."""
    return arm.ik.lowest(q, links)


# ----- steps ---------------------------------------------------------------------------------------
def _vec(v: np.ndarray) -> tuple[float, ...]:
    return tuple(float(x) for x in v)


def move_j(arm: Arm, q: np.ndarray) -> Generator[Any, ArmResult, str | None]:
    """A joint move to q; None on arrival, else why not."""
    r = yield MoveJ(q=_vec(q))
    return None if r.status == "arrived" else r.reason


def move_l(
    arm: Arm,
    goal: np.ndarray,
    R: np.ndarray,
    speed: float = FAST_SPEED,
    stop_force: float | None = None,
    duration: float | None = None,
    tolerance: float = POS_TOL,
) -> Generator[Any, ArmResult, ArmResult]:
    """A straight tool line to goal with the tool turning to R (a move until contact with stop_force); its result."""
    r = yield MoveL(
        position=_vec(goal),
        rotvec=_vec(rotvec_of(R)),
        speed=speed,
        duration=duration,
        tolerance=tolerance,
        stop_force=stop_force,
    )
    return r


def linear(arm: Arm, goal: np.ndarray, R: np.ndarray, speed: float, stop_force: float | None = None) -> Outcome:
    """Straight tcp line to goal with the tool at R: ("arrived", ""), ("stopped", why) when the force passed
    stop_force (the arm then holds where it is) or ("failed", why)."""
    r = yield from move_l(arm, goal, R, speed, stop_force)
    return r.status, r.reason


def line_turn(arm: Arm, goal: np.ndarray, R_goal: np.ndarray, duration: float) -> Outcome:
    """Straight tcp line to goal while the tool turns to R_goal about one fixed axis, over `duration`."""
    r = yield from move_l(arm, goal, R_goal, duration=duration)
    return r.status, r.reason


def move_through(arm: Arm, R: np.ndarray, *goals: np.ndarray) -> Generator[Any, ArmResult, str | None]:
    """Free-space straight moves (FAST_SPEED, the tool at R) to each goal in turn; None once all arrived, else
    why one did not."""
    for goal in goals:
        code, why = yield from linear(arm, goal, R, FAST_SPEED)
        if code != "arrived":
            return why
    return None


def descend(arm: Arm, low: np.ndarray, R: np.ndarray, expect_z: float) -> Outcome:
    """Guarded descent to low: quick to 2 cm above where contact is expected, then slow."""
    near = np.array([low[0], low[1], max(expect_z + 0.02, low[2])])
    if arm.tcp_pos()[2] > near[2] + 0.005:
        code, why = yield from linear(arm, near, R, FAST_SPEED, CONTACT_FORCE)
        if code != "arrived":
            return code, why
    return (yield from linear(arm, low, R, PLACE_SPEED, CONTACT_FORCE))


def grip(arm: Arm, opening: float) -> Step:
    """Drive the fingers to this opening (m) until they stop; the gripper's status is then in arm's state."""
    yield Gripper(opening=min(max(opening, FINGER_CLOSED), FINGER_OPEN))


def hold(arm: Arm, seconds: float) -> Generator[Any, ArmResult, float]:
    """Keep the pose for a while; the largest wrist force read meanwhile."""
    r = yield Hold(seconds=seconds)
    return r.peak_force


def stop(arm: Arm) -> Step:
    """Brake and hold where the arm is now."""
    yield Stop()
