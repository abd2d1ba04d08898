"""The arm's kinematics: inverse kinematics with mink (differential IK iterated to convergence) and forward
kinematics, over the arm's own model (shared.arm.model); the joints' speed limits."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import mujoco
import numpy as np

from shared.arm import model as rm

# Per-joint speed limits (rad/s): the arm's safety envelope for every commanded motion.
JOINT_SPEED_LIMIT = np.array([1.5] * 6)


@dataclass
class IKResult:
    q: np.ndarray
    pos_error: float
    rot_error: float
    ok: bool


class IKSolver:
    """Differential IK (mink + daqp) iterated to convergence on the arm's model."""

    def __init__(self, pos_tol: float = 5e-4, rot_tol: float = 5e-3, max_iters: int = 100) -> None:
        # mink (and the SciPy and qpsolvers under it: a second of a process's start) is loaded by the first solver,
        # not by importing this module: the gateway lists the skills, whose modules import this one, and solves none.
        import mink

        self.model = mujoco.MjModel.from_xml_string(rm.arm_mjcf())
        self.qadr = np.array([self.model.joint(j).qposadr[0] for j in rm.ARM_JOINTS])
        self.cfg = mink.Configuration(self.model)
        self.frame = mink.FrameTask(rm.TCP_SITE, "site", position_cost=1.0, orientation_cost=1.0)
        # Light pull toward the start posture: picks the nearest solution branch (no elbow flips).
        self.posture = mink.PostureTask(self.model, cost=1e-3)
        self.limits = [mink.ConfigurationLimit(self.model)]
        self.vadr = np.array([self.model.joint(j).dofadr[0] for j in rm.ARM_JOINTS])
        self.pos_tol, self.rot_tol, self.max_iters = pos_tol, rot_tol, max_iters
        self.max_step = 0.2  # rad per iteration

    def fk(self, q: Sequence[float] | np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The tool centre point's position and rotation at joint angles q."""
        full = self.model.qpos0.copy()
        full[self.qadr] = q
        self.cfg.update(full)
        d = self.cfg.data
        sid = self.model.site(rm.TCP_SITE).id
        return d.site_xpos[sid].copy(), d.site_xmat[sid].reshape(3, 3).copy()

    def lowest(self, q: Sequence[float] | np.ndarray, links: Sequence[str]) -> float:
        """Height of the lowest of these links' origins at joint angles q."""
        self.fk(q)
        m, xpos = self.model, self.cfg.data.xpos
        return float(min(xpos[m.body(b).id][2] for b in links))

    def solve(self, q_start: np.ndarray, pos: np.ndarray, R: np.ndarray) -> IKResult:
        import mink  # loaded already, by __init__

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
