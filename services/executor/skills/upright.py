"""place_upright: stand a held long object (a pen, grasped across its long axis) on end in a located container.

Planned up front: which end goes down and where the tool points, so that the turn stays within reach, within
the joints' speed limits and with the wrist clear of the table.
"""

from __future__ import annotations

import math

import numpy as np

from services.executor.skills.arm import Arm
from services.executor.skills.motions import (
    CLEARANCE,
    FAST_SPEED,
    FINGERTIP_BELOW_TCP,
    POS_TOL,
    check_container,
    descend,
    grip,
    half_size,
    held,
    in_workspace,
    line_turn,
    linear,
    lowest_link,
    move_through,
    open_wide_enough,
)
from services.executor.skills.registry import OBJECT, SkillGen, fail, ok, skill
from shared.arm import model as rm
from shared.arm.kinematics import JOINT_SPEED_LIMIT
from shared.arm.poses import rotvec, rotvec_of
from shared.arm.workspace import workspace_violation
from shared.errors import SkillRefused
from shared.params import entity

UPRIGHT_TURN_SPEED = 1.2  # rad/s, peak rate at which the tool turns the held object over
UPRIGHT_SPEED_SHARE = 0.8  # of each joint's speed limit the turning path is timed to use at most
PAD_HALF_WIDTH = 0.012  # the fingers' half width across their slide line (robot_model's finger box)
UPRIGHT_LINK_Z = 0.05  # the wrist links' origins (cylinders up to 4.5 cm in radius) stay this high (m)
UPRIGHT_LINKS = ("wrist_1_link", "wrist_2_link", "wrist_3_link", rm.GRIPPER_BODY)


def upright_tool(axis: np.ndarray, d: np.ndarray) -> np.ndarray:
    """Tool rotation turning `axis` (tool frame, across the tool's own z) straight down, tool z along
    the horizontal d."""
    z = np.array([0.0, 0.0, 1.0])
    down = np.array([0.0, 0.0, -1.0])
    A = np.column_stack([axis, z, np.cross(axis, z)])
    B = np.column_stack([down, d, np.cross(down, d)])
    return B @ A.T


def turning_path(
    arm: Arm, q: np.ndarray, p0: np.ndarray, R0: np.ndarray, p1: np.ndarray, turn: np.ndarray, n: int = 20
) -> tuple[float, np.ndarray] | None:
    """IK along line_turn's path (p0 to p1 while the tool turns by the rotation vector `turn`): the time
    it needs for every joint to stay under its share of the speed limit, and the end posture; None if
    a point on it is out of reach."""
    worst = 0.0
    for i in range(1, n + 1):
        s = i / n
        res = arm.ik.solve(q, p0 + s * (p1 - p0), R0 @ rotvec(s * turn))
        if not res.ok:
            return None
        worst = max(worst, float(np.max(np.abs(res.q - q) / JOINT_SPEED_LIMIT)) * n)
        q = res.q
    return 1.875 * worst / UPRIGHT_SPEED_SHARE, q


@skill("place_upright", OBJECT, entity("container", "located container (e.g. a cup)"))
def place_upright(arm: Arm, object: str, container: str) -> SkillGen:
    """Stand the held long object (grasped across its long axis, e.g. a pen) on end in the located container: turn it so
    its long axis points down, lower it end first until it meets the floor, release, back away.
    """
    g = held(arm, object)
    check_container(container)
    if g.long_axis_rel is None:
        raise SkillRefused(f"{object} has no long axis to stand it on (its top face looked about square)")
    c = arm.belief(container)
    hx, hy, hz = half_size(arm, object)
    half_len, thick = max(hx, hy), max(min(hx, hy), hz)
    if 2 * thick > min(c.extent) - 0.01:
        raise SkillRefused(f"{object} ({2 * thick * 100:.1f} cm thick) does not fit the opening of {container}")
    top, floor = c.top, c.floor_z()
    # Held at its middle, its end reaches half_len below the fingers, whose sides must stay over the rim.
    if floor + half_len - PAD_HALF_WIDTH < top:
        raise SkillRefused(
            f"{container} is too deep for {object}: held at its middle, it would meet the rim with the fingers "
            f"{(top - floor - half_len + PAD_HALF_WIDTH) * 100:.1f} cm before its end reached the floor"
        )
    rel, h = g.long_axis_rel, g.tcp_above_centre
    axis = np.array([math.cos(rel), -math.sin(rel), 0.0])  # the long axis in the tool frame (grasp: across z)
    x, y = c.position[:2]
    p, R0 = arm.tcp_pos(), arm.tcp_mat()
    # First straight up, if need be, so the object's end clears the rim while it turns.
    z_turn = max(top + CLEARANCE + half_len, p[2])
    rise = in_workspace(np.array([p[0], p[1], z_turn]))
    res = arm.ik.solve(arm.arm_q(), rise, R0)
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
                R = upright_tool(sign * axis, d)
                turn = rotvec_of(R0.T @ R)
                path = turning_path(arm, q_rise, rise, R0, above, turn) if arm.ik.solve(q_rise, above, R).ok else None
                if path is None:
                    continue
                res = arm.ik.solve(path[1], low, R)
                if res.ok and lowest_link(arm, res.q, UPRIGHT_LINKS) < rm.TABLE_Z + UPRIGHT_LINK_Z:
                    why = (
                        f"turning {object} upright over {container} from this arm posture would bring the wrist "
                        f"within {UPRIGHT_LINK_Z * 100:.0f} cm of the table; start with the tool pointing down"
                    )
                if not res.ok or lowest_link(arm, res.q, UPRIGHT_LINKS) < rm.TABLE_Z + UPRIGHT_LINK_Z:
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
        if arm.tcp_pos()[2] < z_turn - POS_TOL:
            code, why = yield from linear(arm, rise, R0, FAST_SPEED)
            if code != "arrived":
                return fail(f"raising {object} to turn it failed: {why}")
        code, why = yield from line_turn(arm, above, R, duration)
        if code != "arrived":
            return fail(f"turning {object} upright over {container} failed: {why}")
        code, why = yield from descend(arm, low, R, floor + half_len)
        if code == "failed":
            return fail(f"lowering {object} into {container} failed: {why}")
        arm.grasped = None
        yield from grip(arm, open_wide_enough(g))
        # Back off along the tool axis (the object leaves between the fingertips), then up.
        back = arm.tcp_pos() - d * (FINGERTIP_BELOW_TCP + h + thick + 0.01)
        why2 = yield from move_through(arm, R, back, back + np.array([0.0, 0.0, CLEARANCE]))
        if why2 is not None:
            return fail(f"{object} released in {container}, but backing away failed: {why2}")
        return ok({"placed": object, "container": container, "stopped_by": why or "depth", "tcp": arm.tcp_pos()})

    return run()
