"""What perception reports of one object from its 3-D points: reference point, yaw, top-face extent and bounds.

Shared by both pipelines (the segmentation oracle and the RGB-D one), so they differ only in which points
they take for an object. The method, per the spec's `locate` mode:
  points within TOP_FACE_BAND of the highest one form the top face (the highest: the `robust`-th highest,
  which leaves out a stray pixel above the object);
  "centre"  the top face's x-y centroid at the top height minus the known half height (the visible side
            faces would bias a plain centroid toward the camera);
  "top"     the top face's centroid at its height (a button, a port);
  "handle"  as "top", less the handle's half height, from the handle's points (a drawer);
  "opening" the x-y middle of the rim's extent at rim height, and `floor` the 2nd percentile of the heights
            of all the object's points (its lowest visible point inside).
Yaw (mod 90°) is the rotation that minimises the top face's bounding-box area; `extent` is the top face's
length along that yaw and across it; `bbox` its world x-y bounds.
"""

from __future__ import annotations

import contextlib
import math

import numpy as np
from scipy.spatial import ConvexHull, QhullError

from services.perception.plane import median, percentile

TOP_FACE_BAND = 0.006
_YAW_CANDIDATES = np.deg2rad(np.arange(0.0, 90.0, 1.0))
HULL_ABOVE = 400  # points: fewer are cheaper to rotate all than to reduce to their hull first
_COS, _SIN = np.cos(_YAW_CANDIDATES), np.sin(_YAW_CANDIDATES)


def describe(
    name: str,
    mode: str,
    half_z: float,
    pixels: int,
    p_all: np.ndarray,
    p_ref: np.ndarray | None = None,
    band: float = TOP_FACE_BAND,
    robust: int = 1,
) -> dict:
    """The perceive() entry of one object. p_all: (N, 3) world points of all its pixels; p_ref: those of its
    reference part (a drawer's handle), default p_all; half_z: what "centre" and "handle" subtract."""
    p = p_all if p_ref is None else p_ref
    z_all = p[:, 2]
    if robust <= 1:
        top = p[z_all > z_all.max() - band]
    else:  # the robust-th highest point stands for the top; a few strays above it are left out
        k = len(p) - min(robust, len(p))
        zmax = np.partition(z_all, k)[k]
        top = p[(z_all > zmax - band) & (z_all < zmax + band)]
    top_z = median(top[:, 2])
    xy = top[:, :2].mean(0)
    lo, hi = top[:, :2].min(0), top[:, :2].max(0)
    if mode in ("centre", "handle"):
        z = top_z - half_z
    elif mode == "opening":
        xy = (lo + hi) / 2
        z = top_z
    else:  # "top"
        z = top_z
    yaw = square_yaw(top[:, :2])
    c, s_ = math.cos(yaw), math.sin(yaw)
    rel = top[:, :2] - xy
    along, across = rel @ np.array([c, s_]), rel @ np.array([-s_, c])
    o = {
        "name": name,
        "position": [float(xy[0]), float(xy[1]), float(z)],
        "yaw": yaw,
        "pixels": int(pixels),
        "top": top_z,
        "extent": [float(np.ptp(along)), float(np.ptp(across))] if len(top) > 1 else [0.0, 0.0],
        "bbox": [float(v) for v in (*lo, *hi)],
    }
    floor = percentile(p_all[:, 2], 2) if mode == "opening" else None
    if floor is not None:
        o["floor"] = floor
    # Half-sizes of its box along the world axes: the top face's x-y bounds, and the height it spans below its
    # reference point (a free object's half height; a container's depth from rim to floor; a top: none).
    hz = top_z - floor if floor is not None else (half_z if mode == "centre" else 0.0)
    o["half_extents"] = [float(hi[0] - lo[0]) / 2, float(hi[1] - lo[1]) / 2, float(max(hz, 0.0))]
    return o


def square_yaw(xy: np.ndarray) -> float:
    if len(xy) < 4:
        return 0.0
    c = xy - xy.mean(0)
    if len(c) > HULL_ABOVE:  # the bounding box of the points is that of their convex hull's vertices
        with contextlib.suppress(QhullError):  # all on a line: keep them all
            c = c[ConvexHull(c).vertices]
    # Coordinates of every point in every candidate frame: (n_candidates, n_points).
    a = np.outer(_COS, c[:, 0]) + np.outer(_SIN, c[:, 1])
    b = np.outer(-_SIN, c[:, 0]) + np.outer(_COS, c[:, 1])
    area = (a.max(1) - a.min(1)) * (b.max(1) - b.min(1))
    return float(_YAW_CANDIDATES[int(np.argmin(area))])
