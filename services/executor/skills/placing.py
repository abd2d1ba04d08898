"""Skills that carry the held object to a located target: place it on top, drop it into a container, or bring it
just above the target, turned square to it (a plug over its socket, before insert)."""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from services.executor.skills.arm import Arm
from services.executor.skills.beliefs import Grasp
from services.executor.skills.motions import (
    CLEARANCE,
    CONTACT_FORCE,
    FAST_SPEED,
    check_container,
    descend,
    grip,
    gripper_holds,
    held,
    in_workspace,
    linear,
    lost,
    move_j,
    move_l,
    move_through,
    open_wide_enough,
    plan,
    tcp_over_bottom,
)
from services.executor.skills.registry import OBJECT, SkillGen, fail, in_range, ok, skill
from shared.arm import model as rm
from shared.arm.poses import wrap
from shared.errors import SkillRefused
from shared.params import entity, number

SET_DOWN_GAP = 0.003  # m above the table where place_at lets go
APPROACH_TOL = 0.0005  # an approach ends with the tcp this close to its goal: insertions have ~1.5 mm to spare


def release_and_retreat(arm: Arm, g: Grasp, up: np.ndarray, R: np.ndarray) -> SkillGen:
    placed = g.object
    arm.grasped = None
    yield from grip(arm, open_wide_enough(g))
    why = yield from move_through(arm, R, up)
    if why is not None:
        return fail(f"{placed} released, but the retreat failed: {why}")
    return ok({"placed": placed, "tcp": arm.tcp_pos().tolist()})


def _lower_and_release(
    arm: Arm, g: Grasp, target: str, on_top: bool, xy: Sequence[float], yaw: float, top: float, low_z: float
) -> SkillGen:
    """Carry the held object over xy, clear of `top` (the target's top or rim), turned to yaw; lower it to
    low_z until it meets its support (on_top: the target itself, within the last centimetre), let go and
    retreat up. Planned now (SkillRefused if out of reach)."""
    above = in_workspace(np.array([*xy, max(top + tcp_over_bottom(arm, g) + CLEARANCE, arm.tcp_pos()[2])]))
    low = in_workspace(np.array([*xy, low_z]))
    q_above = plan(arm, above, yaw)
    R = arm.down(yaw)

    def run() -> SkillGen:
        why = yield from move_j(arm, q_above)
        if why:
            return fail(f"carry to above {target} failed: {why}")
        if gone := lost(arm):
            return fail(f"{g.object} is no longer held after the carry to above {target}: {gone}")
        code, why = yield from descend(arm, low, R, low[2] + 0.01)
        if code == "failed":
            return fail(f"lowering {'onto' if on_top else 'into'} {target} failed: {why}")
        if not on_top and (gone := lost(arm)):  # onto a target, "arrived" below says so, with where it went
            return fail(f"{g.object} is no longer held, lowered toward {target}: {gone}")
        if on_top and code == "arrived":
            obj = g.object
            still = (
                "the gripper still reports it between the fingers"
                if gripper_holds(arm)
                else "the gripper no longer reports anything between the fingers"
            )
            return fail(f"{obj} met no support within 1 cm below the top of {target}; {still}")
        return (yield from release_and_retreat(arm, g, above, R))

    return run()


@skill("place_on", OBJECT, entity("target", "located object to place it on"))
def place_on(arm: Arm, object: str, target: str) -> SkillGen:
    """Carry the held object above the located target, lower it until it rests on top, release, retreat up."""
    g = held(arm, object)
    if target == object:
        raise SkillRefused("cannot place an object on itself")
    t = arm.belief(target)
    # Turn the held object square to the target (cube faces every 90°).
    yaw = arm.current_yaw() + wrap(t.yaw - (arm.current_yaw() + g.rel_yaw), math.pi / 2)
    low_z = t.top + tcp_over_bottom(arm, g) - 0.01
    return _lower_and_release(arm, g, target, True, t.position[:2], yaw, t.top, low_z)


@skill(
    "place_in",
    OBJECT,
    entity("container", "located container"),
    number("dx", 0.0, "drop point x offset from the opening centre (m)"),
    number("dy", 0.0, "drop point y offset from the opening centre (m)"),
)
def place_in(arm: Arm, object: str, container: str, dx: float, dy: float) -> SkillGen:
    """Carry the held object above the located container's opening, lower it inside, release, retreat up."""
    g = held(arm, object)
    check_container(container)
    c = arm.belief(container)
    x, y = c.position[0] + dx, c.position[1] + dy
    x0, y0, x1, y1 = c.bbox
    if not (x0 + 0.01 < x < x1 - 0.01 and y0 + 0.01 < y < y1 - 0.01):
        raise SkillRefused(f"offset ({dx:g}, {dy:g}) m puts the drop point outside the opening of {container}")
    yaw = arm.current_yaw()
    # The container's long axis (any clear difference in its sides will do; square: either axis).
    long_c = c.long_axis(1.03)
    long_c = c.yaw if long_c is None else long_c
    if g.long_axis_rel is not None:
        # Line the held object's long axis up with the container's (either way round).
        yaw += wrap(long_c - (yaw + g.long_axis_rel), math.pi)
    else:
        # Square it to the container; of the four such yaws, put the fingers across the offset
        # (they open toward the centre and the neighbours, not into the near wall).
        yaw += wrap(c.yaw - (yaw + g.rel_yaw), math.pi / 2)
        if math.hypot(dx, dy) > 1e-3:
            across = math.atan2(dy, dx) + math.pi / 2
            yaw = min(
                (yaw + k * math.pi / 2 for k in range(-2, 3)),
                key=lambda a: (round(abs(wrap(a - across, math.pi)), 3), abs(a - arm.current_yaw())),
            )
    low_z = max(c.floor_z() + tcp_over_bottom(arm, g) - 0.01, 0.016)
    return _lower_and_release(arm, g, container, False, (x, y), yaw, c.top, low_z)


@skill(
    "place_at",
    OBJECT,
    number("x", description="where to set it down on the table (m, world frame)"),
    number("y", description="where to set it down on the table (m, world frame)"),
)
def place_at(arm: Arm, object: str, x: float, y: float) -> SkillGen:
    """Carry the held object above (x, y), lower it until it rests on the table, release, retreat up: setting
    something down (to free the hand, to clear a spot) without dropping it."""
    g = held(arm, object)
    # Let go just above the table (pressed into it, a tall object tilts in the fingers and topples).
    low_z = rm.TABLE_Z + tcp_over_bottom(arm, g) + SET_DOWN_GAP
    return _lower_and_release(arm, g, "the table", False, (x, y), arm.current_yaw(), rm.TABLE_Z, low_z)


@skill(
    "approach",
    entity("target", "located object to approach"),
    number("height", 0.02, "gap between the held object's bottom and the target's top (m)"),
)
def approach(arm: Arm, target: str, height: float) -> SkillGen:
    """Carry the held object to just above the located target, centred on it and turned square to it (e.g. a plug over
    its socket, before insert).
    """
    in_range("height", height, 0.005, 0.25)
    g = arm.grasped
    if g is None or not gripper_holds(arm):
        raise SkillRefused(f"nothing is held; grasp something before approaching {target} with it")
    obj = g.object
    if target == obj:
        raise SkillRefused(f"cannot approach {target} with itself")
    t = arm.belief(target)
    h_off = tcp_over_bottom(arm, g)
    yaw = arm.current_yaw()
    long_t = t.long_axis()
    if g.long_axis_rel is not None and long_t is not None:
        # Long axis on long axis (either way round): a connector into its socket.
        yaw += wrap(long_t - (yaw + g.long_axis_rel), math.pi)
    else:
        yaw += wrap(t.yaw - (yaw + g.rel_yaw), math.pi / 2)
    R = arm.down(yaw)
    x, y = t.position[:2]
    goal = in_workspace(np.array([x, y, t.top + h_off + height]))
    above = in_workspace(np.array([x, y, max(goal[2], t.top + h_off + CLEARANCE, arm.tcp_pos()[2])]))
    q_above = plan(arm, above, yaw)
    plan(arm, goal, yaw, q_start=q_above)  # refuse now if the end point is out of reach

    def run() -> SkillGen:
        why = yield from move_j(arm, q_above)
        if why:
            return fail(f"carry to above {target} failed: {why}")
        code, why = yield from linear(arm, goal, R, FAST_SPEED, CONTACT_FORCE)
        if code != "arrived":
            return fail(f"lowering {obj} toward {target} failed: {why}")
        # Motions end within 5 mm; an insertion needs the last half millimetre too (a settle that falls short of
        # it is not a failure: insert's own contact stop takes the rest).
        yield from move_l(arm, goal, R, duration=0.2, tolerance=APPROACH_TOL)
        err = float(np.linalg.norm(arm.tcp_pos() - goal))
        return ok({"object": obj, "target": target, "tcp": arm.tcp_pos().tolist(), "error": err})

    return run()
