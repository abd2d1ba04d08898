"""Foxglove's well-known schemas (the schema name equals the title), so Foxglove shows recordings natively."""

from __future__ import annotations

import math
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field

from shared.messages.base import Message


class FoxgloveTime(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid")
    sec: int
    nsec: int

    @classmethod
    def from_seconds(cls, t: float) -> FoxgloveTime:
        # floor, and carry a rounded-up nanosecond part: 1.9999999999 is (2, 0), not (1, 0); -0.5 is (-1, 5e8).
        sec = math.floor(t)
        nsec = round((t - sec) * 1e9)
        if nsec >= 1_000_000_000:
            sec, nsec = sec + 1, nsec - 1_000_000_000
        return cls(sec=sec, nsec=nsec)


class CompressedImage(Message):
    """Camera RGB frame; Foxglove's well-known schema so recordings show images natively."""

    SCHEMA = "foxglove.CompressedImage"
    timestamp: FoxgloveTime
    frame_id: str
    data: str = Field(description="base64 JPEG")
    format: str = "jpeg"


Mat3 = tuple[float, float, float, float, float, float, float, float, float]
Mat3x4 = tuple[float, float, float, float, float, float, float, float, float, float, float, float]


class CameraCalibration(Message):
    """Camera intrinsics (pinhole, row-major matrices, ROS/OpenCV conventions); Foxglove's well-known schema.

    K: the 3x3 camera matrix (fx 0 cx / 0 fy cy / 0 0 1); R: the rectification rotation (identity for one
    camera); P: the 3x4 projection matrix; D: distortion coefficients of distortion_model (plumb_bob: k1 k2
    t1 t2 k3). The camera's pose is the transform of frame_id, published apart.
    """

    SCHEMA = "foxglove.CameraCalibration"
    timestamp: FoxgloveTime
    frame_id: str
    width: int
    height: int
    distortion_model: str = "plumb_bob"
    D: list[float] = Field(default_factory=list)
    K: Mat3
    R: Mat3 = (1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0)
    P: Mat3x4


class Vector3(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid")
    x: float
    y: float
    z: float


class Quaternion(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid")
    x: float
    y: float
    z: float
    w: float


class FrameTransform(Message):
    """The pose of a child frame in its parent frame; Foxglove's well-known schema: the camera's, the arm's links
    and its tool."""

    SCHEMA = "foxglove.FrameTransform"
    timestamp: FoxgloveTime
    parent_frame_id: str
    child_frame_id: str
    translation: Vector3
    rotation: Quaternion


class RawImage(Message):
    """Camera depth frame (16UC1, millimetres); Foxglove's well-known schema."""

    SCHEMA = "foxglove.RawImage"
    timestamp: FoxgloveTime
    frame_id: str
    width: int
    height: int
    encoding: str = "16UC1"
    step: int
    data: str = Field(description="base64 of little-endian uint16 depth in millimetres")


# --- logs ---
LogLevel = Literal[0, 1, 2, 3, 4, 5]  # unknown, debug, info, warning, error, fatal


class Log(Message):
    """One line of a service's log; Foxglove's well-known schema, so the Log panel shows it."""

    SCHEMA = "foxglove.Log"
    timestamp: FoxgloveTime
    level: LogLevel
    message: str
    name: str = Field(description="the service and the logger that wrote it, e.g. 'executor fb.executor'")
    file: str
    line: int = Field(ge=0)


# --- 3-D scenes ---
class Duration(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid")
    sec: int = 0
    nsec: int = Field(default=0, ge=0, le=999_999_999)


class Pose(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid")
    position: Vector3
    orientation: Quaternion


class Color(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid")
    r: float
    g: float
    b: float
    a: float


class KeyValuePair(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid")
    key: str
    value: str


class _Solid(BaseModel):
    """What Foxglove's solid primitives share: the pose of their centre, their size along each axis, a colour."""

    model_config = ConfigDict(frozen=True, extra="forbid")
    pose: Pose
    size: Vector3
    color: Color


class CubePrimitive(_Solid):
    """A box: its centre's pose and its size along each of its axes."""


class SpherePrimitive(_Solid):
    """An ellipsoid: size is its diameter along each axis."""


class CylinderPrimitive(_Solid):
    """A cylinder along its z axis (a cone where the scales differ); size is its bounding box."""

    bottom_scale: float = 1.0
    top_scale: float = 1.0


class TextPrimitive(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid")
    pose: Pose
    billboard: bool = True
    font_size: float
    scale_invariant: bool = True
    color: Color
    text: str


class SceneEntity(BaseModel):
    """One named thing in a 3-D scene, made of primitives posed in `frame_id`.

    Foxglove's schema requires every primitive list; the arrows, lines, triangles and models FrankenBot never
    draws stay empty.
    """

    model_config = ConfigDict(frozen=True, extra="forbid")
    timestamp: FoxgloveTime
    frame_id: str
    id: str
    lifetime: Duration = Field(default_factory=Duration, description="0: until replaced or deleted")
    frame_locked: bool = False
    metadata: list[KeyValuePair] = Field(default_factory=list)
    arrows: list[dict[str, Any]] = Field(default_factory=list)
    cubes: list[CubePrimitive] = Field(default_factory=list)
    spheres: list[SpherePrimitive] = Field(default_factory=list)
    cylinders: list[CylinderPrimitive] = Field(default_factory=list)
    lines: list[dict[str, Any]] = Field(default_factory=list)
    triangles: list[dict[str, Any]] = Field(default_factory=list)
    texts: list[TextPrimitive] = Field(default_factory=list)
    models: list[dict[str, Any]] = Field(default_factory=list)


class SceneEntityDeletion(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid")
    timestamp: FoxgloveTime
    type: Literal[0, 1] = Field(description="0: the entity named `id`; 1: every entity of the topic")
    id: str = ""


class SceneUpdate(Message):
    """Entities to draw in Foxglove's 3-D view (and deletions first); Foxglove's well-known schema."""

    SCHEMA = "foxglove.SceneUpdate"
    deletions: list[SceneEntityDeletion] = Field(default_factory=list)
    entities: list[SceneEntity] = Field(default_factory=list)
