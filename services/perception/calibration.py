"""The overhead camera's calibration as a real driver publishes it: pinhole intrinsics and the camera's pose.

Conventions are ROS/OpenCV's: the optical frame has x right, y down, z forward (out of the lens); pixel (u, v)
is at column u, row v, its centre at integer coordinates, so the principal point of a centred axis is
((W - 1) / 2, (H - 1) / 2). A point X in the optical frame images at u = fx X/Z + cx, v = fy Y/Z + cy.
The world pose of the optical frame (R, t) maps optical coordinates to world ones: p_world = R p + t.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from shared.arm.poses import rotvec_of
from shared.messages import CameraCalibration, FoxgloveTime

# MuJoCo's camera frame looks along -z with image up = +y: the optical frame is it turned about x by 180°.
MJ_TO_OPTICAL = np.diag([1.0, -1.0, -1.0])


@dataclass(frozen=True)
class Calibration:
    """Intrinsics (pixels) and extrinsics (world pose of the optical frame) of one camera."""

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float
    R: np.ndarray  # (3, 3) optical -> world rotation
    t: np.ndarray  # (3,) optical-frame origin in the world (m)

    @classmethod
    def pinhole(cls, width: int, height: int, fovy_deg: float, R: np.ndarray, t: np.ndarray) -> Calibration:
        """A centred pinhole camera of this vertical field of view, at world pose (R, t) of its optical frame."""
        f = 0.5 * height / math.tan(math.radians(fovy_deg) / 2)
        return cls(width, height, f, f, (width - 1) / 2, (height - 1) / 2, np.array(R, float), np.array(t, float))

    @property
    def fovy_deg(self) -> float:
        return math.degrees(2 * math.atan(0.5 * self.height / self.fy))

    def rays(self) -> np.ndarray:
        """(H, W, 3) optical-frame direction of every pixel, scaled to unit depth (Z = 1)."""
        u, v = np.meshgrid(np.arange(self.width, dtype=np.float64), np.arange(self.height, dtype=np.float64))
        return np.stack([(u - self.cx) / self.fx, (v - self.cy) / self.fy, np.ones_like(u)], -1)

    def project(self, p_world: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(N, 2) pixel coordinates (u, v) and (N,) depths of world points."""
        p = (np.atleast_2d(p_world) - self.t) @ self.R
        z = p[:, 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            uv = np.stack([self.fx * p[:, 0] / z + self.cx, self.fy * p[:, 1] / z + self.cy], -1)
        return uv, z

    def quaternion_xyzw(self) -> list[float]:
        w, x, y, z = quaternion_wxyz(self.R)
        return [x, y, z, w]

    def message(self, timestamp: float, frame_id: str) -> CameraCalibration:
        """As the camera's driver publishes it: foxglove.CameraCalibration, no lens distortion (plumb_bob, D = 0)."""
        fx, fy, cx, cy = self.fx, self.fy, self.cx, self.cy
        return CameraCalibration(
            timestamp=FoxgloveTime.from_seconds(timestamp),
            frame_id=frame_id,
            width=self.width,
            height=self.height,
            distortion_model="plumb_bob",
            D=[0.0, 0.0, 0.0, 0.0, 0.0],
            K=(fx, 0.0, cx, 0.0, fy, cy, 0.0, 0.0, 1.0),
            R=(1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0),  # one camera: no rectification
            P=(fx, 0.0, cx, 0.0, 0.0, fy, cy, 0.0, 0.0, 0.0, 1.0, 0.0),
        )

    def pose(self) -> dict:
        """The optical frame's pose in the world, shaped like a foxglove.FrameTransform's translation/rotation."""
        t = [float(v) for v in self.t]
        x, y, z, w = self.quaternion_xyzw()
        return {"translation": {"x": t[0], "y": t[1], "z": t[2]}, "rotation": {"x": x, "y": y, "z": z, "w": w}}


def quaternion_wxyz(R: np.ndarray) -> tuple[float, float, float, float]:
    """The unit quaternion (w >= 0) of a rotation matrix, through its rotation vector."""
    v = rotvec_of(np.asarray(R, float))
    a = float(np.linalg.norm(v))
    if a < 1e-12:
        return (1.0, 0.0, 0.0, 0.0)
    axis = v / a
    s = math.sin(a / 2)
    return (math.cos(a / 2), float(axis[0] * s), float(axis[1] * s), float(axis[2] * s))
