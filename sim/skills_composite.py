"""Skills built from the others: pick (locate, move above, grasp, lift) and pull (pinch, drag, let go).

Like every skill they validate what they can up front (SkillRefused with a reason) and then run as one
generator, one yield per control tick, so they can be cancelled at any tick; a stage that fails ends the
skill with that stage's reason.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

from sim import robot_model as rm
from sim.errors import SkillRefused
from sim.skills import (
    GRASP_OFFSET,
    PREGRASP_HEIGHT,
    Param,
    SkillGen,
    SkillSpec,
    _current_yaw,
    _in_range,
    fail,
    grasp,
    gripper,
    lift,
    locate,
    move_above,
    ok,
    plan,
    track,
)
from sim.skills_manip import FAST_SPEED, PUSH_SPEED, _check, force_above, linear

if TYPE_CHECKING:
    from sim.brainstem import SimBrainstem

PULL_FORCE = 80.0  # N: the pinch itself presses ~25 N on the pads; more than this is a blocked pull
PINCH_OFFSET = 0.004  # m the pinch point sits toward the pull side (clear of what a handle is mounted on)


def pick(bs: SimBrainstem, object: str, height: float) -> SkillGen:
    if bs.world.welded is not None:
        raise SkillRefused(f"already holding {bs.world.welded}; release it first")
    if not getattr(bs.world.objects[object], "graspable", True):
        raise SkillRefused(f"{object} is not graspable (it is fixed in place)")
    _in_range("height", height, 0.0, 0.5)

    def run() -> SkillGen:
        stages = (
            ("locate", lambda: locate(bs, object)),
            ("move_above", lambda: move_above(bs, object, PREGRASP_HEIGHT)),
            ("grasp", lambda: grasp(bs, object)),
            ("lift", lambda: lift(bs, height)),
        )
        data: dict = {}
        for name, start in stages:
            status, reason, data = yield from start()  # a stage's SkillRefused ends the skill, refused
            if status != "succeeded":
                return fail(f"pick: {name} failed: {reason}", data)
        return ok({"object": object, "holding": bs.world.holding(), "tcp": bs.world.tcp_pos().tolist()})

    return run()


def pull(bs: SimBrainstem, object: str, dx: float, dy: float) -> SkillGen:
    w = bs.world
    if w.welded is not None:
        raise SkillRefused(f"holding {w.welded}; release it before pulling")
    d = math.hypot(dx, dy)
    _in_range("pull distance", d, 0.01, 0.30)
    b = bs.belief(object)
    u = np.array([dx, dy]) / d
    # Fingers close across the pull direction: the pads grip the sides of the handle (or object).
    yaw = math.atan2(u[1], u[0]) + math.pi / 2
    cur = _current_yaw(bs)
    yaw = cur + ((yaw - cur + math.pi / 2) % math.pi - math.pi / 2)  # the finger line is symmetric
    axis = np.array([math.cos(yaw), math.sin(yaw)])
    x0, y0, x1, y1 = b["bbox"]
    width = max(abs(np.array(c) - np.array(b["position"][:2])) @ np.abs(axis) for c in ((x0, y0), (x1, y1))) * 2
    if width > 2 * rm.FINGER_OPEN - 0.01:
        raise SkillRefused(f"{object} is {width * 100:.1f} cm wide across the pull: too wide to pinch")
    p = np.array(b["position"], dtype=float)
    p[:2] += PINCH_OFFSET * u
    at = _check(np.array([p[0], p[1], max(p[2] + GRASP_OFFSET, rm.TABLE_Z + 0.015)]))
    above = _check(at + np.array([0.0, 0.0, PREGRASP_HEIGHT]))
    end = _check(at + np.array([*(d * u), 0.0]))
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
        left, right = w.pad_contacts(object)
        if not (left and right):
            yield from gripper(bs, rm.FINGER_OPEN)
            return fail(f"could not pinch {object} (left pad contact {left}, right pad contact {right})")
        start = w.tcp_pos()
        code, why = yield from linear(bs, end, R, PUSH_SPEED, force_above(bs, PULL_FORCE))
        if code == "failed":
            yield from gripper(bs, rm.FINGER_OPEN)
            return fail(f"pull failed: {why}")
        left, right = w.pad_contacts(object)
        travel = float((w.tcp_pos()[:2] - start[:2]) @ u)
        yield from gripper(bs, rm.FINGER_OPEN)
        c2, why2 = yield from linear(bs, w.tcp_pos() + np.array([0.0, 0.0, 0.06]), R, FAST_SPEED)
        if c2 != "arrived":
            return fail(f"retreat after pulling failed: {why2}")
        return ok(
            {
                "object": object,
                "pulled": travel,
                "held_to_the_end": bool(left and right),
                "blocked": code == "stopped",
                "stop": why,
            }
        )

    return run()


_OBJ = Param("object", "object", required=True, description="scene object name")
COMPOSITE_SKILLS = (
    SkillSpec(
        "pick",
        "Locate the object, move above it, grasp it and lift it (the four skills in one).",
        (_OBJ, Param("height", "float", 0.15, description="lift (m)")),
        pick,
    ),
    SkillSpec(
        "pull",
        "Pinch the located object or handle with the fingers and drag it by (dx, dy), then let go and rise.",
        (
            _OBJ,
            Param("dx", "float", 0.0, description="pull x (m)"),
            Param("dy", "float", 0.0, description="pull y (m)"),
        ),
        pull,
    ),
)
