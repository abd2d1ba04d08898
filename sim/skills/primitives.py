"""The building blocks skills are made of: motions (IK goal, joint trajectory, guarded straight lines, turns,
the fingers) and the checks many skills share (the workspace, what is held, what is a container).

Motions are generators that yield once per control tick. Contact-driven steps are guarded Cartesian moves:
a straight tcp line with IK every tick that stops as soon as the contact force on the gripper (and the held
object) from the rest of the world passes a threshold.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Generator
from typing import TYPE_CHECKING

import numpy as np

from shared import known_objects
from shared.arm.poses import rotvec, rotvec_of, yaw_of
from shared.arm.workspace import workspace_violation
from shared.known_objects import KnownObject
from sim import robot_model as rm
from sim.beliefs import Grasp
from sim.errors import SkillRefused
from sim.motion import SERVO_LEAD, JointTrajectory

if TYPE_CHECKING:
    from sim.brainstem import SimBrainstem

POS_TOL = 0.005  # tcp within 5 mm of the goal ...
STILL_QVEL = 0.05  # ... and every arm joint slower than this (rad/s) ends a motion
SETTLE_TIMEOUT = 1.5  # s allowed after the trajectory ends before the motion fails
PLACE_SPEED = 0.04  # m/s, guarded descents near contact
FAST_SPEED = 0.2  # m/s, free-space straight moves
CONTACT_FORCE = 2.0  # N: a placed object has touched its support
FINGERTIP_BELOW_TCP = 0.015
CLEARANCE = 0.05  # approach height above whatever is below the held object or the fingertips

Outcome = Generator[None, None, tuple[str, str]]  # a guarded motion: ("arrived" | "stopped" | "failed", why)


# ----- checks ------------------------------------------------------------------------------------
def in_workspace(p: np.ndarray) -> np.ndarray:
    """p, when it is a permitted tcp target; else SkillRefused with the reason."""
    why = workspace_violation(p)
    if why:
        raise SkillRefused(why)
    return p


def current_yaw(bs: SimBrainstem) -> float:
    return yaw_of(bs.world.tcp_mat())


def held(bs: SimBrainstem, obj: str) -> Grasp:
    """The grasp of obj, when the gripper holds it; else SkillRefused."""
    g = bs.grasped
    if g is None or g.object != obj:
        last = f"the last grasp took {g.object}" if g is not None else "nothing has been grasped"
        raise SkillRefused(f"not holding {obj}; grasp it first ({last})")
    opening, _, status = bs.gripper_signals()
    if status != "object_detected":
        raise SkillRefused(
            f"not holding {obj}: the gripper reports nothing between its fingers ({status}, {opening * 100:.1f} cm)"
        )
    return g


def known(name: str) -> KnownObject | None:
    """What the known-objects file says of an object (None: perception does not know it by name)."""
    return known_objects.load().get(name)


def half_size(bs: SimBrainstem, name: str) -> tuple[float, float, float]:
    """An object's half extents standing as it is meant to: the known-objects file's, else what its locate saw
    (its top face, and its top's height above the table)."""
    k = known(name)
    if k is not None:
        return k.half
    b = bs.belief(name)
    return (b.extent[0] / 2, b.extent[1] / 2, max(b.top - rm.TABLE_Z, 0.01) / 2)


def check_container(bs: SimBrainstem, name: str) -> None:
    """SkillRefused unless the object is a known container (perception locates its opening)."""
    k = known(name)
    if k is None or k.locate != "opening":
        what = f"a known {k.kind}" if k is not None else "not a known object"
        raise SkillRefused(f"{name} is not a container ({what})")


def tcp_over_bottom(bs: SimBrainstem, g: Grasp) -> float:
    """How far (m) the tcp is above the bottom of the object it holds."""
    return g.tcp_above_centre + half_size(bs, g.object)[2]


# ----- joint-space motion ------------------------------------------------------------------------
def plan(bs: SimBrainstem, pos: np.ndarray, yaw: float, q_start: np.ndarray | None = None) -> np.ndarray:
    """Joint goal putting the tcp at pos, pointing down with the given yaw; SkillRefused if not."""
    why = workspace_violation(pos)
    if why:
        raise SkillRefused(why)
    res = bs.ik.solve(bs.world.arm_q() if q_start is None else q_start, pos, bs.down(yaw))
    if not res.ok:
        raise SkillRefused(
            f"target ({pos[0]:.3f}, {pos[1]:.3f}, {pos[2]:.3f}) is out of reach: inverse kinematics "
            f"left {res.pos_error * 1000:.1f} mm / {math.degrees(res.rot_error):.1f}° of error"
        )
    return res.q


def track(bs: SimBrainstem, q_goal: np.ndarray, tcp_goal: np.ndarray) -> Generator[None, None, str | None]:
    """Follow a speed-limited joint trajectory; returns None on arrival, else a failure reason."""
    w = bs.world
    traj = JointTrajectory(w.arm_q(), q_goal, w.time)
    while True:
        t = w.time
        err = float(np.linalg.norm(w.tcp_pos() - tcp_goal))
        if t >= traj.t_end and err < POS_TOL and float(np.max(np.abs(w.arm_qvel()))) < STILL_QVEL:
            return None
        if t > traj.t_end + SETTLE_TIMEOUT:
            return f"motion timed out {err * 1000:.1f} mm from its goal"
        # Aim where the trajectory will be when this control period ends (ctrl is held for it).
        bs.command_arm(traj.command(t + bs.control_dt))
        yield


def gripper(bs: SimBrainstem, target: float, max_time: float = 1.0) -> Generator[None, None, None]:
    """Drive the fingers toward target half-opening until they stop moving.

    The simulator's side of a grip (FIELD-NOTES): fingers that stop closing on a loose object both pads squeeze
    weld it to the gripper, so it does not creep out; opening lets go of it. The skills never see this: they
    read the gripper's signals, as a real robot's would.
    """
    w = bs.world
    closing = target < float(w.data.qpos[w.finger_qadr])
    if not closing:
        w.unweld()
    w.data.ctrl[w.grip_act] = target
    t0 = w.time
    while True:
        yield
        moving = abs(float(w.data.qvel[w.finger_vadr]))
        if (w.time - t0 > 0.15 and moving < 0.005) or w.time - t0 > max_time:
            break
    if closing and w.welded is None and bs.gripper_signals()[2] == "object_detected":
        squeezed = w.squeezed()
        if squeezed is not None:
            w.weld(squeezed)


def gripper_holds(bs: SimBrainstem) -> bool:
    """Whether the gripper reports an object between its fingers (gOBJ: stopped by contact while closing)."""
    return bs.gripper_signals()[2] == "object_detected"


def hands_free(bs: SimBrainstem, doing: str) -> None:
    """SkillRefused while the gripper reports an object between its fingers."""
    if gripper_holds(bs):
        opening = bs.gripper_signals()[0]
        what = bs.grasped.object if bs.grasped is not None else "something"
        raise SkillRefused(
            f"the gripper holds {what} (its fingers stopped closing at {opening * 100:.1f} cm); "
            f"release it before {doing}"
        )


# ----- Cartesian motion --------------------------------------------------------------------------
def _min_jerk_line(
    bs: SimBrainstem,
    goal: np.ndarray,
    orientation: Callable[[float], np.ndarray],
    duration: float,
    stop: Callable[[], str | None] | None,
    what: str,
) -> Outcome:
    """Straight tcp line to goal on one min-jerk timing over `duration`, the tool at orientation(s) at path
    fraction s, IK every tick; stop() may end it early (the arm then holds where it is)."""
    w = bs.world
    p0, q = w.tcp_pos(), w.arm_q()
    t0, dt = w.time, bs.control_dt
    while True:
        tau = min(max((w.time + dt - t0) / duration, 0.0), 1.0)
        s = tau**3 * (10 - 15 * tau + 6 * tau**2)
        res = bs.ik.solve(q, p0 + s * (goal - p0), orientation(s))
        if not res.ok:
            bs.hold_arm()
            return ("failed", f"{what} leaves the reachable set at {np.round(p0 + s * (goal - p0), 3).tolist()}")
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


def linear(
    bs: SimBrainstem, goal: np.ndarray, R: np.ndarray, speed: float, stop: Callable[[], str | None] | None = None
) -> Outcome:
    """Straight tcp line to goal with the tool at R (min-jerk timing, peak speed `speed`), IK every tick.

    Returns ("arrived", ""), ("stopped", why) when stop() fired (the arm then holds where it is)
    or ("failed", why).
    """
    duration = max(0.2, 1.875 * float(np.linalg.norm(goal - bs.world.tcp_pos())) / speed)
    return (yield from _min_jerk_line(bs, goal, lambda s: R, duration, stop, "straight path"))


def line_turn(bs: SimBrainstem, goal: np.ndarray, R_goal: np.ndarray, duration: float) -> Outcome:
    """Straight tcp line to goal while the tool turns to R_goal about one fixed axis, both on one
    min-jerk timing over `duration`, IK every tick. Returns ("arrived", "") or ("failed", why)."""
    R0 = bs.world.tcp_mat()
    turn = rotvec_of(R0.T @ R_goal)
    return (yield from _min_jerk_line(bs, goal, lambda s: R0 @ rotvec(s * turn), duration, None, "the turn"))


def move_through(bs: SimBrainstem, R: np.ndarray, *goals: np.ndarray) -> Generator[None, None, str | None]:
    """Free-space straight moves (FAST_SPEED, the tool at R) to each goal in turn; None once all arrived,
    else why one did not."""
    for goal in goals:
        code, why = yield from linear(bs, goal, R, FAST_SPEED)
        if code != "arrived":
            return why
    return None


def force_above(bs: SimBrainstem, limit: float, peak: list[float] | None = None) -> Callable[[], str | None]:
    """A stop condition: the contact force above limit. peak: a one-element list that keeps the largest force read."""

    def stop() -> str | None:
        f = bs.world.external_force()
        if peak is not None:
            peak[0] = max(peak[0], f)
        return f"contact force {f:.1f} N > {limit:g} N" if f > limit else None

    return stop


def descend(bs: SimBrainstem, low: np.ndarray, R: np.ndarray, expect_z: float) -> Outcome:
    """Guarded descent to low: quick to 2 cm above where contact is expected, then slow."""
    w = bs.world
    near = np.array([low[0], low[1], max(expect_z + 0.02, low[2])])
    if w.tcp_pos()[2] > near[2] + 0.005:
        code, why = yield from linear(bs, near, R, FAST_SPEED, force_above(bs, CONTACT_FORCE))
        if code != "arrived":
            return code, why
    return (yield from linear(bs, low, R, PLACE_SPEED, force_above(bs, CONTACT_FORCE)))


# ----- rotations and the arm's kinematics ----------------------------------------------------------
def lowest_link(bs: SimBrainstem, q: np.ndarray, links: tuple[str, ...]) -> float:
    """Height of the lowest of these links' origins at arm posture q (the IK model's kinematics)."""
    return bs.ik.lowest(q, links)


def open_wide_enough(g: Grasp) -> float:
    """Finger target that lets go of the held object: a little wider than it, never fully open (a full
    opening would hit a container's walls)."""
    return min(rm.FINGER_OPEN, g.opening / 2 + 0.006)
