"""Manipulation skills beyond pick: place_on, place_in, push, press, insert, rotate, tilt.

Each validates synchronously (SkillRefused with a reason) and then runs as a generator, one step per
control tick, so it can be cancelled at any tick. Contact-driven steps are guarded Cartesian moves:
a straight tcp line with IK every tick that stops as soon as the contact force on the gripper (and
the held object) from the rest of the world passes a threshold.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Generator
from typing import TYPE_CHECKING

import numpy as np

from sim import robot_model as rm
from sim.errors import SkillRefused
from sim.motion import SERVO_LEAD, workspace_violation, yaw_of
from sim.skills import (
    POS_TOL,
    SETTLE_TIMEOUT,
    STILL_QVEL,
    Param,
    SkillGen,
    SkillSpec,
    _in_range,
    _long_axis,
    fail,
    gripper,
    ok,
    plan,
    track,
)

if TYPE_CHECKING:
    from sim.brainstem import SimBrainstem

PLACE_SPEED = 0.04  # m/s, guarded descents near contact
FAST_SPEED = 0.2  # m/s, free-space straight moves
PUSH_SPEED = 0.08
CONTACT_FORCE = 2.0  # N: a placed object has touched its support
PUSH_FORCE = 30.0  # N: the pushed thing is blocked (a drawer at its end stop)
TOOL_RADIUS = 0.012  # half width of the closed fingers
FINGERTIP_BELOW_TCP = 0.015
CLEARANCE = 0.05  # approach height above whatever is below the held object or the fingertips


def linear(
    bs: SimBrainstem, goal: np.ndarray, R: np.ndarray, speed: float, stop: Callable[[], str | None] | None = None
) -> Generator[None, None, tuple[str, str]]:
    """Straight tcp line to goal (min-jerk timing, peak speed `speed`), IK every tick.

    Returns ("arrived", ""), ("stopped", why) when stop() fired (the arm then holds where it is)
    or ("failed", why).
    """
    w = bs.world
    p0, q = w.tcp_pos(), w.arm_q()
    duration = max(0.2, 1.875 * float(np.linalg.norm(goal - p0)) / speed)
    t0, dt = w.time, bs.control_dt
    while True:
        t = w.time
        tau = min(max((t + dt - t0) / duration, 0.0), 1.0)
        s = tau**3 * (10 - 15 * tau + 6 * tau**2)
        res = bs.ik.solve(q, p0 + s * (goal - p0), R)
        if not res.ok:
            bs.hold_arm()
            return ("failed", f"straight path leaves the reachable set at {np.round(p0 + s * (goal - p0), 3).tolist()}")
        bs.command_arm(res.q + SERVO_LEAD * (res.q - q) / dt)
        q = res.q
        yield
        if stop is not None:
            why = stop()
            if why:
                bs.hold_arm()
                return ("stopped", why)
        if w.time >= t0 + duration:
            err = float(np.linalg.norm(w.tcp_pos() - goal))
            if err < POS_TOL and float(np.max(np.abs(w.arm_qvel()))) < STILL_QVEL:
                return ("arrived", "")
            if w.time > t0 + duration + SETTLE_TIMEOUT:
                return ("failed", f"motion timed out {err * 1000:.1f} mm from its goal")


def force_above(bs: SimBrainstem, limit: float) -> Callable[[], str | None]:
    def stop() -> str | None:
        f = bs.world.external_force()
        return f"contact force {f:.1f} N > {limit:g} N" if f > limit else None

    return stop


def _check(p: np.ndarray) -> np.ndarray:
    why = workspace_violation(p)
    if why:
        raise SkillRefused(why)
    return p


def _wrap(a: float, period: float) -> float:
    return (a + period / 2) % period - period / 2


def _yaw(bs: SimBrainstem) -> float:
    return yaw_of(bs.world.tcp_mat())


def _held(bs: SimBrainstem, obj: str) -> dict:
    g = bs.grasped
    if bs.world.welded != obj or g is None or g["object"] != obj:
        raise SkillRefused(f"not holding {obj}; grasp it first (holding: {bs.world.welded or 'nothing'})")
    return g


def _release_and_retreat(bs: SimBrainstem, g: dict, up: np.ndarray, R: np.ndarray) -> SkillGen:
    w = bs.world
    placed = w.welded
    w.unweld()
    bs.grasped = None
    # Open only a little wider than the object: a full opening would hit a container's walls.
    yield from gripper(bs, min(rm.FINGER_OPEN, g["opening"] / 2 + 0.006))
    code, why = yield from linear(bs, up, R, FAST_SPEED)
    if code != "arrived":
        return fail(f"{placed} released, but the retreat failed: {why}")
    return ok({"placed": placed, "tcp": w.tcp_pos().tolist()})


def descend(
    bs: SimBrainstem, low: np.ndarray, R: np.ndarray, expect_z: float
) -> Generator[None, None, tuple[str, str]]:
    """Guarded descent to low: quick to 2 cm above where contact is expected, then slow."""
    w = bs.world
    near = np.array([low[0], low[1], max(expect_z + 0.02, low[2])])
    if w.tcp_pos()[2] > near[2] + 0.005:
        code, why = yield from linear(bs, near, R, FAST_SPEED, force_above(bs, CONTACT_FORCE))
        if code != "arrived":
            return code, why
    return (yield from linear(bs, low, R, PLACE_SPEED, force_above(bs, CONTACT_FORCE)))


# ----- skills -----------------------------------------------------------------------------------
def place_on(bs: SimBrainstem, object: str, target: str) -> SkillGen:
    g = _held(bs, object)
    if target == object:
        raise SkillRefused("cannot place an object on itself")
    t = bs.belief(target)
    w = bs.world
    h_off = g["tcp_above_centre"] + w.objects[object].half_size[2]  # tcp height over the held bottom
    # Turn the held object square to the target (cube faces every 90°).
    yaw = _yaw(bs) + _wrap(t["yaw"] - (_yaw(bs) + g["rel_yaw"]), math.pi / 2)
    x, y = t["position"][:2]
    above = _check(np.array([x, y, max(t["top"] + h_off + CLEARANCE, w.tcp_pos()[2])]))
    low = _check(np.array([x, y, t["top"] + h_off - 0.01]))
    q_above = plan(bs, above, yaw)
    R = bs.down(yaw)

    def run() -> SkillGen:
        why = yield from track(bs, q_above, above)
        if why:
            return fail(f"carry to above {target} failed: {why}")
        code, why = yield from descend(bs, low, R, low[2] + 0.01)
        if code == "failed":
            return fail(f"lowering onto {target} failed: {why}")
        if code == "arrived":
            held = "still holding it" if w.welded == object else f"{object} is no longer in the gripper"
            return fail(f"{object} met no support within 1 cm below the top of {target}; {held}")
        return (yield from _release_and_retreat(bs, g, above, R))

    return run()


def place_in(bs: SimBrainstem, object: str, container: str, dx: float, dy: float) -> SkillGen:
    g = _held(bs, object)
    w = bs.world
    if getattr(w.objects[container], "locate", "") != "opening":
        raise SkillRefused(f"{container} is not a container (kind {getattr(w.objects[container], 'kind', '?')})")
    c = bs.belief(container)
    x, y = c["position"][0] + dx, c["position"][1] + dy
    x0, y0, x1, y1 = c["bbox"]
    if not (x0 + 0.01 < x < x1 - 0.01 and y0 + 0.01 < y < y1 - 0.01):
        raise SkillRefused(f"offset ({dx:g}, {dy:g}) m puts the drop point outside the opening of {container}")
    yaw = _yaw(bs)
    # The container's long axis (any clear difference in its sides will do; square: either axis).
    long_c = _long_axis(c, 1.03)
    long_c = c["yaw"] if long_c is None else long_c
    if g["long_axis_rel"] is not None:
        # Line the held object's long axis up with the container's (either way round).
        yaw += _wrap(long_c - (yaw + g["long_axis_rel"]), math.pi)
    elif g["long_axis_rel"] is None:
        # Square it to the container; of the four such yaws, put the fingers across the offset
        # (they open toward the centre and the neighbours, not into the near wall).
        yaw += _wrap(c["yaw"] - (yaw + g["rel_yaw"]), math.pi / 2)
        if math.hypot(dx, dy) > 1e-3:
            across = math.atan2(dy, dx) + math.pi / 2
            yaw = min(
                (yaw + k * math.pi / 2 for k in range(-2, 3)),
                key=lambda a: (round(abs(_wrap(a - across, math.pi)), 3), abs(a - _yaw(bs))),
            )
    h_off = g["tcp_above_centre"] + w.objects[object].half_size[2]
    above = _check(np.array([x, y, max(c["top"] + h_off + CLEARANCE, w.tcp_pos()[2])]))
    low = _check(np.array([x, y, max(c.get("floor", c["top"] - 0.05) + h_off - 0.01, 0.016)]))
    q_above = plan(bs, above, yaw)
    R = bs.down(yaw)

    def run() -> SkillGen:
        why = yield from track(bs, q_above, above)
        if why:
            return fail(f"carry to above {container} failed: {why}")
        code, why = yield from descend(bs, low, R, low[2] + 0.01)
        if code == "failed":
            return fail(f"lowering into {container} failed: {why}")
        return (yield from _release_and_retreat(bs, g, above, R))

    return run()


def push(bs: SimBrainstem, object: str, dx: float, dy: float) -> SkillGen:
    w = bs.world
    if w.welded is not None:
        raise SkillRefused(f"holding {w.welded}; release it before pushing")
    d = math.hypot(dx, dy)
    _in_range("push distance", d, 0.01, 0.30)
    b = bs.belief(object)
    u = np.array([dx, dy]) / d
    ref = np.array(b["position"])
    x0, y0, x1, y1 = b["bbox"]
    # Where the object's near side is, along the push direction, from its located footprint.
    near = min((np.array(cr) - ref[:2]) @ u for cr in ((x0, y0), (x0, y1), (x1, y0), (x1, y1)))
    z = max(ref[2], rm.TABLE_Z + 0.02)
    start = _check(np.array([*(ref[:2] + u * (near - TOOL_RADIUS - 0.03)), z]))
    end = _check(np.array([*(ref[:2] + u * (near - TOOL_RADIUS + d)), z]))
    pre = _check(start + np.array([0.0, 0.0, max(b["top"] + FINGERTIP_BELOW_TCP + CLEARANCE - z, 0.05)]))
    yaw = _yaw(bs)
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
        for goal in (back, back + np.array([0.0, 0.0, 0.06])):
            c2, why2 = yield from linear(bs, goal, R, FAST_SPEED)
            if c2 != "arrived":
                return fail(f"retreat after pushing failed: {why2}")
        return ok({"object": object, "pushed": max(travel, 0.0), "blocked": code == "stopped", "stop": why})

    return run()


def press(bs: SimBrainstem, object: str, depth: float, force: float) -> SkillGen:
    _in_range("depth", depth, 0.0, 0.05)
    _in_range("force", force, 1.0, 40.0, "N")
    w = bs.world
    if w.welded is not None:
        raise SkillRefused(f"holding {w.welded}; release it before pressing")
    b = bs.belief(object)
    x, y = b["position"][:2]
    top = b["top"]
    above = _check(np.array([x, y, top + FINGERTIP_BELOW_TCP + CLEARANCE]))
    bottom = _check(np.array([x, y, top + FINGERTIP_BELOW_TCP - depth]))
    yaw = _yaw(bs)
    q_above = plan(bs, above, yaw)
    R = bs.down(yaw)

    def run() -> SkillGen:
        yield from gripper(bs, rm.FINGER_CLOSED)
        why = yield from track(bs, q_above, above)
        if why:
            return fail(f"approach failed: {why}")
        code, why = yield from linear(bs, bottom, R, 0.04, force_above(bs, force))
        if code == "failed":
            return fail(f"press failed: {why}")
        t0 = w.time
        while w.time - t0 < 0.3:  # dwell at the bottom
            yield
        pressed = top - (w.tcp_pos()[2] - FINGERTIP_BELOW_TCP)
        c2, why2 = yield from linear(bs, above, R, FAST_SPEED)
        if c2 != "arrived":
            return fail(f"retract failed: {why2}")
        return ok(
            {"object": object, "pressed_depth": float(pressed), "stopped_by": "force" if code == "stopped" else "depth"}
        )

    return run()


def insert(bs: SimBrainstem, object: str, depth: float, force: float) -> SkillGen:
    _held(bs, object)
    _in_range("depth", depth, 0.0, 0.10)
    _in_range("force", force, 0.5, 40.0, "N")
    w = bs.world
    start = w.tcp_pos()
    goal = _check(start - [0, 0, depth])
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


def rotate(bs: SimBrainstem, angle: float) -> SkillGen:
    _in_range("angle", angle, -math.pi, math.pi, "rad")
    goal = bs.world.tcp_pos()
    q = plan(bs, goal, _yaw(bs) + angle)

    def run() -> SkillGen:
        why = yield from track(bs, q, goal)
        return fail(why) if why else ok({"yaw": _yaw(bs)})

    return run()


def tilt(bs: SimBrainstem, angle: float) -> SkillGen:
    _in_range("angle", angle, -2.0, 2.0, "rad")
    w = bs.world
    goal, R0 = w.tcp_pos(), w.tcp_mat()
    ax = R0[:, 0] / np.linalg.norm(R0[:, 0])  # about the finger-slide axis, through the tcp
    K = np.array([[0, -ax[2], ax[1]], [ax[2], 0, -ax[0]], [-ax[1], ax[0], 0]])
    R = (np.eye(3) + math.sin(angle) * K + (1 - math.cos(angle)) * K @ K) @ R0
    res = bs.ik.solve(w.arm_q(), goal, R)
    if not res.ok:
        raise SkillRefused(f"tilt of {angle:g} rad is out of reach here ({res.pos_error * 1000:.1f} mm IK error)")

    def run() -> SkillGen:
        why = yield from track(bs, res.q, goal)
        return fail(why) if why else ok({"tilt": angle})

    return run()


_OBJ = Param("object", "object", required=True, description="scene object name")
MANIP_SKILLS = (
    SkillSpec(
        "place_on",
        "Carry the held object above the located target, lower it until it rests on top, release, retreat up.",
        (_OBJ, Param("target", "object", required=True, description="located object to place it on")),
        place_on,
    ),
    SkillSpec(
        "place_in",
        "Carry the held object above the located container's opening, lower it inside, release, retreat up.",
        (
            _OBJ,
            Param("container", "object", required=True, description="located container"),
            Param("dx", "float", 0.0, description="drop point x offset from the opening centre (m)"),
            Param("dy", "float", 0.0, description="drop point y offset from the opening centre (m)"),
        ),
        place_in,
    ),
    SkillSpec(
        "push",
        "Push the located object by (dx, dy) with the closed fingers; stops early if it is blocked.",
        (
            _OBJ,
            Param("dx", "float", 0.0, description="push x (m)"),
            Param("dy", "float", 0.0, description="push y (m)"),
        ),
        push,
    ),
    SkillSpec(
        "press",
        "Press down on the located object (a button) until the depth or the force is reached, then retract.",
        (
            _OBJ,
            Param("depth", "float", 0.015, description="how far below its top to press (m)"),
            Param("force", "float", 15.0, description="stop early at this contact force (N)"),
        ),
        press,
    ),
    SkillSpec(
        "insert",
        "Lower the held object straight down by depth, stopping on contact force; keeps holding it.",
        (
            _OBJ,
            Param("depth", "float", 0.02, description="how far to lower (m)"),
            Param("force", "float", 8.0, description="stop at this contact force (N)"),
        ),
        insert,
    ),
    SkillSpec(
        "rotate",
        "Turn the wrist about the vertical by angle (rad, + counter-clockwise seen from above).",
        (Param("angle", "float", required=True, description="rad"),),
        rotate,
    ),
    SkillSpec(
        "tilt",
        "Tilt the tool about the finger axis by angle (rad) in place, e.g. to pour; move_to levels it again.",
        (Param("angle", "float", required=True, description="rad"),),
        tilt,
    ),
)
