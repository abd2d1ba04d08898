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
    """Rotation vector of the rotation matrix R (angle in [0, pi]), through its unit quaternion (Shepperd's
    method: the largest of the four squared components first), accurate near a half turn as elsewhere."""
    t = float(np.trace(R))
    d = np.diag(R)
    i = int(np.argmax([t, *d]))
    if i == 0:
        w = math.sqrt(max(1.0 + t, 0.0)) / 2
        v = np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]]) / (4 * w)
    else:
        j, k = i % 3, (i + 1) % 3  # the axes after axis i - 1, cyclically
        a = i - 1
        v = np.zeros(3)
        v[a] = math.sqrt(max(1.0 + 2 * d[a] - t, 0.0)) / 2
        w = (R[k, j] - R[j, k]) / (4 * v[a])
        v[j] = (R[j, a] + R[a, j]) / (4 * v[a])
        v[k] = (R[k, a] + R[a, k]) / (4 * v[a])
    if w < 0:
        w, v = -w, -v
    n = float(np.linalg.norm(v))
    if n < 1e-12:
        return np.zeros(3)
    return 2 * math.atan2(n, w) * v / n


def pose_of(p: np.ndarray, R: np.ndarray) -> list[float]:
    """A tool pose as UR writes one: [x, y, z, rx, ry, rz] (metres, a rotation vector in radians)."""
    return [float(v) for v in (*p, *rotvec_of(R))]


def from_pose(pose: list[float] | tuple[float, ...]) -> tuple[np.ndarray, np.ndarray]:
    """The position and rotation matrix of a UR pose [x, y, z, rx, ry, rz]."""
    return np.array(pose[:3], dtype=float), rotvec(np.array(pose[3:6], dtype=float))
