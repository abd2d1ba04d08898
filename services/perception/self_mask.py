"""The robot's own pixels in the camera's frames, from the robot's model: the self-filter.

As a real system masks its arm with its URDF and joint states: the arm's model alone (shared.arm.model.arm_mjcf)
posed at the joints and finger opening the robot reports, rendered from the camera as calibrated. A pixel is the
robot's where the model is hit and it is no farther than the measured depth (plus a margin for the sensor's
noise): what stands in front of the arm stays the scene's.
"""

from __future__ import annotations

import mujoco
import numpy as np

from services.perception.calibration import MJ_TO_OPTICAL, Calibration, quaternion_wxyz
from shared.arm.model import ARM_JOINTS, CAMERA, FINGER_JOINTS, arm_mjcf

MARGIN = 0.02  # m: a pixel up to this much behind the measured depth is still the robot's (noise, mixed edges)


class SelfMask:
    """One renderer of the arm's model alone, from the calibrated camera."""

    def __init__(self, calib: Calibration) -> None:
        self.calib = calib
        self.model = mujoco.MjModel.from_xml_string(arm_mjcf(calib.width, calib.height))
        self.data = mujoco.MjData(self.model)
        m = self.model
        self.cam = m.camera(CAMERA).id
        m.cam_fovy[self.cam] = calib.fovy_deg
        m.cam_pos[self.cam] = calib.t
        m.cam_quat[self.cam] = quaternion_wxyz(calib.R @ MJ_TO_OPTICAL)  # the optical frame is MuJoCo's turned
        self._arm = [m.jnt_qposadr[m.joint(j).id] for j in ARM_JOINTS]
        self._fingers = [m.jnt_qposadr[m.joint(j).id] for j in FINGER_JOINTS]
        self.renderer = mujoco.Renderer(m, calib.height, calib.width)
        self.renderer.enable_depth_rendering()

    def close(self) -> None:
        self.renderer.close()

    def depth(self, joints: np.ndarray | list[float], opening: float) -> np.ndarray:
        """(H, W) depth (m) of the robot alone at these joints and finger opening; inf where it is not seen."""
        d = self.data
        d.qpos[self._arm] = joints
        d.qpos[self._fingers] = opening / 2
        mujoco.mj_kinematics(self.model, d)
        mujoco.mj_camlight(self.model, d)
        self.renderer.update_scene(d, camera=self.cam)
        z = self.renderer.render().astype(np.float32)
        far = self.model.vis.map.zfar * self.model.stat.extent
        z[z >= 0.999 * far] = np.inf
        return z

    def mask(
        self, joints: np.ndarray | list[float], opening: float, measured: np.ndarray, margin: float = MARGIN
    ) -> np.ndarray:
        """The robot's pixels in a frame whose measured depth (m) is `measured`."""
        z = self.depth(joints, opening)
        return np.isfinite(z) & (z <= measured + margin)
