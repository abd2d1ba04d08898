"""Skills that work by contact force: push and pull a located object along the table, press it down, and insert
the held object; each guarded move stops when the force passes its threshold."""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

from shared.messages import ParamSpec
from sim import robot_model as rm
from sim.beliefs import Belief
from sim.errors import SkillRefused
from sim.params import number
from sim.skills.basic import GRASP_OFFSET, PREGRASP_HEIGHT

# Each family imports the building blocks it uses by name; the lists overlap, the code does not.
from sim.skills.primitives import (
    CLEARANCE,
    FAST_SPEED,
    FINGERTIP_BELOW_TCP,
    current_yaw,
    force_above,
    gripper,
    gripper_holds,
    hands_free,
    held,
    in_workspace,
    linear,
    move_through,
    plan,
    track,
)
from sim.skills.registry import OBJECT, SkillGen, fail, in_range, ok, skill

if TYPE_CHECKING:
    from sim.brainstem import SimBrainstem

PUSH_SPEED = 0.08
PUSH_FORCE = 30.0  # N: the pushed thing is blocked (a drawer at its end stop)
TOOL_RADIUS = 0.012  # half width of the closed fingers
PULL_FORCE = 80.0  # N: the pinch itself presses ~25 N on the pads; more than this is a blocked pull
PINCH_OFFSET = 0.004  # m the pinch point sits toward the pull side (clear of what a handle is mounted on)
PRESS_FELT = 0.5  # N: a press that never felt this much pushed on nothing (a button's spring gives ~3 N a cm)


def _stroke_params(what: str) -> tuple[ParamSpec, ParamSpec]:
    return number("dx", 0.0, f"{what} x (m)"), number("dy", 0.0, f"{what} y (m)")


def stroke(bs: SimBrainstem, object: str, dx: float, dy: float, what: str) -> tuple[Belief, np.ndarray, float]:
    """For a push or pull (`what`) of the located object by (dx, dy): its belief, the unit direction, the length."""
    hands_free(bs, f"{what}ing")
    d = math.hypot(dx, dy)
    in_range(f"{what} distance", d, 0.01, 0.30)
    return bs.belief(object), np.array([dx, dy]) / d, d


@skill("push", OBJECT, *_stroke_params("push"))
def push(bs: SimBrainstem, object: str, dx: float, dy: float) -> SkillGen:
    """Push the located object by (dx, dy) with the closed fingers; stops early if it is blocked."""
    w = bs.world
    b, u, d = stroke(bs, object, dx, dy, "push")
    ref = np.array(b.position)
    x0, y0, x1, y1 = b.bbox
    # Where the object's near side is, along the push direction, from its located footprint.
    near = min((np.array(cr) - ref[:2]) @ u for cr in ((x0, y0), (x0, y1), (x1, y0), (x1, y1)))
    z = max(ref[2], rm.TABLE_Z + 0.02)
    start = in_workspace(np.array([*(ref[:2] + u * (near - TOOL_RADIUS - 0.03)), z]))
    end = in_workspace(np.array([*(ref[:2] + u * (near - TOOL_RADIUS + d)), z]))
    pre = in_workspace(start + np.array([0.0, 0.0, max(b.top + FINGERTIP_BELOW_TCP + CLEARANCE - z, 0.05)]))
    yaw = current_yaw(bs)
    q_pre = plan(bs, pre, yaw)
    R = bs.down(yaw)

    def run() -> SkillGen:
        yield from gripper(bs, rm.FINGER_CLOSED)
        why = yield from track(bs, q_pre, pre)
        if why:
            return fail(f"approach failed: {why}")
        code, why = yield from linear(bs, start, R, FAST_SPEED, force_above(bs, PUSH_FORCE))
        if code != "arrived":
            return fail(f"descent beside {object} failed: {why}")
        code, why = yield from linear(bs, end, R, PUSH_SPEED, force_above(bs, PUSH_FORCE))
        if code == "failed":
            return fail(f"push failed: {why}")
        travel = float((w.tcp_pos()[:2] - start[:2]) @ u) - 0.03
        back = w.tcp_pos() - np.array([*u * 0.03, 0.0])
        why2 = yield from move_through(bs, R, back, back + np.array([0.0, 0.0, 0.06]))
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
def press(bs: SimBrainstem, object: str, depth: float, force: float) -> SkillGen:
    """Press down on the located object (a button) until the depth or the force is reached, then retract. Fails
    when the wrist never felt PRESS_FELT on the way down and at the bottom: there was nothing to press there (the
    button moved since it was located)."""
    in_range("depth", depth, 0.0, 0.05)
    in_range("force", force, 1.0, 40.0, "N")
    w = bs.world
    hands_free(bs, "pressing")
    b = bs.belief(object)
    x, y = b.position[:2]
    top = b.top
    above = in_workspace(np.array([x, y, top + FINGERTIP_BELOW_TCP + CLEARANCE]))
    bottom = in_workspace(np.array([x, y, top + FINGERTIP_BELOW_TCP - depth]))
    yaw = current_yaw(bs)
    q_above = plan(bs, above, yaw)
    R = bs.down(yaw)

    def run() -> SkillGen:
        yield from gripper(bs, rm.FINGER_CLOSED)
        why = yield from track(bs, q_above, above)
        if why:
            return fail(f"approach failed: {why}")
        felt = [0.0]  # the largest contact force, on the way down and at the bottom
        stop = force_above(bs, force, felt)
        code, why = yield from linear(bs, bottom, R, 0.04, stop)
        if code == "failed":
            return fail(f"press failed: {why}")
        t0 = w.time
        while w.time - t0 < 0.3:  # dwell at the bottom
            stop()
            yield
        pressed = top - (w.tcp_pos()[2] - FINGERTIP_BELOW_TCP)
        why2 = yield from move_through(bs, R, above)
        if why2 is not None:
            return fail(f"retract failed: {why2}")
        if felt[0] < PRESS_FELT:
            return fail(
                f"pressed nothing: no resistance under the fingers at ({x:.3f}, {y:.3f}) down to {depth * 100:.1f} cm "
                f"below where {object}'s top was located (at most {felt[0]:.1f} N)"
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
def insert(bs: SimBrainstem, object: str, depth: float, force: float) -> SkillGen:
    """Lower the held object straight down by depth, stopping on contact force; keeps holding it."""
    held(bs, object)
    in_range("depth", depth, 0.0, 0.10)
    in_range("force", force, 0.5, 40.0, "N")
    w = bs.world
    start = w.tcp_pos()
    goal = in_workspace(start - [0, 0, depth])
    R = w.tcp_mat()

    def run() -> SkillGen:
        code, why = yield from linear(bs, goal, R, 0.02, force_above(bs, force))
        if code == "failed":
            return fail(f"insert failed: {why}")
        moved = float(start[2] - w.tcp_pos()[2])
        return ok(
            {"object": object, "inserted": moved, "stopped_by": "force" if code == "stopped" else "depth", "stop": why}
        )

    return run()


@skill("pull", OBJECT, *_stroke_params("pull"))
def pull(bs: SimBrainstem, object: str, dx: float, dy: float) -> SkillGen:
    """Pinch the located object or handle with the fingers and drag it by (dx, dy), then let go and rise."""
    w = bs.world
    b, u, d = stroke(bs, object, dx, dy, "pull")
    # Fingers close across the pull direction: the pads grip the sides of the handle (or object).
    yaw = math.atan2(u[1], u[0]) + math.pi / 2
    cur = current_yaw(bs)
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
    q_above = plan(bs, above, yaw)
    R = bs.down(yaw)

    def run() -> SkillGen:
        yield from gripper(bs, rm.FINGER_OPEN)
        why = yield from track(bs, q_above, above)
        if why:
            return fail(f"approach failed: {why}")
        code, why = yield from linear(bs, at, R, FAST_SPEED, force_above(bs, 5.0))
        if code != "arrived":
            return fail(f"could not come down around {object}: {why or 'stopped'}")
        yield from gripper(bs, rm.FINGER_CLOSED)
        opening, _, status = bs.gripper_signals()
        if status != "object_detected":
            yield from gripper(bs, rm.FINGER_OPEN)
            return fail(
                f"could not pinch {object}: the fingers closed to {opening * 100:.1f} cm with nothing between them "
                f"(gripper {status})"
            )
        start = w.tcp_pos()
        code, why = yield from linear(bs, end, R, PUSH_SPEED, force_above(bs, PULL_FORCE))
        if code == "failed":
            yield from gripper(bs, rm.FINGER_OPEN)
            return fail(f"pull failed: {why}")
        held_on = gripper_holds(bs)  # the fingers still stopped on it: the pinch held to the end
        travel = float((w.tcp_pos()[:2] - start[:2]) @ u)
        yield from gripper(bs, rm.FINGER_OPEN)
        why2 = yield from move_through(bs, R, w.tcp_pos() + np.array([0.0, 0.0, 0.06]))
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
