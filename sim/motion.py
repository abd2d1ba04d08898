"""Arm motion: mink IK to a joint goal once per motion, then a speed-limited joint trajectory to track."""

from __future__ import annotations

import math
from dataclasses import dataclass

import mink
import mujoco
import numpy as np

from sim import robot_model as rm

# Per-joint speed limits (rad/s): the arm's safety envelope for every commanded motion.
JOINT_SPEED_LIMIT = np.array([1.5] * 6)
# The position servos lag a moving target by damping/kp · velocity; commanding that much ahead
# cancels the lag, so the tcp ends where IK put it instead of creeping in afterwards.
SERVO_LEAD = np.array([80 / 3500] * 3 + [10 / 3000] * 3)
# Peak speed of the quintic s(t) = 10t^3 - 15t^4 + 6t^5 is 1.875 times the mean speed.
_QUINTIC_PEAK = 1.875
MIN_MOTION_TIME = 0.1

# Tool-tip box (metres, world frame) every commanded target must lie in; z keeps the fingertips
# (1.5 cm below the tcp) off the table.
WORKSPACE = {"x": (-0.45, 0.55), "y": (0.15, 0.80), "z": (rm.TABLE_Z + 0.015, 0.60)}
MAX_RADIUS = 0.75  # horizontal distance from the base axis the top-down tool can reach


def workspace_violation(p: np.ndarray) -> str | None:
    """None if p is a permitted tcp target, else a readable reason."""
    for axis, v in zip("xyz", p, strict=True):
        lo, hi = WORKSPACE[axis]
        if not lo <= v <= hi:
            return f"target {axis}={v:.3f} m is outside the workspace ({axis} must be in [{lo:.3f}, {hi:.3f}] m)"
    r = math.hypot(p[0], p[1])
    if r > MAX_RADIUS:
        return f"target is out of reach: {r:.3f} m from the base axis (max {MAX_RADIUS:.2f} m)"
    return None


def down_rotation(yaw: float) -> np.ndarray:
    """Gripper pointing straight down, fingers sliding along (cos yaw, sin yaw, 0)."""
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([[c, s, 0.0], [s, -c, 0.0], [0.0, 0.0, -1.0]])


def yaw_of(R: np.ndarray) -> float:
    return math.atan2(R[1, 0], R[0, 0])


def closest_grasp_yaw(object_yaw: float, current_yaw: float) -> float:
    """Of the yaws aligning the fingers with a cube face (every 90°), the one nearest the current."""
    d = (object_yaw - current_yaw + math.pi / 4) % (math.pi / 2) - math.pi / 4
    return current_yaw + d


@dataclass
class IKResult:
    q: np.ndarray
    pos_error: float
    rot_error: float
    ok: bool


class IKSolver:
    """Differential IK (mink + daqp) iterated to convergence on an arm-only copy of the robot."""

    def __init__(self, pos_tol: float = 5e-4, rot_tol: float = 5e-3, max_iters: int = 100) -> None:
        self.model = mujoco.MjModel.from_xml_string(rm.build_mjcf(()))
        self.qadr = np.array([self.model.joint(j).qposadr[0] for j in rm.ARM_JOINTS])
        self.cfg = mink.Configuration(self.model)
        self.frame = mink.FrameTask(rm.TCP_SITE, "site", position_cost=1.0, orientation_cost=1.0)
        # Light pull toward the start posture: picks the nearest solution branch (no elbow flips).
        self.posture = mink.PostureTask(self.model, cost=1e-3)
        self.limits = [mink.ConfigurationLimit(self.model)]
        self.vadr = np.array([self.model.joint(j).dofadr[0] for j in rm.ARM_JOINTS])
        self.pos_tol, self.rot_tol, self.max_iters = pos_tol, rot_tol, max_iters
        self.max_step = 0.2  # rad per iteration

    def fk(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        full = self.model.qpos0.copy()
        full[self.qadr] = q
        self.cfg.update(full)
        d = self.cfg.data
        sid = self.model.site(rm.TCP_SITE).id
        return d.site_xpos[sid].copy(), d.site_xmat[sid].reshape(3, 3).copy()

    def solve(self, q_start: np.ndarray, pos: np.ndarray, R: np.ndarray) -> IKResult:
        full = self.model.qpos0.copy()
        full[self.qadr] = q_start
        self.cfg.update(full)
        self.posture.set_target(full)
        target = mink.SE3.from_rotation_and_translation(mink.SO3.from_matrix(R), pos)
        self.frame.set_target(target)
        dt = 0.05
        err = self.frame.compute_error(self.cfg)
        for _ in range(self.max_iters):
            if np.linalg.norm(err[:3]) < self.pos_tol and np.linalg.norm(err[3:]) < self.rot_tol:
                break
            v = mink.solve_ik(self.cfg, [self.frame, self.posture], dt, "daqp", damping=1e-6, limits=self.limits)
            # Gauss-Newton steps from far away overshoot into odd branches; cap each step.
            step = float(np.max(np.abs(v[self.vadr]))) * dt
            if step > self.max_step:
                v = v * (self.max_step / step)
            self.cfg.integrate_inplace(v, dt)
            err = self.frame.compute_error(self.cfg)
        pe, re = float(np.linalg.norm(err[:3])), float(np.linalg.norm(err[3:]))
        q = self.cfg.q[self.qadr].copy()
        return IKResult(q, pe, re, pe < 2 * self.pos_tol and re < 2 * self.rot_tol)


class JointTrajectory:
    """Quintic (rest-to-rest) joint interpolation timed so no joint exceeds its speed limit."""

    def __init__(self, q0: np.ndarray, q1: np.ndarray, t0: float) -> None:
        self.q0, self.q1, self.t0 = q0.copy(), q1.copy(), t0
        dq = np.abs(q1 - q0)
        self.duration = max(MIN_MOTION_TIME, float(np.max(_QUINTIC_PEAK * dq / JOINT_SPEED_LIMIT)))

    @property
    def t_end(self) -> float:
        return self.t0 + self.duration

    def sample(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        tau = min(max((t - self.t0) / self.duration, 0.0), 1.0)
        s = tau**3 * (10 - 15 * tau + 6 * tau**2)
        ds = 30 * tau**2 * (1 - tau) ** 2 / self.duration
        dq = self.q1 - self.q0
        return self.q0 + s * dq, ds * dq

    def command(self, t: float) -> np.ndarray:
        q, qd = self.sample(t)
        return q + SERVO_LEAD * qd
