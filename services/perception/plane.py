"""The table plane from the depth image alone: RANSAC over a grid of points, then least squares on its inliers."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

RANSAC_HYPOTHESES = 48
RANSAC_INLIER = 0.006  # m: a point this close to a hypothesis counts for it
REFINE_MIN = 0.002  # m: the least-squares refit takes points within max(this, 3 sigma)
TABLE_BAND = 0.02  # m: the frame-quality residual is taken over points this close to the plane
MIN_TABLE_POINTS = 200
MAD_TO_SIGMA = 1.4826
PRIOR_HOLDS = 0.5  # share of the points the last frame's plane must still hold to skip the search


def median(x: np.ndarray) -> float:
    """np.median of a 1-D array without NaNs, as it computes it (the middle value, or the mean of the middle
    two), for a fraction of its overhead."""
    n = len(x)
    k = n // 2
    if n % 2:
        return float(np.partition(x, k)[k])
    part = np.partition(x, (k - 1, k))
    return float((part[k - 1] + part[k]) / 2.0)


def percentile(x: np.ndarray, q: float) -> float:
    """np.percentile(x, q) of a 1-D array without NaNs, as it computes it by default (linear: the order statistics
    either side of (n - 1) q / 100 and numpy's interpolation between them), for a fraction of its overhead."""
    n = len(x)
    v = (n - 1) * (q / 100)
    if v >= n - 1:
        return float(x.max())
    lo = math.floor(v)
    part = np.partition(x, (lo, lo + 1))
    a, b = float(part[lo]), float(part[lo + 1])
    t, diff = v - lo, b - a
    return a + diff * t if t < 0.5 else b - diff * (1 - t)


@dataclass(frozen=True)
class Plane:
    """z = a x + b y + c in the world frame (the table is near horizontal, as the camera's pose says)."""

    a: float
    b: float
    c: float

    def height(self, p: np.ndarray) -> np.ndarray:
        """Height of points (..., 3) above the plane, along its normal (m)."""
        n = np.sqrt(1.0 + self.a * self.a + self.b * self.b)
        return (p[..., 2] - self.a * p[..., 0] - self.b * p[..., 1] - self.c) / n


def _lstsq(p: np.ndarray) -> Plane:
    """Least squares z = a x + b y + c, by the normal equations (centred: well conditioned)."""
    m = p.mean(0)
    q = p - m
    xx, xy, yy = q[:, 0] @ q[:, 0], q[:, 0] @ q[:, 1], q[:, 1] @ q[:, 1]
    xz, yz = q[:, 0] @ q[:, 2], q[:, 1] @ q[:, 2]
    det = xx * yy - xy * xy
    if abs(det) < 1e-12:
        return Plane(0.0, 0.0, float(m[2]))
    a, b = (yy * xz - xy * yz) / det, (xx * yz - xy * xz) / det
    return Plane(float(a), float(b), float(m[2] - a * m[0] - b * m[1]))


def fit_plane(p: np.ndarray, prior: Plane | None = None, seed: int = 0) -> tuple[Plane, float] | None:
    """The dominant near-horizontal plane through points p (N, 3), and the robust sigma (m) of its inliers.

    RANSAC (fixed seed: the same frame gives the same plane) over hypotheses from point triples, keeping the
    one with most points within RANSAC_INLIER, unless the prior plane (the last frame's) still holds most
    points; then two least-squares refits on the points within max(REFINE_MIN, 3 sigma), sigma from the
    median absolute residual. None when there are too few points.
    """
    if len(p) < MIN_TABLE_POINTS:
        return None
    if prior is not None:
        inl = np.abs(prior.height(p)) < RANSAC_INLIER
        if inl.sum() >= PRIOR_HOLDS * len(p):
            return _refine(p, _lstsq(p[inl]))
    rng = np.random.default_rng(seed)
    tri = p[rng.integers(0, len(p), size=(RANSAC_HYPOTHESES, 3))]  # (H, 3, 3)
    nrm = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    ok = np.abs(nrm[:, 2]) > 0.9 * np.linalg.norm(nrm, axis=1) + 1e-12  # near horizontal only
    if not ok.any():
        return None
    nrm, tri = nrm[ok], tri[ok]
    nrm = nrm / np.linalg.norm(nrm, axis=1, keepdims=True)
    d = np.einsum("hk,hk->h", nrm, tri[:, 0])
    counts = (np.abs(p @ nrm.T - d) < RANSAC_INLIER).sum(0)
    best = int(np.argmax(counts))
    inl = np.abs(p @ nrm[best] - d[best]) < RANSAC_INLIER
    if inl.sum() < MIN_TABLE_POINTS // 2:
        return None
    return _refine(p, _lstsq(p[inl]))


def _refine(p: np.ndarray, plane: Plane) -> tuple[Plane, float]:
    sigma = 0.0
    for _ in range(2):
        r = plane.height(p)
        near = np.abs(r) < TABLE_BAND
        sigma = MAD_TO_SIGMA * median(np.abs(r[near])) if near.any() else 0.0
        sel = np.abs(r) < max(REFINE_MIN, 3.0 * sigma)
        if sel.sum() < 3:
            break
        plane = _lstsq(p[sel])
    return plane, sigma


def residual_sigma(h: np.ndarray) -> float | None:
    """Frame quality: robust sigma (m) of the heights h of points near the plane (the bare table's scatter).

    The median absolute residual over the points within TABLE_BAND, so the few object points near the table
    (a container's floor) do not count; per-pixel depth noise shows up directly. None with too few points.
    """
    near = h[np.abs(h) < TABLE_BAND]
    if len(near) < MIN_TABLE_POINTS:
        return None
    return MAD_TO_SIGMA * median(np.abs(near))
