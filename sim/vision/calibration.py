"""The overhead camera's calibration as a real driver publishes it: pinhole intrinsics and the camera's pose.

Conventions are ROS/OpenCV's: the optical frame has x right, y down, z forward (out of the lens); pixel (u, v)
is at column u, row v, its centre at integer coordinates, so the principal point of a centred axis is
((W - 1) / 2, (H - 1) / 2). A point X in the optical frame images at u = fx X/Z + cx, v = fy Y/Z + cy.
The world pose of the optical frame (R, t) maps optical coordinates to world ones: p_world = R p + t.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import mujoco
import numpy as np

from shared.messages import CameraCalibration, FoxgloveTime
from sim import robot_model as rm

# MuJoCo's camera frame looks along -z with image up = +y: the optical frame is it turned about x by 180°.
_MJ_TO_OPTICAL = np.diag([1.0, -1.0, -1.0])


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
    def of(cls, model: mujoco.MjModel, data: mujoco.MjData, width: int, height: int, camera: str = rm.CAMERA):
        """The calibration of a MuJoCo camera (what the camera's datasheet and an extrinsic calibration give)."""
        cam = model.camera(camera).id
        fovy = math.radians(float(model.cam_fovy[cam]))
        f = 0.5 * height / math.tan(fovy / 2)
        R = data.cam_xmat[cam].reshape(3, 3) @ _MJ_TO_OPTICAL
        return cls(width, height, f, f, (width - 1) / 2, (height - 1) / 2, R.copy(), data.cam_xpos[cam].copy())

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
        q = np.zeros(4)
        mujoco.mju_mat2Quat(q, np.ascontiguousarray(self.R).reshape(-1))
        w, x, y, z = (float(v) for v in q)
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
