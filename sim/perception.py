"""Overhead RGB-D camera: rendering, depth → point cloud, and object localisation from segmentation."""

from __future__ import annotations

import io
import math
from dataclasses import dataclass

import mujoco
import numpy as np
from PIL import Image

from sim import robot_model as rm
from sim.world import World

# Points within this distance of the highest point of an object's cloud count as its top face.
TOP_FACE_BAND = 0.006
_YAW_CANDIDATES = np.deg2rad(np.arange(0.0, 90.0, 1.0))


@dataclass
class SensorNoise:
    """Degraded frames (the sensor_noise anomaly): what every render and perceive() sees while set.

    depth_std: per-pixel Gaussian depth noise (m); rgb_std: per-channel Gaussian noise (0-255);
    jitter: per-frame random offset of the whole point cloud (m, std per axis), the error a
    shaken or miscalibrated camera makes. Drawn from rng, so a seeded episode repeats exactly.
    """

    depth_std: float
    rgb_std: float
    jitter: float
    rng: np.random.Generator


class Camera:
    """One mujoco.Renderer (costly to create, ~0.4 s) reused for RGB, depth and segmentation."""

    def __init__(self, world: World, width: int, height: int) -> None:
        self.world = world
        self.width, self.height = width, height
        self.renderer = mujoco.Renderer(world.model, height, width)
        self.cam_id = world.model.camera(rm.CAMERA).id
        fovy = math.radians(float(world.model.cam_fovy[self.cam_id]))
        self.f = 0.5 * height / math.tan(fovy / 2)
        # Pixel (u, v) indexes a pixel whose centre is at u + 0.5 in image coordinates.
        self.cx, self.cy = (width - 1) / 2, (height - 1) / 2
        u, v = np.meshgrid(np.arange(width), np.arange(height))
        self._u, self._v = u.astype(np.float64), v.astype(np.float64)
        geom_to_obj = np.full(world.model.ngeom, -1, dtype=np.int32)
        # Every entity the model holds, props included; perceive() reports only those present.
        self.obj_names = list(world.obj_body)
        self.noise: SensorNoise | None = None
        self.depth_noise: float | None = None  # of the last perceive(): see _table_residual
        for i, name in enumerate(self.obj_names):
            geom_to_obj[list(world.obj_geoms[name])] = i
        self._geom_to_obj = geom_to_obj

    def close(self) -> None:
        self.renderer.close()

    def _render(self, depth: bool = False, seg: bool = False) -> np.ndarray:
        r = self.renderer
        r.update_scene(self.world.data, camera=self.cam_id)
        # Shadows are off in the model (no light casts one); the flag makes it explicit.
        r.scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = False
        if depth:
            r.enable_depth_rendering()
        elif seg:
            r.enable_segmentation_rendering()
        try:
            return r.render().copy()
        finally:
            r.disable_depth_rendering()
            r.disable_segmentation_rendering()

    def rgb(self) -> np.ndarray:
        img = self._render()
        n = self.noise
        if n is not None and n.rgb_std > 0:
            img = np.clip(img + n.rng.normal(0.0, n.rgb_std, img.shape), 0, 255).astype(np.uint8)
        return img

    def depth(self) -> np.ndarray:
        d = self._render(depth=True).astype(np.float32)
        n = self.noise
        if n is not None and n.depth_std > 0:
            d = d + n.rng.normal(0.0, n.depth_std, d.shape).astype(np.float32)
        return d

    def object_index_image(self) -> np.ndarray:
        """Per pixel: index into obj_names of the scene object seen there, or -1."""
        return self._geom_to_obj_image()[0]

    def _geom_to_obj_image(self) -> tuple[np.ndarray, np.ndarray]:
        seg = self._render(seg=True)
        ids, types = seg[..., 0], seg[..., 1]
        out = np.full(ids.shape, -1, dtype=np.int32)
        geom = np.full(ids.shape, -1, dtype=np.int32)
        is_geom = (types == int(mujoco.mjtObj.mjOBJ_GEOM)) & (ids >= 0)
        out[is_geom] = self._geom_to_obj[ids[is_geom]]
        geom[is_geom] = ids[is_geom]
        return out, geom

    def point_cloud(self, depth: np.ndarray, mask: np.ndarray | None = None) -> np.ndarray:
        """World points, (H, W, 3) or (N, 3) for the pixels in mask.

        Camera-frame point ((u-cx)z/f, -(v-cy)z/f, -z), then world = R p + cam_pos.
        """
        z = depth.astype(np.float64)
        u, v = self._u, self._v
        if mask is not None:
            z, u, v = z[mask], u[mask], v[mask]
        p = np.stack([(u - self.cx) * z / self.f, -(v - self.cy) * z / self.f, -z], -1)
        d = self.world.data
        R = d.cam_xmat[self.cam_id].reshape(3, 3)
        return p @ R.T + d.cam_xpos[self.cam_id]

    def perceive(self, depth: np.ndarray | None = None) -> list[dict]:
        """Every visible scene object: its reference point, yaw, top-face extent, pixel count.

        Method: the object's pixels (segmentation) are lifted to 3-D with depth; points within
        TOP_FACE_BAND of the highest one form the top face. The reference point depends on the
        object (its spec's `locate`): a free object's centre is the top face's x-y centroid at the
        top height minus the known half-height (the visible side faces would bias a plain
        centroid toward the camera); a button reports its top face; a drawer the centre of its
        handle; a container the centre of its rim (x-y middle of the rim's extent) at rim height,
        with `floor` the height of the lowest visible point inside. Yaw (mod 90°) is the
        rotation that minimises the top face's bounding-box area; `extent` is the top face's
        length along that yaw and across it; `bbox` its world x-y bounds.

        depth: a depth frame of the current state the caller already rendered (render()), reused
        instead of rendering another; it is taken as it is (with its sensor noise, if any).
        """
        index, geom = self._geom_to_obj_image()
        if depth is None:
            depth = self.depth()
        self.depth_noise = self._table_residual(index, depth)
        shift = np.zeros(3)
        if self.noise is not None and self.noise.jitter > 0:
            shift[:2] = self.noise.rng.normal(0.0, self.noise.jitter, 2)
        seen = []
        m = self.world.model
        present = self.world.objects
        for i, name in enumerate(self.obj_names):
            if name not in present:
                continue
            mask = index == i
            n = int(mask.sum())
            if n == 0:
                continue
            spec = self.world.objects[name]
            mode = getattr(spec, "locate", "centre")
            anchor = getattr(spec, "anchor_geom", None)
            ref_mask = mask
            if anchor is not None and (geom == m.geom(anchor).id).sum() >= 4:
                ref_mask = geom == m.geom(anchor).id
            p_all = self.point_cloud(depth, mask) + shift
            p = p_all if ref_mask is mask else self.point_cloud(depth, ref_mask) + shift
            top = p[p[:, 2] > p[:, 2].max() - TOP_FACE_BAND]
            top_z = float(np.median(top[:, 2]))
            xy = top[:, :2].mean(0)
            if mode == "centre":
                z = top_z - spec.half_size[2]
            elif mode == "handle":
                z = top_z - (float(m.geom_size[m.geom(anchor).id][2]) if anchor else 0.0)
            elif mode == "opening":
                xy = (top[:, :2].min(0) + top[:, :2].max(0)) / 2
                z = top_z
            else:  # "top"
                z = top_z
            yaw = _square_yaw(top[:, :2])
            c, s_ = math.cos(yaw), math.sin(yaw)
            rel = top[:, :2] - xy
            along, across = rel @ np.array([c, s_]), rel @ np.array([-s_, c])
            o = {
                "name": name,
                "position": [float(xy[0]), float(xy[1]), float(z)],
                "yaw": yaw,
                "pixels": n,
                "top": top_z,
                "extent": [float(np.ptp(along)), float(np.ptp(across))] if len(top) > 1 else [0.0, 0.0],
                "bbox": [float(v) for v in (*top[:, :2].min(0), *top[:, :2].max(0))],
            }
            if mode == "opening":
                o["floor"] = float(np.percentile(p_all[:, 2], 2))
            seen.append(o)
        return seen

    def _table_residual(self, index: np.ndarray, depth: np.ndarray) -> float | None:
        """Frame quality: RMS height (m) of the bare table's points above its known plane.

        The table top is flat at TABLE_Z, so on a good frame its points lie on it (sub-millimetre); per-pixel
        depth noise shows up directly. Every third pixel of what no object covers, within 2 cm of the plane
        (the arm above it is left out). None when too little table is in view to say.
        """
        mask = np.zeros(index.shape, dtype=bool)
        mask[::3, ::3] = index[::3, ::3] == -1
        z = self.point_cloud(depth, mask)[:, 2] - rm.TABLE_Z
        z = z[np.abs(z) < TABLE_BAND]
        if len(z) < MIN_TABLE_POINTS:
            return None
        return float(np.sqrt(np.mean(z * z)))


TABLE_BAND = 0.02
MIN_TABLE_POINTS = 200


def _square_yaw(xy: np.ndarray) -> float:
    if len(xy) < 4:
        return 0.0
    c = xy - xy.mean(0)
    cos, sin = np.cos(_YAW_CANDIDATES), np.sin(_YAW_CANDIDATES)
    # Coordinates of every point in every candidate frame: (n_candidates, n_points).
    a = np.outer(cos, c[:, 0]) + np.outer(sin, c[:, 1])
    b = np.outer(-sin, c[:, 0]) + np.outer(cos, c[:, 1])
    area = (a.max(1) - a.min(1)) * (b.max(1) - b.min(1))
    return float(_YAW_CANDIDATES[int(np.argmin(area))])


def jpeg(rgb: np.ndarray, quality: int = 85) -> bytes:
    buf = io.BytesIO()
    Image.fromarray(np.ascontiguousarray(rgb, dtype=np.uint8)).save(buf, format="JPEG", quality=quality)
    return buf.getvalue()
