"""Overhead RGB-D camera: rendering, the robot's self-mask, calibration, and perception (RGB-D or the oracle)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import mujoco
import numpy as np

from services.perception.calibration import MJ_TO_OPTICAL, Calibration
from services.perception.catalogue import Entry, Part, known_catalogue
from shared import known_objects
from shared.messages import CameraCalibration
from sim import fixtures
from sim import robot_model as rm
from sim.world import World

if TYPE_CHECKING:
    from services.perception.pipeline import RGBDPerception
    from services.perception.self_mask import SelfMask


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


PERCEPTION_MODES = ("rgbd", "oracle", "none")


@dataclass
class _Frames:
    """The clean frames of one state, as the camera sees it (the robot included): colour and depth of one pass; the
    geom ids when first asked for."""

    depth: np.ndarray
    rgb: np.ndarray
    geom: np.ndarray | None = None


class Camera:
    """One mujoco.Renderer (costly to create, ~0.4 s) reused for the colour and depth frames.

    mode "rgbd" (the default): perceive() runs the brain's RGB-D pipeline (services.perception) on the colour and
    depth frames, with the calibration, the known objects' catalogue and the robot's own mask, which the brain
    renders from the arm's model at the joints the robot reports (services.perception.self_mask: never from the
    simulator's scene); "oracle": it reads each object's pixels from the segmentation render (exact, untouched by
    sensor noise; for comparison). The frames of a state are kept until the state changes, so render() and
    perceive() of the same state render once. Noise (SensorNoise) is drawn per frame taken.
    """

    def __init__(self, world: World, width: int, height: int, mode: str = "rgbd") -> None:
        if mode not in PERCEPTION_MODES:
            raise ValueError(f"unknown perception {mode!r}; one of {', '.join(PERCEPTION_MODES)}")
        self.world = world
        self.mode = mode
        self.width, self.height = width, height
        # One context for every pass (the scene, the segmentation on demand), unsampled as the model says
        # (robot_model: offsamples 0): each pixel is the surface at its centre, and a multisampled colour pass costs
        # about 2.5 times as much on a software renderer.
        self.renderer = mujoco.Renderer(world.model, height, width)
        self.cam_id = world.model.camera(rm.CAMERA).id
        self.calib = calibration_of(world.model, world.data, width, height)
        self.reported = self.calib  # what calibration() reports: off from the truth under a perturbation
        self.f = self.calib.fx
        # Pixel (u, v) indexes a pixel whose centre is at u + 0.5 in image coordinates.
        self.cx, self.cy = self.calib.cx, self.calib.cy
        u, v = np.meshgrid(np.arange(width), np.arange(height))
        self._u, self._v = u.astype(np.float64), v.astype(np.float64)
        geom_to_obj = np.full(world.model.ngeom, -1, dtype=np.int32)
        # Every entity the model holds, props included; perceive() reports only those present.
        self.obj_names = list(world.obj_body)
        self.noise: SensorNoise | None = None
        self.depth_noise: float | None = None  # of the last perceive(): the table plane's residual
        for i, name in enumerate(self.obj_names):
            geom_to_obj[list(world.obj_geoms[name])] = i
        self._geom_to_obj = geom_to_obj
        self._cache_key: bytes | None = None
        self._cache: _Frames | None = None  # of _cache_key's state
        self._last_time = -1.0
        self._jitter_rng: tuple[SensorNoise, np.random.Generator] | None = None
        self.vision: RGBDPerception | None = None
        self.self_mask: SelfMask | None = None
        if mode == "rgbd":  # imported here: a camera that only takes frames (robot-sim's) needs none of it (scipy)
            from services.perception.pipeline import RGBDPerception
            from services.perception.self_mask import SelfMask

            self.vision = RGBDPerception(self.calib, known_objects.load().table.rgb)
            self.self_mask = SelfMask(self.calib)
        # What it can name: the known objects, the same for every scene (never what the simulator adds).
        self.catalogue = known_catalogue()
        self._oracle_unknown: dict[str, str] = {}  # the oracle's: a simulator name -> the unknown name it reports

    def close(self) -> None:
        self.renderer.close()
        if self.self_mask is not None:
            self.self_mask.close()

    def nameable(self) -> list[str]:
        """The names perceive() may report: the known objects, then each unknown seen in this episode."""
        unknown = self.vision.unknowns.tracks if self.vision is not None else self._oracle_unknown.values()
        return [e.name for e in self.catalogue] + list(unknown)

    def reset(self) -> None:
        """A new episode: clean frames, and no object's track carries over (nor a frame: the lights and colours may
        be perturbed differently, sim.perturb)."""
        self.noise = None
        self._cache = None
        self._oracle_unknown.clear()
        if self.vision is not None:
            self.vision.reset()

    # ----- frames ----------------------------------------------------------------------------
    def _state_key(self) -> bytes:
        d, m = self.world.data, self.world.model
        return d.geom_xpos.tobytes() + d.geom_xmat.tobytes() + m.geom_size.tobytes()

    def _pass(
        self, option: mujoco.MjvOption | None, segment: bool = False, colour: bool = True
    ) -> tuple[np.ndarray, np.ndarray]:
        """One render of the current state with these geoms shown: its colour (segment: each geom's id as a colour,
        unlit; colour=False: not read, an empty array) and its depth buffer, bottom-up as EGL and OSMesa read them."""
        r = self.renderer
        r.update_scene(self.world.data, camera=self.cam_id, scene_option=option)
        flags = r.scene.flags
        saved = flags.copy()
        # Shadows are off in the model (no light casts one); the flag makes it explicit.
        flags[mujoco.mjtRndFlag.mjRND_SHADOW] = False
        flags[mujoco.mjtRndFlag.mjRND_SEGMENT] = segment
        flags[mujoco.mjtRndFlag.mjRND_IDCOLOR] = segment
        ctx = r._gl_context
        if ctx is not None:
            ctx.make_current()
        rgb = np.empty((self.height, self.width, 3) if colour else (0, 0, 3), dtype=np.uint8)
        raw = np.empty((self.height, self.width), dtype=np.float32)
        try:
            mujoco.mjr_render(r._rect, r._scene, r._mjr_context)
            mujoco.mjr_readPixels(rgb if colour else None, raw, r._rect, r._mjr_context)
        finally:
            np.copyto(flags, saved)
        return rgb, raw

    def _metres(self, raw: np.ndarray) -> np.ndarray:
        """Depth (m along the optical axis) from a depth buffer, as the Renderer's own depth mode computes it."""
        m = self.world.model
        extent = m.stat.extent
        far, near = np.float32(m.vis.map.zfar * extent), np.float32(m.vis.map.znear * extent)
        c = np.float32(-0.5) * (-(far + near) / (far - near)) - np.float32(0.5)
        d = np.float32(-0.5) * (-(np.float32(2) * far * near) / (far - near))
        return (d / (raw.astype(np.float64) + c)).astype(np.float32)

    def _render_geoms_and_depth(self) -> tuple[np.ndarray, np.ndarray]:
        """One segmentation pass of the whole scene read twice: the geom id per pixel (-1: none) and the depth (m)."""
        seg_rgb, raw = self._pass(None, segment=True)
        depth = self._metres(raw)
        segid = seg_rgb[..., 0].astype(np.int32) + (seg_rgb[..., 1].astype(np.int32) << 8)
        segid += seg_rgb[..., 2].astype(np.int32) << 16
        sc = self.renderer.scene
        lut = np.full(sc.ngeom + 1, -1, dtype=np.int32)  # segid 0: background
        for g in sc.geoms[: sc.ngeom]:
            if g.segid != -1 and g.objtype == int(mujoco.mjtObj.mjOBJ_GEOM):
                lut[g.segid + 1] = g.objid
        geom = lut[np.minimum(segid, sc.ngeom)]
        return geom[::-1].copy(), depth[::-1].copy()

    def _frame(self) -> _Frames:
        """The frames of the current state, kept until the state changes (render() and perceive() of one state
        render once): colour and depth of one pass of the whole scene."""
        key = self._state_key()
        if self._cache is None or key != self._cache_key:
            rgb, raw = self._pass(None)
            self._cache = _Frames(self._metres(raw)[::-1].copy(), rgb[::-1].copy())
            self._cache_key = key
        return self._cache

    def _geoms(self) -> np.ndarray:
        """The geom id per pixel of the current state (-1: none): the segmentation oracle's and the referee's."""
        c = self._frame()
        if c.geom is None:
            c.geom = self._render_geoms_and_depth()[0]
        return c.geom

    def _noisy(self, clean: np.ndarray) -> np.ndarray:
        img = clean.copy()
        n = self.noise
        if n is not None and n.rgb_std > 0:
            img = np.clip(img + n.rng.normal(0.0, n.rgb_std, img.shape), 0, 255).astype(np.uint8)
        return img

    def _shaken(self, shift: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Colour and depth from a camera the sensor noise shook `shift` away from where its calibration says it is
        (the point cloud perception lifts with the calibration lands -shift off): one pass, not kept."""
        d = self.world.data
        saved = d.cam_xpos[self.cam_id].copy()
        d.cam_xpos[self.cam_id] = saved - shift
        try:
            rgb, raw = self._pass(None)
        finally:
            d.cam_xpos[self.cam_id] = saved
        return rgb[::-1].copy(), self._metres(raw)[::-1].copy()

    def take(self) -> tuple[np.ndarray, np.ndarray]:
        """One frame as the camera delivers it: colour (uint8 (H, W, 3)) and depth (float32 m (H, W)), with the
        sensor's noise while it is set: a shaken camera's offset (jitter), then the colour's and the depth's own.
        Each frame taken draws the noise anew (from its seeded stream: a seeded episode repeats exactly)."""
        shift = self._jitter()  # first: the noise's other draws do not shift its stream
        if shift.any():
            rgb, depth = self._shaken(shift)
        else:
            frame = self._frame()
            rgb, depth = frame.rgb, frame.depth.copy()
        return self._noisy(rgb), self._noisy_depth(depth)

    def _noisy_depth(self, depth: np.ndarray) -> np.ndarray:
        n = self.noise
        if n is not None and n.depth_std > 0:
            return depth + n.rng.normal(0.0, n.depth_std, depth.shape).astype(np.float32)
        return depth

    def rgb(self) -> np.ndarray:
        """The colour of a frame taken now (see take())."""
        return self.take()[0]

    def depth(self) -> np.ndarray:
        """The depth of a frame taken now (see take())."""
        return self.take()[1]

    def robot_mask(self, depth: np.ndarray | None = None) -> np.ndarray:
        """Pixels of the robot itself (arm, gripper, fingers) in a frame of this depth (default: the clean one), as
        the brain's self-filter finds them: its model at the joints and finger opening the robot reports."""
        if self.self_mask is None:
            raise RuntimeError("the oracle perception has no self-mask")
        w = self.world
        opening = 2.0 * float(w.data.qpos[w.finger_qadr])  # what the gripper reports (its finger joint, as gPO)
        return self.self_mask.mask(w.arm_q(), opening, self._frame().depth if depth is None else depth)

    def object_index_image(self) -> np.ndarray:
        """Per pixel: index into obj_names of the scene object seen there, or -1 (ground truth: the oracle's)."""
        return self._geom_to_obj_image()[0]

    def _geom_to_obj_image(self) -> tuple[np.ndarray, np.ndarray]:
        geom = self._geoms()
        out = np.where(geom >= 0, self._geom_to_obj[geom], -1)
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

    def calibration(self, timestamp: float = 0.0, frame_id: str = "overhead_camera") -> tuple[CameraCalibration, dict]:
        """What the camera's driver publishes: its intrinsics (foxglove.CameraCalibration) and the pose of its
        optical frame in the world (x right, y down, z out of the lens; translation, rotation as x y z w)."""
        return self.reported.message(timestamp, frame_id), self.reported.pose()

    # ----- perception ------------------------------------------------------------------------
    def _jitter(self) -> np.ndarray:
        """This frame's offset of the point cloud (x-y) under sensor noise. Drawn from a stream of its own,
        seeded from the noise's at its first frame, so both pipelines see the same offsets frame by frame."""
        shift = np.zeros(3)
        n = self.noise
        if n is not None and n.jitter > 0:
            if self._jitter_rng is None or self._jitter_rng[0] is not n:
                self._jitter_rng = (n, np.random.default_rng(int(n.rng.integers(2**32))))
            shift[:2] = self._jitter_rng[1].normal(0.0, n.jitter, 2)
        return shift

    def perceive(self, frames: tuple[np.ndarray, np.ndarray] | None = None) -> list[dict]:
        """Every visible scene object: its reference point, yaw, top-face extent, pixel count
        (services.perception.geometry gives the fields' meaning); containers ("opening") also their `floor`.

        frames: a frame of the current state the caller already took (take()), perceived as it is; without it, a
        new one is taken. The oracle reads the segmentation of the state instead, and the frame's depth.
        """
        if self.mode == "none":
            raise RuntimeError("this camera only takes frames: perception is the brain's (services.perception)")
        if self.vision is None:
            return self._perceive_oracle(frames)
        w = self.world
        if w.time < self._last_time:  # time went back: the world was reset, a new episode
            self.vision.reset()
        self._last_time = w.time
        rgb, depth = frames if frames is not None else self.take()
        seen = self.vision.perceive(rgb, depth, self.robot_mask(depth), self.catalogue)
        self.depth_noise = self.vision.depth_noise
        return seen

    def _perceive_oracle(self, frames: tuple[np.ndarray, np.ndarray] | None) -> list[dict]:
        """The oracle: each object's pixels from the segmentation render, lifted with the depth of a frame (its
        sensor noise included; a shaken camera's offset is added to the points, as perception's would be)."""
        from services.perception.geometry import describe

        if frames is None:
            shift = self._jitter()
            depth = self._noisy_depth(self._frame().depth.copy())
        else:
            shift, depth = np.zeros(3), frames[1]
        index, geom = self._geom_to_obj_image()
        self.depth_noise = self._table_residual(index, depth)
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
            p = None if ref_mask is mask else self.point_cloud(depth, ref_mask) + shift
            if mode == "centre":
                half_z = spec.half_size[2]
            elif mode == "handle":
                half_z = float(m.geom_size[m.geom(anchor).id][2]) if anchor else 0.0
            else:
                half_z = 0.0
            seen.append(describe(self._oracle_name(name), mode, half_z, n, p_all, p))
        return seen

    def _oracle_name(self, name: str) -> str:
        """What the oracle calls an object: its name if it is a known object, else an unknown's of its own (an
        injected obstacle is unknown_1 to the brain, whichever perception runs)."""
        if any(e.name == name for e in self.catalogue):
            return name
        if name not in self._oracle_unknown:
            self._oracle_unknown[name] = f"unknown_{len(self._oracle_unknown) + 1}"
        return self._oracle_unknown[name]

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


def _rgb(rgba: tuple | np.ndarray) -> tuple[float, float, float]:
    return (float(rgba[0]), float(rgba[1]), float(rgba[2]))


def catalogue_entry(spec: Any, model: mujoco.MjModel) -> Entry:
    """The catalogue entry of one scene object (a free ObjectSpec or a fixture: anything with a name and rgba), as the
    simulator builds it from its model: to check the known-objects file against the scenes."""
    name = str(spec.name)
    rgba = _rgb(spec.rgba)
    locate = str(getattr(spec, "locate", "centre"))
    if isinstance(spec, rm.ObjectSpec):
        hx, hy, hz = spec.half_size
        return Entry(name, rgba, (hx, hy, hz), locate, 2 * hz, hz)
    if isinstance(spec, fixtures.Container | fixtures.Port):
        (hx, hy), h = spec.outer_half, spec.height
        return Entry(name, rgba, (hx, hy, h / 2), locate, h, 0.0, fixed=True)
    if isinstance(spec, fixtures.Button):
        r, h = spec.CAP_RADIUS, 2 * spec.HOUSING_HALF + 2 * spec.CAP_HALF + 0.002
        housing = model.geom(f"{name}_housing").id
        body = Part(f"{name}_housing", _rgb(model.geom_rgba[housing]), _rgb(model.geom_size[housing]))
        return Entry(name, rgba, (r, r, spec.CAP_HALF), locate, h, 0.0, fixed=True, body=body)
    if isinstance(spec, fixtures.Drawer):
        g = model.geom(spec.anchor_geom).id
        size = model.geom_size[g]
        part = Part(spec.anchor_geom, _rgb(model.geom_rgba[g]), (float(size[0]), float(size[1]), float(size[2])))
        # The white drawer: as wide as its front, as deep as its tray pulled fully out.
        half = (spec.HALF_X, spec.HALF_Y + spec.travel / 2, spec.HEIGHT / 2)
        top = model.geom("cabinet_top").id
        body = Part(f"{name}_cabinet", _rgb(model.geom_rgba[top]), (spec.HALF_X, spec.HALF_Y, spec.HEIGHT / 2))
        return Entry(name, rgba, half, locate, spec.HEIGHT, part.half[2], part, fixed=True, body=body)
    hs = [float(v) for v in getattr(spec, "half_size", (0.05, 0.05, 0.05))]
    return Entry(name, rgba, (hs[0], hs[1], hs[2]), locate, 2 * hs[2], hs[2])


def table_rgb(model: mujoco.MjModel) -> tuple[float, float, float]:
    """The table top's colour (the workcell's own surface: the white-balance reference)."""
    return _rgb(model.geom_rgba[model.geom(rm.TABLE_GEOM).id])


def calibration_of(model: mujoco.MjModel, data: mujoco.MjData, width: int, height: int) -> Calibration:
    """The calibration of the overhead MuJoCo camera (what the camera's datasheet and an extrinsic calibration
    give)."""
    cam = model.camera(rm.CAMERA).id
    R = data.cam_xmat[cam].reshape(3, 3) @ MJ_TO_OPTICAL
    return Calibration.pinhole(width, height, float(model.cam_fovy[cam]), R, data.cam_xpos[cam])
