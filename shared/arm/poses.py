"""Rotations of the tool, as the skills and the controller both write them: pointing down at a yaw, rotation vectors
(UR's pose convention: a position and a rotation vector), and angles wrapped into a period."""

from __future__ import annotations

import math

import numpy as np


def down_rotation(yaw: float) -> np.ndarray:
    """Gripper pointing straight down, fingers sliding along (cos yaw, sin yaw, 0)."""
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([[c, s, 0.0], [s, -c, 0.0], [0.0, 0.0, -1.0]])


def yaw_of(R: np.ndarray) -> float:
    """The yaw of a tool rotation: the direction its fingers slide along, seen from above."""
    return math.atan2(R[1, 0], R[0, 0])


def closest_grasp_yaw(object_yaw: float, current_yaw: float) -> float:
    """Of the yaws aligning the fingers with a cube face (every 90°), the one nearest the current."""
    d = (object_yaw - current_yaw + math.pi / 4) % (math.pi / 2) - math.pi / 4
    return current_yaw + d


def wrap(a: float, period: float) -> float:
    """a, wrapped into [-period/2, period/2)."""
    return (a + period / 2) % period - period / 2


def rotvec(v: np.ndarray) -> np.ndarray:
    """Rotation matrix of the rotation vector v (Rodrigues)."""
    a = float(np.linalg.norm(v))
    if a < 1e-9:
        return np.eye(3)
    k = v / a
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + math.sin(a) * K + (1 - math.cos(a)) * K @ K


def rotvec_of(R: np.ndarray) -> np.ndarray:
    """Rotation vector of the rotation matrix R."""
    a = math.acos(max(-1.0, min(1.0, (float(np.trace(R)) - 1) / 2)))
    if a < 1e-9:
        return np.zeros(3)
    if a > math.pi - 1e-3:  # about a half turn: the axis from the symmetric part
        M = (R + np.eye(3)) / 2
        i = int(np.argmax(np.diag(M)))
        return a * M[:, i] / math.sqrt(M[i, i])
    v = np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]])
    return a * v / (2 * math.sin(a))


def pose_of(p: np.ndarray, R: np.ndarray) -> list[float]:
    """A tool pose as UR writes one: [x, y, z, rx, ry, rz] (metres, a rotation vector in radians)."""
    return [float(v) for v in (*p, *rotvec_of(R))]


def from_pose(pose: list[float] | tuple[float, ...]) -> tuple[np.ndarray, np.ndarray]:
    """The position and rotation matrix of a UR pose [x, y, z, rx, ry, rz]."""
    return np.array(pose[:3], dtype=float), rotvec(np.array(pose[3:6], dtype=float))
