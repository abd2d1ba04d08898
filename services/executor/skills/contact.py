"""Skills that work by contact force: push and pull a located object along the table, press it down, and insert
the held object; each guarded move stops when the force passes its threshold."""

from __future__ import annotations

import math

import numpy as np

from services.executor.skills.arm import Arm
from services.executor.skills.basic import GRASP_OFFSET, PREGRASP_HEIGHT
from services.executor.skills.beliefs import Belief

# Each family imports the building blocks it uses by name; the lists overlap, the code does not.
from services.executor.skills.motions import (
    CLEARANCE,
    FAST_SPEED,
    FINGER_CLOSED,
    FINGER_OPEN,
    FINGERTIP_BELOW_TCP,
    grip,
    gripper_holds,
    hands_free,
    held,
    hold,
    in_workspace,
    linear,
    move_j,
    move_l,
    move_through,
    plan,
)
from services.executor.skills.registry import OBJECT, SkillGen, fail, in_range, ok, skill
from shared.arm import model as rm
from shared.errors import SkillRefused
from shared.messages import ParamSpec
from shared.params import number

PUSH_SPEED = 0.08
PUSH_FORCE = 30.0  # N: the pushed thing is blocked (a drawer at its end stop)
TOOL_RADIUS = 0.012  # half width of the closed fingers
PULL_FORCE = 80.0  # N: the pinch itself presses ~25 N on the pads; more than this is a blocked pull
PINCH_OFFSET = 0.004  # m the pinch point sits toward the pull side (clear of what a handle is mounted on)
PRESS_FELT = 0.5  # N: a press that never felt this much pushed on nothing (a button's spring gives ~3 N a cm)


def _stroke_params(what: str) -> tuple[ParamSpec, ParamSpec]:
    return number("dx", 0.0, f"{what} x (m)"), number("dy", 0.0, f"{what} y (m)")


def stroke(arm: Arm, object: str, dx: float, dy: float, what: str) -> tuple[Belief, np.ndarray, float]:
    """For a push or pull (`what`) of the located object by (dx, dy): its belief, the unit direction, the length."""
    hands_free(arm, f"{what}ing")
    d = math.hypot(dx, dy)
    in_range(f"{what} distance", d, 0.01, 0.30)
    return arm.belief(object), np.array([dx, dy]) / d, d


@skill("push", OBJECT, *_stroke_params("push"))
def push(arm: Arm, object: str, dx: float, dy: float) -> SkillGen:
    """Push the located object by (dx, dy) with the closed fingers; stops early if it is blocked."""
    b, u, d = stroke(arm, object, dx, dy, "push")
    ref = np.array(b.position)
    x0, y0, x1, y1 = b.bbox
    # Where the object's near side is, along the push direction, from its located footprint.
    near = min((np.array(cr) - ref[:2]) @ u for cr in ((x0, y0), (x0, y1), (x1, y0), (x1, y1)))
    z = max(ref[2], rm.TABLE_Z + 0.02)
    start = in_workspace(np.array([*(ref[:2] + u * (near - TOOL_RADIUS - 0.03)), z]))
    end = in_workspace(np.array([*(ref[:2] + u * (near - TOOL_RADIUS + d)), z]))
    pre = in_workspace(start + np.array([0.0, 0.0, max(b.top + FINGERTIP_BELOW_TCP + CLEARANCE - z, 0.05)]))
    yaw = arm.current_yaw()
    q_pre = plan(arm, pre, yaw)
    R = arm.down(yaw)

    def run() -> SkillGen:
        yield from grip(arm, FINGER_CLOSED)
        why = yield from move_j(arm, q_pre)
        if why:
            return fail(f"approach failed: {why}")
        code, why = yield from linear(arm, start, R, FAST_SPEED, PUSH_FORCE)
        if code != "arrived":
            return fail(f"descent beside {object} failed: {why}")
        code, why = yield from linear(arm, end, R, PUSH_SPEED, PUSH_FORCE)
        if code == "failed":
            return fail(f"push failed: {why}")
        travel = float((arm.tcp_pos()[:2] - start[:2]) @ u) - 0.03
        back = arm.tcp_pos() - np.array([*u * 0.03, 0.0])
        why2 = yield from move_through(arm, R, back, back + np.array([0.0, 0.0, 0.06]))
        if why2 is not None:
            return fail(f"retreat after pushing failed: {why2}")
        return ok({"object": object, "pushed": max(travel, 0.0), "blocked": code == "stopped", "stop": why})

    return run()


@skill(
    "press",
    OBJECT,
    number("depth", 0.015, "how far below its top to press (m)"),
    number("force", 15.0, "stop early at this contact force (N)"),
)
def press(arm: Arm, object: str, depth: float, force: float) -> SkillGen:
    """Press down on the located object (a button) until the depth or the force is reached, then retract. Fails
    when the wrist never felt PRESS_FELT on the way down and at the bottom: there was nothing to press there (the
    button moved since it was located)."""
    in_range("depth", depth, 0.0, 0.05)
    in_range("force", force, 1.0, 40.0, "N")
    hands_free(arm, "pressing")
    b = arm.belief(object)
    x, y = b.position[:2]
    top = b.top
    above = in_workspace(np.array([x, y, top + FINGERTIP_BELOW_TCP + CLEARANCE]))
    bottom = in_workspace(np.array([x, y, top + FINGERTIP_BELOW_TCP - depth]))
    yaw = arm.current_yaw()
    q_above = plan(arm, above, yaw)
    R = arm.down(yaw)

    def run() -> SkillGen:
        yield from grip(arm, FINGER_CLOSED)
        why = yield from move_j(arm, q_above)
        if why:
            return fail(f"approach failed: {why}")
        down = yield from move_l(arm, bottom, R, 0.04, stop_force=force)
        code, why = down.status, down.reason
        if code == "failed":
            return fail(f"press failed: {why}")
        dwell = yield from hold(arm, 0.3)  # at the bottom
        felt = max(down.peak_force, dwell)  # the largest contact force, on the way down and at the bottom
        pressed = top - (arm.tcp_pos()[2] - FINGERTIP_BELOW_TCP)
        why2 = yield from move_through(arm, R, above)
        if why2 is not None:
            return fail(f"retract failed: {why2}")
        if felt < PRESS_FELT:
            return fail(
                f"pressed nothing: no resistance under the fingers at ({x:.3f}, {y:.3f}) down to {depth * 100:.1f} cm "
                f"below where {object}'s top was located (at most {felt:.1f} N)"
            )
        return ok(
            {"object": object, "pressed_depth": float(pressed), "stopped_by": "force" if code == "stopped" else "depth"}
        )

    return run()


# Declared like press above, a depth and a force; insert's own defaults and limits (it lowers the held object).
@skill(
    "insert",
    OBJECT,
    number("depth", 0.02, "how far to lower (m)"),
    number("force", 8.0, "stop at this contact force (N)"),
)
def insert(arm: Arm, object: str, depth: float, force: float) -> SkillGen:
    """Lower the held object straight down by depth, stopping on contact force; keeps holding it."""
    held(arm, object)
    in_range("depth", depth, 0.0, 0.10)
    in_range("force", force, 0.5, 40.0, "N")
    start = arm.tcp_pos()
    goal = in_workspace(start - [0, 0, depth])
    R = arm.tcp_mat()

    def run() -> SkillGen:
        code, why = yield from linear(arm, goal, R, 0.02, force)
        if code == "failed":
            return fail(f"insert failed: {why}")
        moved = float(start[2] - arm.tcp_pos()[2])
        return ok(
            {"object": object, "inserted": moved, "stopped_by": "force" if code == "stopped" else "depth", "stop": why}
        )

    return run()


@skill("pull", OBJECT, *_stroke_params("pull"))
def pull(arm: Arm, object: str, dx: float, dy: float) -> SkillGen:
    """Pinch the located object or handle with the fingers and drag it by (dx, dy), then let go and rise."""
    b, u, d = stroke(arm, object, dx, dy, "pull")
    # Fingers close across the pull direction: the pads grip the sides of the handle (or object).
    yaw = math.atan2(u[1], u[0]) + math.pi / 2
    cur = arm.current_yaw()
    yaw = cur + ((yaw - cur + math.pi / 2) % math.pi - math.pi / 2)  # the finger line is symmetric
    axis = np.array([math.cos(yaw), math.sin(yaw)])
    x0, y0, x1, y1 = b.bbox
    width = max(abs(np.array(c) - np.array(b.position[:2])) @ np.abs(axis) for c in ((x0, y0), (x1, y1))) * 2
    if width > 2 * rm.FINGER_OPEN - 0.01:
        raise SkillRefused(f"{object} is {width * 100:.1f} cm wide across the pull: too wide to pinch")
    p = np.array(b.position, dtype=float)
    p[:2] += PINCH_OFFSET * u
    at = in_workspace(np.array([p[0], p[1], max(p[2] + GRASP_OFFSET, rm.TABLE_Z + 0.015)]))
    above = in_workspace(at + np.array([0.0, 0.0, PREGRASP_HEIGHT]))
    end = in_workspace(at + np.array([*(d * u), 0.0]))
    q_above = plan(arm, above, yaw)
    R = arm.down(yaw)

    def run() -> SkillGen:
        yield from grip(arm, FINGER_OPEN)
        why = yield from move_j(arm, q_above)
        if why:
            return fail(f"approach failed: {why}")
        code, why = yield from linear(arm, at, R, FAST_SPEED, 5.0)
        if code != "arrived":
            return fail(f"could not come down around {object}: {why or 'stopped'}")
        yield from grip(arm, FINGER_CLOSED)
        opening, _, status = arm.gripper_signals()
        if status != "object_detected":
            yield from grip(arm, FINGER_OPEN)
            return fail(
                f"could not pinch {object}: the fingers closed to {opening * 100:.1f} cm with nothing between them "
                f"(gripper {status})"
            )
        start = arm.tcp_pos()
        code, why = yield from linear(arm, end, R, PUSH_SPEED, PULL_FORCE)
        if code == "failed":
            yield from grip(arm, FINGER_OPEN)
            return fail(f"pull failed: {why}")
        held_on = gripper_holds(arm)  # the fingers still stopped on it: the pinch held to the end
        travel = float((arm.tcp_pos()[:2] - start[:2]) @ u)
        yield from grip(arm, FINGER_OPEN)
        why2 = yield from move_through(arm, R, arm.tcp_pos() + np.array([0.0, 0.0, 0.06]))
        if why2 is not None:
            return fail(f"retreat after pulling failed: {why2}")
        return ok(
            {
                "object": object,
                "pulled": travel,
                "held_to_the_end": held_on,
                "blocked": code == "stopped",
                "stop": why,
            }
        )

    return run()
