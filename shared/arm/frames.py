"""The arm's frames from its joint readings: the forward kinematics a robot driver publishes for a 3-D view.

Each link's pose in its parent's frame is the robot model's fixed offset composed with its joint's motion at the
reported angle (or, for a finger, its slide), as a URDF and joint states give it on a real arm. Nothing here
reads the simulated bodies' poses: only the model's constants and the joint values passed in.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import mujoco
import numpy as np

from shared.arm import model as rm

WORLD = "world"
TOOL = "tcp"
# The arm's bodies from its base to the fingers, each posed in its parent's frame.
LINKS = (
    "base",
    "shoulder_link",
    "upper_arm_link",
    "forearm_link",
    "wrist_1_link",
    "wrist_2_link",
    "wrist_3_link",
    rm.GRIPPER_BODY,
    "left_finger",
    "right_finger",
)


@dataclass(frozen=True)
class Link:
    """One frame: its fixed offset in its parent's frame, then the motion of its joint (if it has one)."""

    name: str
    parent: str
    pos: np.ndarray  # (3,) in the parent's frame
    quat: np.ndarray  # (4,) w x y z
    joint: str | None = None
    hinge: bool = True  # a hinge turns about `axis` through `anchor`; a slide moves along `axis`
    axis: np.ndarray | None = None
    anchor: np.ndarray | None = None


@dataclass(frozen=True)
class Frame:
    """A child frame's pose in its parent's frame; the quaternion is x y z w (Foxglove's and ROS's order)."""

    parent: str
    child: str
    translation: tuple[float, float, float]
    rotation: tuple[float, float, float, float]


class ArmFrames:
    """The arm's links, its gripper's fingers and its tool point, posed from joint values."""

    def __init__(self, model: mujoco.MjModel) -> None:
        links = []
        for name in LINKS:
            body = model.body(name)
            parent = model.body(int(body.parentid[0])).name or WORLD
            joint = None
            hinge, axis, anchor = True, None, None
            if int(body.jntnum[0]) == 1:
                j = model.joint(int(body.jntadr[0]))
                joint, hinge = j.name, int(j.type[0]) == mujoco.mjtJoint.mjJNT_HINGE
                axis, anchor = j.axis.copy(), j.pos.copy()
            links.append(Link(name, parent, body.pos.copy(), body.quat.copy(), joint, hinge, axis, anchor))
        self.links = tuple(links)
        site = model.site(rm.TCP_SITE)
        self.tool = Link(TOOL, model.body(int(site.bodyid[0])).name, site.pos.copy(), site.quat.copy())

    def frames(self, joints: Sequence[float], gripper_opening: float) -> list[Frame]:
        """Every link's frame (parent first) and the tool's, for the arm's joint angles (rad, in rm.ARM_JOINTS
        order) and the gripper's opening (m between the pads, as the gripper reports it)."""
        values = dict(zip(rm.ARM_JOINTS, joints, strict=True))
        for finger in rm.FINGER_JOINTS:  # the fingers move together, each by half the opening
            values[finger] = gripper_opening / 2.0
        out = [self._frame(link, values.get(link.joint or "", 0.0)) for link in self.links]
        out.append(self._frame(self.tool, 0.0))
        return out

    @staticmethod
    def _frame(link: Link, q: float) -> Frame:
        pos, quat = link.pos.copy(), link.quat.copy()
        if link.axis is not None and link.anchor is not None:
            if link.hinge:  # about the axis through the anchor: p + R_body (a - R_q a), R_body R_q
                turn = np.zeros(4)
                mujoco.mju_axisAngle2Quat(turn, link.axis, float(q))
                moved = np.zeros(3)
                mujoco.mju_rotVecQuat(moved, link.anchor, turn)
                offset = np.zeros(3)
                mujoco.mju_rotVecQuat(offset, link.anchor - moved, link.quat)
                pos = pos + offset
                mujoco.mju_mulQuat(quat, link.quat, turn)
            else:
                shift = np.zeros(3)
                mujoco.mju_rotVecQuat(shift, link.axis * float(q), link.quat)
                pos = pos + shift
        w, x, y, z = (float(v) for v in quat)
        return Frame(link.parent, link.name, (float(pos[0]), float(pos[1]), float(pos[2])), (x, y, z, w))
