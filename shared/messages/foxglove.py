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
