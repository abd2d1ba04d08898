"""Skills that tip the tool over: tilt it in place, and pour the held vessel into a located container (the pour
is planned first: where to hold it, in which direction, with the wrist clear of the table over the whole tilt)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from services.executor.skills.arm import Arm
from services.executor.skills.beliefs import Belief, Grasp
from services.executor.skills.motions import (
    FAST_SPEED,
    check_container,
    half_size,
    held,
    hold,
    line_turn,
    linear,
    lowest_link,
    move_j,
    plan,
)
from services.executor.skills.registry import OBJECT, SkillGen, fail, in_range, ok, skill
from shared.arm import model as rm
from shared.arm.kinematics import JOINT_SPEED_LIMIT
from shared.arm.poses import rotvec
from shared.arm.workspace import workspace_violation
from shared.errors import SkillRefused
from shared.params import entity, number

POUR_CLEARANCE = 0.025  # the tilted vessel's lowest corner stays this far above the container's rim (m)
POUR_AIM = 0.02  # the lip stops this short of the opening's centre: what runs out carries on forward (m)
POUR_TURN_SPEED = 1.0  # rad/s, mean turn rate of the tilt
POUR_DWELL = 1.5  # s held at full tilt, for the last of the contents to run out
POUR_DIRECTIONS = 8  # pour directions tried, every 45°
POUR_RISES = (0.0, 0.03, 0.06)  # how much higher the pour may start, to keep the tilted wrist off the table (m)
LINK_MIN_Z = 0.065  # the tilted wrist's links (origins; the thickest is 4.5 cm in radius) stay this high (m)
WRIST_LINKS = ("forearm_link", "wrist_1_link", "wrist_2_link", "wrist_3_link", rm.GRIPPER_BODY)


@skill("tilt", number("angle", description="rad"))
def tilt(arm: Arm, angle: float) -> SkillGen:
    """Tilt the tool about the finger axis by angle (rad) in place, e.g. to pour; move_to levels it again."""
    in_range("angle", angle, -2.0, 2.0, "rad")
    goal, R0 = arm.tcp_pos(), arm.tcp_mat()
    ax = R0[:, 0] / np.linalg.norm(R0[:, 0])  # about the finger-slide axis, through the tcp
    R = rotvec(ax * angle) @ R0
    res = arm.ik.solve(arm.arm_q(), goal, R)
    if not res.ok:
        raise SkillRefused(f"tilt of {angle:g} rad is out of reach here ({res.pos_error * 1000:.1f} mm IK error)")

    def run() -> SkillGen:
        why = yield from move_j(arm, res.q)
        return fail(why) if why else ok({"tilt": angle})

    return run()


@dataclass(frozen=True)
class PourPlan:
    """Where to hold the vessel for a pour toward tool y at one yaw, and what the tilt costs there."""

    p: np.ndarray  # tcp position, held through the tilt
    yaw: float
    R0: np.ndarray  # the tool level, before and after the tilt
    u: np.ndarray  # the pour direction (world)
    travel: float  # largest joint excursion over the tilt (rad)
    rise: float  # how much higher than the lowest pour height it starts (m)
    cost: float  # joint motion to get there and tilt (rad)


def pour_plan(arm: Arm, g: Grasp, half: tuple, c: Belief, angle: float, yaw: float) -> PourPlan | str:
    """Where to hold the vessel to pour toward tool y at this yaw, and the IK along the tilt; else why not."""
    R0 = arm.down(yaw)
    u = R0[:, 1]  # a turn about the finger axis (x) by +angle tips the vessel's opening toward tool y
    rel = g.rel_yaw
    e = abs(math.sin(rel)) * half[0] + abs(math.cos(rel)) * half[1]  # the vessel's half extent along u
    top = half[2] - g.tcp_above_centre  # its rim above the tcp
    # Lowest corner of the vessel's (u, z) outline relative to the tcp, over the whole tilt.
    low = min(
        -pu * math.sin(a) + pz * math.cos(a)
        for a in np.linspace(0.0, angle, 10)
        for pu in (-e, e)
        for pz in (top, top - 2 * half[2])
    )
    lip = e * math.cos(angle) + top * math.sin(angle)  # the lip's reach along u at full tilt
    xy = np.array(c.position[:2]) - (POUR_AIM + lip) * u[:2]
    why = "inverse kinematics fails along the tilt"
    # Past a right angle the wrist dips below the tcp: pour from higher up if it would come near the table.
    for rise in POUR_RISES:
        p = np.array([*xy, c.top + POUR_CLEARANCE - low + rise])
        bad = workspace_violation(p)
        if bad:
            return bad
        res = arm.ik.solve(arm.arm_q(), p, R0)
        if not res.ok:
            return why
        q0 = q = res.q
        for a in np.linspace(0.0, angle, 9)[1:]:
            R = rotvec(R0[:, 0] * a) @ R0
            res = arm.ik.solve(q, p, R)
            if not res.ok or float(np.max(np.abs(res.q - q))) > 0.6:
                return why
            if lowest_link(arm, res.q, WRIST_LINKS) < rm.TABLE_Z + LINK_MIN_Z:
                why = f"the wrist would come within {LINK_MIN_Z * 100:.1f} cm of the table"
                break
            q = res.q
        else:
            travel = float(np.max(np.abs(q - q0)))
            cost = float(np.max(np.abs(q0 - arm.arm_q()))) + travel
            return PourPlan(p, yaw, R0, u, travel, rise, cost)
    return why


@skill(
    "pour",
    OBJECT,
    entity("target", "located container to pour into"),
    number("angle", 1.9, "tilt from level (rad, 1.0 to 2.2; past 1.57 it empties)"),
)
def pour(arm: Arm, object: str, target: str, angle: float) -> SkillGen:
    """Carry the held vessel beside the located container, tilt it by angle (rad) so its contents run out over the lip
    into the opening, hold, and level it again; keeps holding it.
    """
    g = held(arm, object)
    in_range("angle", angle, 1.0, 2.2, "rad")
    if target == object:
        raise SkillRefused(f"cannot pour {object} into itself")
    check_container(target)
    c = arm.belief(target)
    half = half_size(arm, object)
    # Of the pour directions every 45°, the reachable one from lowest down that moves the arm least.
    yaws = [arm.current_yaw() + k * 2 * math.pi / POUR_DIRECTIONS for k in range(POUR_DIRECTIONS)]
    found = [pour_plan(arm, g, half, c, angle, yaw) for yaw in yaws]
    plans = [pl for pl in found if isinstance(pl, PourPlan)]
    if not plans:
        whys = sorted({pl for pl in found if isinstance(pl, str)})
        raise SkillRefused(f"no pour of {object} by {angle:g} rad over {target} is within reach: {'; '.join(whys)}")
    pl = min(plans, key=lambda x: (x.rise, x.cost))
    p, R0 = pl.p, pl.R0
    via = np.array([p[0], p[1], max(p[2], arm.tcp_pos()[2])])
    q_via = plan(arm, via, pl.yaw)
    # As fast as the joints allow, and the tilt no faster than POUR_TURN_SPEED on average.
    back = max(1.0, 1.875 * pl.travel / (0.9 * float(np.min(JOINT_SPEED_LIMIT))))
    forth = max(back, 1.875 * angle / POUR_TURN_SPEED)

    def run() -> SkillGen:
        why = yield from move_j(arm, q_via)
        if why:
            return fail(f"carry to beside {target} failed: {why}")
        if via[2] > p[2] + 1e-3:
            code, why = yield from linear(arm, p, R0, FAST_SPEED)
            if code != "arrived":
                return fail(f"lowering {object} to the pour height failed: {why}")
        code, why = yield from line_turn(arm, p, rotvec(R0[:, 0] * angle) @ R0, forth)
        if code != "arrived":
            return fail(f"tilting {object} over {target} failed: {why}")
        yield from hold(arm, POUR_DWELL)
        code, why = yield from line_turn(arm, p, R0, back)
        if code != "arrived":
            return fail(f"levelling {object} after the pour failed: {why}")
        data = {"object": object, "target": target, "angle": angle, "direction": pl.u[:2], "tcp": arm.tcp_pos()}
        return ok(data)

    return run()
