"""The simulated controller: the arm and gripper primitives of shared.messages.arm, run on SimBrainstem.

What a UR controller and a 2F-85 do themselves: joint trajectories, straight tool lines with the controller's
own inverse kinematics every tick, a stop on the wrist's force, a pressing force, the fingers. Each primitive
is a generator that yields once per control tick and returns its Outcome; it reads only what the real
controller measures (joints, the tool pose, the wrist force, the finger joint) and says why it failed in those
terms.
"""

from __future__ import annotations

from collections.abc import Callable, Generator
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from shared.arm.kinematics import JOINT_SPEED_LIMIT
from shared.arm.poses import rotvec, rotvec_of
from shared.messages.arm import ForceMode, Gripper, Hold, MoveJ, MoveL, SpeedL
from sim.motion import SERVO_LEAD, JointTrajectory

if TYPE_CHECKING:
    from shared.messages.arm import Primitive
    from sim.brainstem import SimBrainstem

POS_TOL = 0.005  # a joint move ends with the tcp within 5 mm of where its goal puts it ...
STILL_QVEL = 0.05  # ... and every arm joint slower than this (rad/s)
SETTLE_TIMEOUT = 1.5  # s allowed after the trajectory ends before the motion fails
FORCE_GAIN = 0.004  # m/s per N of force error in force mode


@dataclass(frozen=True)
class Outcome:
    """How a primitive ended: "arrived", "stopped" (its stop condition) or "failed"; why; the peak wrist force."""

    status: str
    reason: str = ""
    peak_force: float = 0.0


Run = Generator[None, None, Outcome]


def run(bs: SimBrainstem, p: Primitive) -> Run:
    """The generator that runs primitive p; returns its Outcome."""
    if isinstance(p, MoveJ):
        return move_j(bs, np.array(p.q), None if p.speed >= 1.0 else p.speed * JOINT_SPEED_LIMIT)
    if isinstance(p, MoveL):
        return move_l(
            bs, np.array(p.position), rotvec(np.array(p.rotvec)), p.speed, p.duration, p.tolerance, p.stop_force
        )
    if isinstance(p, SpeedL):
        return speed_l(bs, np.array(p.velocity), p.seconds, p.stop_force)
    if isinstance(p, ForceMode):
        return force_mode(bs, p)
    if isinstance(p, Hold):
        return hold(bs, p.seconds)
    if isinstance(p, Gripper):
        return gripper(bs, p.opening / 2, p.max_seconds)
    return _instant(bs, p.kind)


def _instant(bs: SimBrainstem, kind: str) -> Run:
    if kind == "stop":
        bs.hold_arm()
    return Outcome("arrived")  # gripper_activate: the simulated gripper is always active
    yield  # unreachable: a generator that finishes at once


def move_j(bs: SimBrainstem, q_goal: np.ndarray, speed: np.ndarray | None = None) -> Run:
    """Follow a speed-limited joint trajectory to q_goal."""
    w = bs.world
    tcp_goal, _ = bs.ik.fk(q_goal)
    traj = JointTrajectory(w.arm_q(), q_goal, w.time, speed)
    while True:
        t = w.time
        err = float(np.linalg.norm(w.tcp_pos() - tcp_goal))
        if t >= traj.t_end and err < POS_TOL and float(np.max(np.abs(w.arm_qvel()))) < STILL_QVEL:
            return Outcome("arrived")
        if t > traj.t_end + SETTLE_TIMEOUT:
            return Outcome("failed", f"motion timed out {err * 1000:.1f} mm from its goal")
        # Aim where the trajectory will be when this control period ends (ctrl is held for it).
        bs.command_arm(traj.command(t + bs.control_dt))
        yield


def _force_stop(bs: SimBrainstem, limit: float | None, peak: list[float]) -> Callable[[], str | None]:
    def stop() -> str | None:
        f = bs.world.external_force()
        peak[0] = max(peak[0], f)
        return f"contact force {f:.1f} N > {limit:g} N" if limit is not None and f > limit else None

    return stop


def _servo(
    bs: SimBrainstem,
    q: np.ndarray,
    p: np.ndarray,
    R: np.ndarray,
    stop: Callable[[], str | None],
    peak: list[float],
    what: str,
) -> Generator[None, None, np.ndarray | Outcome]:
    """One tick of a tool path: IK to (p, R) from q, commanded a little ahead (SERVO_LEAD), then the force stop.
    The new joints, or how the path ended ("failed" out of reach, "stopped" on the force; the arm then holds)."""
    res = bs.ik.solve(q, p, R)
    if not res.ok:
        bs.hold_arm()
        return Outcome("failed", f"{what} leaves the reachable set at {np.round(p, 3).tolist()}", peak[0])
    bs.command_arm(res.q + SERVO_LEAD * (res.q - q) / bs.control_dt)
    yield
    why = stop()
    if why:
        bs.hold_arm()
        return Outcome("stopped", why, peak[0])
    return res.q


def move_l(
    bs: SimBrainstem,
    goal: np.ndarray,
    R_goal: np.ndarray,
    speed: float,
    duration: float | None = None,
    tolerance: float = POS_TOL,
    stop_force: float | None = None,
) -> Run:
    """Straight tcp line to goal while the tool turns to R_goal about one fixed axis, both on one min-jerk timing
    (over `duration`, else timed for peak speed `speed`), IK every tick; a wrist force over stop_force ends it
    early ("stopped"; the arm then holds where it is)."""
    w = bs.world
    p0, q, R0 = w.tcp_pos(), w.arm_q(), w.tcp_mat()
    turn = rotvec_of(R0.T @ R_goal)
    if duration is None:
        duration = max(0.2, 1.875 * float(np.linalg.norm(goal - p0)) / speed)
    t0, dt = w.time, bs.control_dt
    peak = [0.0]
    stop = _force_stop(bs, stop_force, peak)
    what = "straight path" if float(np.linalg.norm(turn)) < 1e-6 else "the turn"
    while True:
        tau = min(max((w.time + dt - t0) / duration, 0.0), 1.0)
        s = tau**3 * (10 - 15 * tau + 6 * tau**2)
        step = yield from _servo(bs, q, p0 + s * (goal - p0), R0 @ rotvec(s * turn), stop, peak, what)
        if isinstance(step, Outcome):
            return step
        q = step
        if w.time >= t0 + duration:
            err = float(np.linalg.norm(w.tcp_pos() - goal))
            if err < tolerance and float(np.max(np.abs(w.arm_qvel()))) < STILL_QVEL:
                return Outcome("arrived", "", peak[0])
            if w.time > t0 + duration + SETTLE_TIMEOUT:
                return Outcome("failed", f"motion timed out {err * 1000:.1f} mm from its goal", peak[0])


def speed_l(bs: SimBrainstem, velocity: np.ndarray, seconds: float, stop_force: float | None) -> Run:
    """The tool at a constant linear and angular velocity (base frame) for `seconds`, IK every tick."""
    w = bs.world
    q, dt = w.arm_q(), bs.control_dt
    p, R = w.tcp_pos(), w.tcp_mat()
    t0 = w.time
    peak = [0.0]
    stop = _force_stop(bs, stop_force, peak)
    while w.time - t0 < seconds - 1e-9:
        p = p + velocity[:3] * dt
        R = rotvec(velocity[3:] * dt) @ R
        step = yield from _servo(bs, q, p, R, stop, peak, "speed path")
        if isinstance(step, Outcome):
            return step
        q = step
    bs.hold_arm()
    return Outcome("arrived", "", peak[0])


def force_mode(bs: SimBrainstem, p: ForceMode) -> Run:
    """Move along the axis until the wrist reads the force, then keep that force for `seconds` (an admittance
    loop on the position servos: speed proportional to the force error, within max_speed and max_travel)."""
    w = bs.world
    axis = np.array(p.axis, dtype=float)
    norm = float(np.linalg.norm(axis))
    if norm < 1e-9:
        return Outcome("failed", "force mode needs a direction: its axis is zero")
    axis /= norm
    q, dt = w.arm_q(), bs.control_dt
    start, R = w.tcp_pos(), w.tcp_mat()
    target = start.copy()
    peak = 0.0
    reached: float | None = None  # when the force was first reached
    t0 = w.time
    while True:
        f = w.external_force()
        peak = max(peak, f)
        if reached is None and f >= p.force:
            reached = w.time
        if reached is not None and w.time - reached >= p.seconds - 1e-9:
            bs.hold_arm()
            return Outcome("arrived", "", peak)
        if reached is None and w.time - t0 > p.seconds + 10.0:
            bs.hold_arm()
            return Outcome("failed", f"force mode never felt {p.force:g} N (at most {peak:.1f} N)", peak)
        v = float(np.clip(FORCE_GAIN * (p.force - f), -p.max_speed, p.max_speed))
        target = target + v * dt * axis
        travel = float((target - start) @ axis)
        if travel > p.max_travel:
            bs.hold_arm()
            return Outcome("stopped", f"travelled {p.max_travel * 100:.1f} cm without {p.force:g} N", peak)
        res = bs.ik.solve(q, target, R)
        if not res.ok:
            bs.hold_arm()
            return Outcome("failed", f"force mode leaves the reachable set at {np.round(target, 3).tolist()}", peak)
        bs.command_arm(res.q)
        q = res.q
        yield


def hold(bs: SimBrainstem, seconds: float) -> Run:
    """Keep the last command for `seconds`, reading the wrist's force."""
    w = bs.world
    t0, peak = w.time, 0.0
    while w.time - t0 < seconds - 1e-9:
        peak = max(peak, w.external_force())
        yield
    return Outcome("arrived", "", peak)


def gripper(bs: SimBrainstem, target: float, max_time: float = 1.0) -> Run:
    """Drive the fingers toward target half-opening until they stop moving.

    The simulator's side of a grip (FIELD-NOTES): fingers that stop closing on a loose object both pads squeeze
    weld it to the gripper, so it does not creep out; opening lets go of it. Whoever commands the gripper never
    sees this: it reads the gripper's status, as from a real one.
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
    return Outcome("arrived")
