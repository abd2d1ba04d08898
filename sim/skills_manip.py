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
    R = _rotvec(ax * angle) @ R0
    res = bs.ik.solve(w.arm_q(), goal, R)
    if not res.ok:
        raise SkillRefused(f"tilt of {angle:g} rad is out of reach here ({res.pos_error * 1000:.1f} mm IK error)")

    def run() -> SkillGen:
        why = yield from track(bs, res.q, goal)
        return fail(why) if why else ok({"tilt": angle})

    return run()


APPROACH_TOL = 0.0005  # an approach ends with the tcp this close to its goal: insertions have ~1.5 mm to spare


def approach(bs: SimBrainstem, target: str, height: float) -> SkillGen:
    _in_range("height", height, 0.005, 0.25)
    w = bs.world
    g = bs.grasped
    if w.welded is None or g is None:
        raise SkillRefused(f"nothing is held; grasp something before approaching {target} with it")
    held = g["object"]
    if target == held:
        raise SkillRefused(f"cannot approach {target} with itself")
    t = bs.belief(target)
    h_off = g["tcp_above_centre"] + w.objects[held].half_size[2]  # tcp height over the held bottom
    yaw = _yaw(bs)
    long_t = _long_axis(t)
    if g["long_axis_rel"] is not None and long_t is not None:
        # Long axis on long axis (either way round): a connector into its socket.
        yaw += _wrap(long_t - (yaw + g["long_axis_rel"]), math.pi)
    else:
        yaw += _wrap(t["yaw"] - (yaw + g["rel_yaw"]), math.pi / 2)
    R = bs.down(yaw)
    # Where the held object sits along the finger line, from the finger joints: the mirrored fingers
    # give a little under the clamp (~0.6 mm), so it is not quite the tcp.
    between = float(w.data.qpos[w.finger_qadr] - w.data.qpos[w.finger_qadr_r]) / 2
    x, y = np.array(t["position"][:2]) - R[:2, 0] * between
    goal = _check(np.array([x, y, t["top"] + h_off + height]))
    above = _check(np.array([x, y, max(goal[2], t["top"] + h_off + CLEARANCE, w.tcp_pos()[2])]))
    q_above = plan(bs, above, yaw)
    plan(bs, goal, yaw, q_start=q_above)  # refuse now if the end point is out of reach

    def run() -> SkillGen:
        why = yield from track(bs, q_above, above)
        if why:
            return fail(f"carry to above {target} failed: {why}")
        code, why = yield from linear(bs, goal, R, FAST_SPEED, force_above(bs, CONTACT_FORCE))
        if code != "arrived":
            return fail(f"lowering {held} toward {target} failed: {why}")
        # Motions end within POS_TOL; an insertion needs the last half millimetre too.
        t0 = w.time
        while w.time - t0 < SETTLE_TIMEOUT:
            err = float(np.linalg.norm(w.tcp_pos() - goal))
            if err < APPROACH_TOL and float(np.max(np.abs(w.arm_qvel()))) < 0.2 * STILL_QVEL:
                break
            yield
        err = float(np.linalg.norm(w.tcp_pos() - goal))
        return ok({"object": held, "target": target, "tcp": w.tcp_pos().tolist(), "error": err, "between": between})

    return run()


# ----- pour ------------------------------------------------------------------------------------
from sim.motion import JOINT_SPEED_LIMIT  # noqa: E402

POUR_CLEARANCE = 0.025  # the tilted vessel's lowest corner stays this far above the container's rim (m)
POUR_AIM = 0.02  # the lip stops this short of the opening's centre: what runs out carries on forward (m)
POUR_TURN_SPEED = 1.0  # rad/s, mean turn rate of the tilt
POUR_DWELL = 1.5  # s held at full tilt, for the last of the contents to run out
POUR_DIRECTIONS = 8  # pour directions tried, every 45°
POUR_RISES = (0.0, 0.03, 0.06)  # how much higher the pour may start, to keep the tilted wrist off the table (m)
LINK_MIN_Z = 0.065  # the tilted wrist's links (origins; the thickest is 4.5 cm in radius) stay this high (m)
_WRIST_LINKS = ("forearm_link", "wrist_1_link", "wrist_2_link", "wrist_3_link", rm.GRIPPER_BODY)


def _lowest_link(bs: SimBrainstem, q: np.ndarray, links: tuple[str, ...] = _WRIST_LINKS) -> float:
    """Height of the lowest of these links' origins at arm posture q (the IK model's kinematics)."""
    bs.ik.fk(q)
    m, xpos = bs.ik.model, bs.ik.cfg.data.xpos
    return float(min(xpos[m.body(b).id][2] for b in links))


def _pour_plan(bs: SimBrainstem, g: dict, half: tuple, c: dict, angle: float, yaw: float) -> dict | str:
    """Where to hold the vessel to pour toward tool y at this yaw, and the IK along the tilt; else why not."""
    R0 = bs.down(yaw)
    u = R0[:, 1]  # a turn about the finger axis (x) by +angle tips the vessel's opening toward tool y
    rel = g["rel_yaw"]
    e = abs(math.sin(rel)) * half[0] + abs(math.cos(rel)) * half[1]  # the vessel's half extent along u
    top = half[2] - g["tcp_above_centre"]  # its rim above the tcp
    # Lowest corner of the vessel's (u, z) outline relative to the tcp, over the whole tilt.
    low = min(
        -pu * math.sin(a) + pz * math.cos(a)
        for a in np.linspace(0.0, angle, 10)
        for pu in (-e, e)
        for pz in (top, top - 2 * half[2])
    )
    lip = e * math.cos(angle) + top * math.sin(angle)  # the lip's reach along u at full tilt
    xy = np.array(c["position"][:2]) - (POUR_AIM + lip) * u[:2]
    why = "inverse kinematics fails along the tilt"
    # Past a right angle the wrist dips below the tcp: pour from higher up if it would come near the table.
    for rise in POUR_RISES:
        p = np.array([*xy, c["top"] + POUR_CLEARANCE - low + rise])
        bad = workspace_violation(p)
        if bad:
            return bad
        res = bs.ik.solve(bs.world.arm_q(), p, R0)
        if not res.ok:
            return why
        q0 = q = res.q
        for a in np.linspace(0.0, angle, 9)[1:]:
            R = _rotvec(R0[:, 0] * a) @ R0
            res = bs.ik.solve(q, p, R)
            if not res.ok or float(np.max(np.abs(res.q - q))) > 0.6:
                return why
            if _lowest_link(bs, res.q) < rm.TABLE_Z + LINK_MIN_Z:
                why = f"the wrist would come within {LINK_MIN_Z * 100:.1f} cm of the table"
                break
            q = res.q
        else:
            travel = float(np.max(np.abs(q - q0)))
            cost = float(np.max(np.abs(q0 - bs.world.arm_q()))) + travel
            return {"p": p, "yaw": yaw, "R0": R0, "u": u, "travel": travel, "rise": rise, "cost": cost}
    return why


def pour(bs: SimBrainstem, object: str, target: str, angle: float) -> SkillGen:
    g = _held(bs, object)
    _in_range("angle", angle, 1.0, 2.2, "rad")
    if target == object:
        raise SkillRefused(f"cannot pour {object} into itself")
    w = bs.world
    if getattr(w.objects[target], "locate", "") != "opening":
        raise SkillRefused(f"{target} is not a container (kind {getattr(w.objects[target], 'kind', '?')})")
    c = bs.belief(target)
    half = w.objects[object].half_size
    # Of the pour directions every 45°, the reachable one from lowest down that moves the arm least.
    yaws = [_yaw(bs) + k * 2 * math.pi / POUR_DIRECTIONS for k in range(POUR_DIRECTIONS)]
    found = [_pour_plan(bs, g, half, c, angle, yaw) for yaw in yaws]
    plans = [pl for pl in found if isinstance(pl, dict)]
    if not plans:
        whys = sorted({pl for pl in found if isinstance(pl, str)})
        raise SkillRefused(f"no pour of {object} by {angle:g} rad over {target} is within reach: {'; '.join(whys)}")
    pl = min(plans, key=lambda x: (x["rise"], x["cost"]))
    p, R0 = pl["p"], pl["R0"]
    via = np.array([p[0], p[1], max(p[2], w.tcp_pos()[2])])
    q_via = plan(bs, via, pl["yaw"])
    # As fast as the joints allow, and the tilt no faster than POUR_TURN_SPEED on average.
    back = max(1.0, 1.875 * pl["travel"] / (0.9 * float(np.min(JOINT_SPEED_LIMIT))))
    forth = max(back, 1.875 * angle / POUR_TURN_SPEED)

    def run() -> SkillGen:
        why = yield from track(bs, q_via, via)
        if why:
            return fail(f"carry to beside {target} failed: {why}")
        if via[2] > p[2] + 1e-3:
            code, why = yield from linear(bs, p, R0, FAST_SPEED)
            if code != "arrived":
                return fail(f"lowering {object} to the pour height failed: {why}")
        code, why = yield from line_turn(bs, p, _rotvec(R0[:, 0] * angle) @ R0, forth)
        if code != "arrived":
            return fail(f"tilting {object} over {target} failed: {why}")
        t0 = w.time
        while w.time - t0 < POUR_DWELL:
            yield
        code, why = yield from line_turn(bs, p, R0, back)
        if code != "arrived":
            return fail(f"levelling {object} after the pour failed: {why}")
        data = {"object": object, "target": target, "angle": angle, "direction": pl["u"][:2], "tcp": w.tcp_pos()}
        return ok(data)

    return run()


# ----- standing a held long object upright ------------------------------------------------------
from sim.motion import JOINT_SPEED_LIMIT as _JOINT_LIMIT  # noqa: E402

UPRIGHT_TURN_SPEED = 1.2  # rad/s, peak rate at which the tool turns the held object over
UPRIGHT_SPEED_SHARE = 0.8  # of each joint's speed limit the turning path is timed to use at most
PAD_HALF_WIDTH = 0.012  # the fingers' half width across their slide line (robot_model's finger box)
UPRIGHT_LINK_Z = 0.05  # the wrist links' origins (cylinders up to 4.5 cm in radius) stay this high (m)
_UPRIGHT_LINKS = ("wrist_1_link", "wrist_2_link", "wrist_3_link", rm.GRIPPER_BODY)


def _rotvec(v: np.ndarray) -> np.ndarray:
    """Rotation matrix of the rotation vector v (Rodrigues)."""
    a = float(np.linalg.norm(v))
    if a < 1e-9:
        return np.eye(3)
    k = v / a
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + math.sin(a) * K + (1 - math.cos(a)) * K @ K


def _rotvec_of(R: np.ndarray) -> np.ndarray:
    """Rotation vector of the rotation matrix R."""
    a = math.acos(max(-1.0, min(1.0, (float(np.trace(R)) - 1) / 2)))
    if a < 1e-9:
        return np.zeros(3)
    if a > math.pi - 1e-3:  # about a half turn: the axis from the symmetric part
        M = (R + np.eye(3)) / 2
        i = int(np.argmax(np.diag(M)))
        return a * M[:, i] / math.sqrt(M[i, i])
    v = np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]])
    return a * v / (2 * math.sin(a))


def _upright_tool(axis: np.ndarray, d: np.ndarray) -> np.ndarray:
    """Tool rotation turning `axis` (tool frame, across the tool's own z) straight down, tool z along
    the horizontal d."""
    z = np.array([0.0, 0.0, 1.0])
    down = np.array([0.0, 0.0, -1.0])
    A = np.column_stack([axis, z, np.cross(axis, z)])
    B = np.column_stack([down, d, np.cross(down, d)])
    return B @ A.T


def _turning_path(
    bs: SimBrainstem, q: np.ndarray, p0: np.ndarray, R0: np.ndarray, p1: np.ndarray, turn: np.ndarray, n: int = 20
) -> tuple[float, np.ndarray] | None:
    """IK along line_turn's path (p0 to p1 while the tool turns by the rotation vector `turn`): the time
    it needs for every joint to stay under its share of the speed limit, and the end posture; None if
    a point on it is out of reach."""
    worst = 0.0
    for i in range(1, n + 1):
        s = i / n
        res = bs.ik.solve(q, p0 + s * (p1 - p0), R0 @ _rotvec(s * turn))
        if not res.ok:
            return None
        worst = max(worst, float(np.max(np.abs(res.q - q) / _JOINT_LIMIT)) * n)
        q = res.q
    return 1.875 * worst / UPRIGHT_SPEED_SHARE, q


def line_turn(
    bs: SimBrainstem, goal: np.ndarray, R_goal: np.ndarray, duration: float
) -> Generator[None, None, tuple[str, str]]:
    """Straight tcp line to goal while the tool turns to R_goal about one fixed axis, both on one
    min-jerk timing over `duration`, IK every tick. Returns ("arrived", "") or ("failed", why)."""
    w = bs.world
    p0, R0, q = w.tcp_pos(), w.tcp_mat(), w.arm_q()
    turn = _rotvec_of(R0.T @ R_goal)
    t0, dt = w.time, bs.control_dt
    while True:
        tau = min(max((w.time + dt - t0) / duration, 0.0), 1.0)
        s = tau**3 * (10 - 15 * tau + 6 * tau**2)
        res = bs.ik.solve(q, p0 + s * (goal - p0), R0 @ _rotvec(s * turn))
        if not res.ok:
            bs.hold_arm()
            return ("failed", f"the turn leaves the reachable set at {np.round(p0 + s * (goal - p0), 3).tolist()}")
        bs.command_arm(res.q + SERVO_LEAD * (res.q - q) / dt)
        q = res.q
        yield
        if w.time >= t0 + duration:
            err = float(np.linalg.norm(w.tcp_pos() - goal))
            if err < POS_TOL and float(np.max(np.abs(w.arm_qvel()))) < STILL_QVEL:
                return ("arrived", "")
            if w.time > t0 + duration + SETTLE_TIMEOUT:
                return ("failed", f"motion timed out {err * 1000:.1f} mm from its goal")


def place_upright(bs: SimBrainstem, object: str, container: str) -> SkillGen:
    g = _held(bs, object)
    w = bs.world
    if getattr(w.objects[container], "locate", "") != "opening":
        raise SkillRefused(f"{container} is not a container (kind {getattr(w.objects[container], 'kind', '?')})")
    if g["long_axis_rel"] is None:
        raise SkillRefused(f"{object} has no long axis to stand it on (its top face looked about square)")
    c = bs.belief(container)
    hx, hy, hz = w.objects[object].half_size
    half_len, thick = max(hx, hy), max(min(hx, hy), hz)
    if 2 * thick > min(c["extent"]) - 0.01:
        raise SkillRefused(f"{object} ({2 * thick * 100:.1f} cm thick) does not fit the opening of {container}")
    top, floor = c["top"], c.get("floor", c["top"] - 0.05)
    # Held at its middle, its end reaches half_len below the fingers, whose sides must stay over the rim.
    if floor + half_len - PAD_HALF_WIDTH < top:
        raise SkillRefused(
            f"{container} is too deep for {object}: held at its middle, it would meet the rim with the fingers "
            f"{(top - floor - half_len + PAD_HALF_WIDTH) * 100:.1f} cm before its end reached the floor"
        )
    rel, h = g["long_axis_rel"], g["tcp_above_centre"]
    axis = np.array([math.cos(rel), -math.sin(rel), 0.0])  # the long axis in the tool frame (grasp: across z)
    x, y = c["position"][:2]
    p, R0 = w.tcp_pos(), w.tcp_mat()
    # First straight up, if need be, so the object's end clears the rim while it turns.
    z_turn = max(top + CLEARANCE + half_len, p[2])
    rise = _check(np.array([p[0], p[1], z_turn]))
    res = bs.ik.solve(w.arm_q(), rise, R0)
    if not res.ok:
        raise SkillRefused(f"cannot raise {object} to {z_turn:.3f} m to turn it: out of reach")
    q_rise = res.q
    # Which end goes down and where the tool points (horizontal): across the arm's reach first (the wrist
    # turns least there), then the diagonals, then along it. Of the first group that has any, the
    # reachable turn that takes least time, with the wrist clear of the table at the bottom.
    why = f"no tool pose over {container} turns {object} upright within reach"
    chosen = None
    for group in ((2, 6), (1, 3, 5, 7), (0, 4)):
        cands = []
        for k in group:
            a = math.atan2(y, x) + k * math.pi / 4
            d = np.array([math.cos(a), math.sin(a), 0.0])
            above = np.array([x, y, z_turn]) - h * d  # the object's centre is h out along the tool axis
            low = np.array([x, y, floor - 0.01 + half_len]) - h * d
            bad = workspace_violation(above) or workspace_violation(low)
            if bad:
                why = bad
                continue
            for sign in (1.0, -1.0):
                R = _upright_tool(sign * axis, d)
                turn = _rotvec_of(R0.T @ R)
                path = _turning_path(bs, q_rise, rise, R0, above, turn) if bs.ik.solve(q_rise, above, R).ok else None
                if path is None:
                    continue
                res = bs.ik.solve(path[1], low, R)
                if res.ok and _lowest_link(bs, res.q, _UPRIGHT_LINKS) < rm.TABLE_Z + UPRIGHT_LINK_Z:
                    why = (
                        f"turning {object} upright over {container} from this arm posture would bring the wrist "
                        f"within {UPRIGHT_LINK_Z * 100:.0f} cm of the table; start with the tool pointing down"
                    )
                if not res.ok or _lowest_link(bs, res.q, _UPRIGHT_LINKS) < rm.TABLE_Z + UPRIGHT_LINK_Z:
                    continue
                dist, angle = float(np.linalg.norm(above - rise)), float(np.linalg.norm(turn))
                t = max(0.2, path[0], 1.875 * dist / FAST_SPEED, 1.875 * angle / UPRIGHT_TURN_SPEED)
                cands.append((t, d, R, above, low))
        if cands:
            chosen = min(cands, key=lambda cand: cand[0])
            break
    if chosen is None:
        raise SkillRefused(why)
    duration, d, R, above, low = chosen

    def run() -> SkillGen:
        if w.tcp_pos()[2] < z_turn - POS_TOL:
            code, why = yield from linear(bs, rise, R0, FAST_SPEED)
            if code != "arrived":
                return fail(f"raising {object} to turn it failed: {why}")
        code, why = yield from line_turn(bs, above, R, duration)
        if code != "arrived":
            return fail(f"turning {object} upright over {container} failed: {why}")
        code, why = yield from descend(bs, low, R, floor + half_len)
        if code == "failed":
            return fail(f"lowering {object} into {container} failed: {why}")
        w.unweld()
        bs.grasped = None
        yield from gripper(bs, min(rm.FINGER_OPEN, g["opening"] / 2 + 0.006))
        # Back off along the tool axis (the object leaves between the fingertips), then up.
        back = w.tcp_pos() - d * (FINGERTIP_BELOW_TCP + h + thick + 0.01)
        for goal in (back, back + np.array([0.0, 0.0, CLEARANCE])):
            c2, why2 = yield from linear(bs, goal, R, FAST_SPEED)
            if c2 != "arrived":
                return fail(f"{object} released in {container}, but backing away failed: {why2}")
        return ok({"placed": object, "container": container, "stopped_by": why or "depth", "tcp": w.tcp_pos()})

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
    SkillSpec(
        "approach",
        "Carry the held object to just above the located target, centred on it and turned square to it "
        "(e.g. a plug over its socket, before insert).",
        (
            Param("target", "object", required=True, description="located object to approach"),
            Param("height", "float", 0.02, description="gap between the held object's bottom and the target's top (m)"),
        ),
        approach,
    ),
    SkillSpec(
        "pour",
        "Carry the held vessel beside the located container, tilt it by angle (rad) so its contents run out "
        "over the lip into the opening, hold, and level it again; keeps holding it.",
        (
            _OBJ,
            Param("target", "object", required=True, description="located container to pour into"),
            Param("angle", "float", 1.9, description="tilt from level (rad, 1.0 to 2.2; past 1.57 it empties)"),
        ),
        pour,
    ),
    SkillSpec(
        "place_upright",
        "Stand the held long object (grasped across its long axis, e.g. a pen) on end in the located "
        "container: turn it so its long axis points down, lower it end first until it meets the floor, "
        "release, back away.",
        (_OBJ, Param("container", "object", required=True, description="located container (e.g. a cup)")),
        place_upright,
    ),
)
