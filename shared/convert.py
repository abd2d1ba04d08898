"""Between plain dicts and arrays (perception's objects, the arm's frames, camera images) and the bus messages."""

from __future__ import annotations

import base64
import io
import math
import time
from typing import Any

import numpy as np
from PIL import Image

from shared.arm.frames import WORLD, Frame
from shared.messages import (
    CameraFrames,
    Color,
    CompressedImage,
    CubePrimitive,
    CylinderPrimitive,
    FoxgloveTime,
    FrameTransform,
    KeyValuePair,
    PerceivedObject,
    Pose,
    Quaternion,
    RawImage,
    SceneEntity,
    SceneEntityDeletion,
    SceneUpdate,
    SpherePrimitive,
    TextPrimitive,
    Vector3,
)

# Perceived objects are drawn half transparent in the colour their name says, else in this one.
PERCEIVED_RGBA = (0.2, 0.8, 0.9, 0.5)
COLOUR_WORDS = {
    "red": (0.9, 0.15, 0.15),
    "green": (0.15, 0.75, 0.2),
    "blue": (0.15, 0.35, 0.9),
    "yellow": (0.95, 0.85, 0.1),
    "orange": (1.0, 0.5, 0.05),
    "purple": (0.55, 0.2, 0.7),
}
DEFAULT_HALF_EXTENT = (0.02, 0.02, 0.02)  # an object perception gives no extent for is drawn as a 4 cm box
LABEL_RGBA = Color(r=1.0, g=1.0, b=1.0, a=1.0)
LABEL_SIZE = 12.0  # pixels (scale invariant)
LABEL_LIFT = 0.04  # m above the object's top


def perceived(objects: list[dict[str, Any]]) -> list[PerceivedObject]:
    return [
        PerceivedObject(
            name=o["name"],
            position=tuple(o["position"]),
            pixels=o["pixels"],
            yaw=o.get("yaw"),
            extent=tuple(o["half_extents"]) if o.get("half_extents") else None,
            top=o.get("top"),
            face=tuple(o["extent"]) if o.get("extent") else None,
            bbox=tuple(o["bbox"]) if o.get("bbox") else None,
            floor=o.get("floor"),
        )
        for o in objects
    ]


def rgb_message(jpeg: bytes, frame_id: str, wall: float | None = None) -> CompressedImage:
    return CompressedImage(
        timestamp=FoxgloveTime.from_seconds(wall if wall is not None else time.time()),
        frame_id=frame_id,
        data=base64.b64encode(jpeg).decode(),
    )


def depth_message(depth_m: np.ndarray, frame_id: str, wall: float | None = None) -> RawImage:
    """Depth as 16-bit millimetres (0 where nothing was hit closer than 65 m)."""
    mm = np.clip(np.nan_to_num(depth_m * 1000.0, nan=0.0, posinf=0.0), 0, 65535).astype("<u2")
    h, w = mm.shape
    return RawImage(
        timestamp=FoxgloveTime.from_seconds(wall if wall is not None else time.time()),
        frame_id=frame_id,
        width=w,
        height=h,
        step=2 * w,
        data=base64.b64encode(mm.tobytes()).decode(),
    )


def jpeg(rgb: np.ndarray, quality: int = 85) -> bytes:
    buf = io.BytesIO()
    Image.fromarray(np.ascontiguousarray(rgb, dtype=np.uint8)).save(buf, format="JPEG", quality=quality)
    return buf.getvalue()


def jpeg_b64(rgb: np.ndarray, quality: int = 85) -> str:
    return base64.b64encode(jpeg(rgb, quality)).decode()


DEPTH_UNIT = 1e-4  # m per count of CameraFrames.depth: a D435 set to 0.1 mm (depth_units), 6.5 m of range


def frames_message(
    robot: str, seq: int, sim_time: float, rgb: np.ndarray, depth_m: np.ndarray, frame_id: str
) -> CameraFrames:
    """An aligned colour (uint8 (H, W, 3)) and depth (m (H, W)) frame as CameraFrames: lossless colour, depth in
    counts of DEPTH_UNIT (0 where nothing was hit, or beyond the range)."""
    h, w = depth_m.shape
    counts = np.nan_to_num(depth_m / DEPTH_UNIT, nan=0.0, posinf=0.0, neginf=0.0)
    counts = np.where(counts > 65535, 0, np.clip(np.rint(counts), 0, 65535)).astype("<u2")
    return CameraFrames(
        robot=robot,
        seq=seq,
        sim_time=sim_time,
        width=w,
        height=h,
        rgb=base64.b64encode(np.ascontiguousarray(rgb, dtype=np.uint8).tobytes()).decode(),
        depth=base64.b64encode(counts.tobytes()).decode(),
        depth_unit=DEPTH_UNIT,
        frame_id=frame_id,
    )


class BadFrame(ValueError):
    """A CameraFrames message whose images are not what its header says."""


def frames_arrays(msg: CameraFrames) -> tuple[np.ndarray, np.ndarray]:
    """The colour (uint8 (H, W, 3)) and depth (float32 m (H, W); inf where there is no return) of a CameraFrames."""
    h, w = msg.height, msg.width
    try:
        rgb = np.frombuffer(base64.b64decode(msg.rgb, validate=True), dtype=np.uint8)
        counts = np.frombuffer(base64.b64decode(msg.depth, validate=True), dtype="<u2")
    except ValueError as exc:
        raise BadFrame(f"frame {msg.seq}: not base64 ({exc})") from None
    if h <= 0 or w <= 0 or rgb.size != h * w * 3 or counts.size != h * w:
        raise BadFrame(f"frame {msg.seq}: {rgb.size} colour bytes and {counts.size} depth counts for {w} x {h} pixels")
    if not (msg.depth_unit > 0 and math.isfinite(msg.depth_unit)):
        raise BadFrame(f"frame {msg.seq}: depth_unit must be a positive number of metres, not {msg.depth_unit}")
    depth = counts.astype(np.float32) * np.float32(msg.depth_unit)
    depth[counts == 0] = np.inf
    return rgb.reshape(h, w, 3), depth.reshape(h, w)


def transforms(frames: list[Frame], stamp: FoxgloveTime) -> list[FrameTransform]:
    """The arm's frames (shared.arm.frames) as Foxglove's transforms, each child in its parent's frame."""
    return [
        FrameTransform(
            timestamp=stamp,
            parent_frame_id=f.parent,
            child_frame_id=f.child,
            translation=Vector3(x=f.translation[0], y=f.translation[1], z=f.translation[2]),
            rotation=Quaternion(x=f.rotation[0], y=f.rotation[1], z=f.rotation[2], w=f.rotation[3]),
        )
        for f in frames
    ]


def _pose(pos: Any, quat_wxyz: Any = (1.0, 0.0, 0.0, 0.0)) -> Pose:
    w, x, y, z = (float(v) for v in quat_wxyz)
    return Pose(
        position=Vector3(x=float(pos[0]), y=float(pos[1]), z=float(pos[2])),
        orientation=Quaternion(x=x, y=y, z=z, w=w),
    )


def _label(name: str, pos: Any, top: float) -> TextPrimitive:
    return TextPrimitive(
        pose=_pose((pos[0], pos[1], top + LABEL_LIFT)), font_size=LABEL_SIZE, color=LABEL_RGBA, text=name
    )


def _scene(entities: list[SceneEntity], stamp: FoxgloveTime) -> SceneUpdate:
    """The whole scene anew: every entity of the topic is deleted first, so an object gone from view goes too."""
    return SceneUpdate(deletions=[SceneEntityDeletion(timestamp=stamp, type=1)], entities=entities)


def perceived_colour(name: str) -> Color:
    words = name.lower().split("_")
    rgb = next((COLOUR_WORDS[w] for w in words if w in COLOUR_WORDS), PERCEIVED_RGBA[:3])
    return Color(r=rgb[0], g=rgb[1], b=rgb[2], a=PERCEIVED_RGBA[3])


def perceived_scene(objects: list[PerceivedObject], stamp: FoxgloveTime) -> SceneUpdate:
    """What perception sees, as boxes with their names: each at its perceived position and yaw, sized by its
    perceived extent (a 4 cm box where there is none)."""
    entities = []
    for o in objects:
        half = o.extent or DEFAULT_HALF_EXTENT
        yaw = o.yaw or 0.0
        quat = (math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2))
        cube = CubePrimitive(
            pose=_pose(o.position, quat),
            size=Vector3(x=2 * half[0], y=2 * half[1], z=2 * half[2]),
            color=perceived_colour(o.name),
        )
        entities.append(
            SceneEntity(
                timestamp=stamp,
                frame_id=WORLD,
                id=o.name,
                cubes=[cube],
                texts=[_label(o.name, o.position, o.position[2] + half[2])],
                metadata=[KeyValuePair(key="pixels", value=str(o.pixels))],
            )
        )
    return _scene(entities, stamp)


def truth_scene(shapes: dict[str, list[dict[str, Any]]], stamp: FoxgloveTime) -> SceneUpdate:
    """Where everything really is (World.shapes): each entity's boxes, cylinders and spheres, in their colours.

    MuJoCo's sizes are half sizes (a capsule is drawn as the cylinder that bounds it); planes and meshes are not
    drawn.
    """
    entities = []
    for name, geoms in shapes.items():
        cubes, cylinders, spheres = [], [], []
        top = -math.inf
        for g in geoms:
            kind, size, pos, quat = g["type"], g["size"], g["pos"], g["quat"]
            color = Color(r=g["rgba"][0], g=g["rgba"][1], b=g["rgba"][2], a=g["rgba"][3])
            pose = _pose(pos, quat)
            if kind == "box":
                cubes.append(
                    CubePrimitive(pose=pose, size=Vector3(x=2 * size[0], y=2 * size[1], z=2 * size[2]), color=color)
                )
                top = max(top, pos[2] + max(size))
            elif kind in ("cylinder", "capsule"):
                length = 2 * size[1] + (2 * size[0] if kind == "capsule" else 0.0)
                dims = Vector3(x=2 * size[0], y=2 * size[0], z=length)
                cylinders.append(CylinderPrimitive(pose=pose, size=dims, color=color))
                top = max(top, pos[2] + max(size[0], length / 2))
            elif kind in ("sphere", "ellipsoid"):
                radii = size if kind == "ellipsoid" else (size[0], size[0], size[0])
                spheres.append(
                    SpherePrimitive(
                        pose=pose, size=Vector3(x=2 * radii[0], y=2 * radii[1], z=2 * radii[2]), color=color
                    )
                )
                top = max(top, pos[2] + max(radii))
        if not (cubes or cylinders or spheres):
            continue
        middle = np.mean([g["pos"] for g in geoms], axis=0)
        entities.append(
            SceneEntity(
                timestamp=stamp,
                frame_id=WORLD,
                id=name,
                cubes=cubes,
                cylinders=cylinders,
                spheres=spheres,
                texts=[_label(name, middle, top)],
            )
        )
    return _scene(entities, stamp)
