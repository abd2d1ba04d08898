"""Foxglove's well-known schemas (the schema name equals the title), so Foxglove shows recordings natively."""

from __future__ import annotations

import math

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
    """The pose of a child frame in its parent frame; Foxglove's well-known schema (the camera's, here)."""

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
