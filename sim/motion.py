"""The controller's joint-space motion: a speed-limited quintic joint trajectory, commanded a little ahead of where
it is so the position servos do not lag it."""

from __future__ import annotations

import numpy as np

from shared.arm.kinematics import JOINT_SPEED_LIMIT

# The position servos lag a moving target by damping/kp · velocity; commanding that much ahead
# cancels the lag, so the tcp ends where IK put it instead of creeping in afterwards.
SERVO_LEAD = np.array([80 / 3500] * 3 + [10 / 3000] * 3)
# Peak speed of the quintic s(t) = 10t^3 - 15t^4 + 6t^5 is 1.875 times the mean speed.
QUINTIC_PEAK = 1.875
MIN_MOTION_TIME = 0.1


class JointTrajectory:
    """Quintic (rest-to-rest) joint interpolation timed so no joint exceeds its speed limit (or `speed`, lower)."""

    def __init__(self, q0: np.ndarray, q1: np.ndarray, t0: float, speed: float | np.ndarray | None = None) -> None:
        self.q0, self.q1, self.t0 = q0.copy(), q1.copy(), t0
        dq = np.abs(q1 - q0)
        limit = JOINT_SPEED_LIMIT if speed is None else np.minimum(JOINT_SPEED_LIMIT, speed)
        self.duration = max(MIN_MOTION_TIME, float(np.max(QUINTIC_PEAK * dq / limit)))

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
