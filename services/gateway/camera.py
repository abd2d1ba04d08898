"""Each robot's latest camera frame (fb/robot/<id>/camera/rgb), kept for GET /robots/{id}/camera.jpg and pushed on
GET /robots/{id}/camera as Server-Sent Events, at a bounded rate.

Only the newest frame of each robot is kept: a viewer wants what the camera sees now, and a frame is a few KiB.
"""

from __future__ import annotations

import asyncio
import base64
import binascii
import contextlib
import itertools
from collections import OrderedDict
from dataclasses import dataclass

from shared.errors import BadMessage
from shared.messages import CompressedImage

MAX_ROBOTS = 64  # robots whose frame is kept: what ids appear on the bus cannot make this grow
JPEG_START = b"\xff\xd8"


@dataclass(frozen=True)
class Frame:
    seq: int  # the gateway's count of frames received, over every robot: a later frame has a larger one
    time: float  # when the camera took it (its stamp, seconds)
    jpeg: bytes
    data: str  # the same JPEG, base64, as it came


class Cameras:
    """The latest frame of each robot, and a way to wait for a newer one."""

    def __init__(self) -> None:
        self._frames: OrderedDict[str, Frame] = OrderedDict()
        self._count = itertools.count(1)
        self._arrived = asyncio.Event()

    def put(self, robot: str, image: CompressedImage) -> Frame:
        """Keep `image` as the robot's frame now; BadMessage when it is not a base64 JPEG."""
        if image.format.lower() not in ("jpeg", "jpg"):
            raise BadMessage(f"camera frame of {robot!r} is {image.format!r}; the gateway shows JPEG frames only")
        try:
            jpeg = base64.b64decode(image.data, validate=True)
        except (binascii.Error, ValueError) as exc:
            raise BadMessage(f"camera frame of {robot!r}: its data is not base64 ({exc})") from None
        if not jpeg.startswith(JPEG_START):
            raise BadMessage(f"camera frame of {robot!r}: its data is not a JPEG (no start-of-image marker)")
        stamp = image.timestamp.sec + image.timestamp.nsec / 1e9
        frame = Frame(seq=next(self._count), time=stamp, jpeg=jpeg, data=image.data)
        self._frames[robot] = frame
        self._frames.move_to_end(robot)
        while len(self._frames) > MAX_ROBOTS:
            self._frames.popitem(last=False)
        self._arrived.set()
        self._arrived = asyncio.Event()
        return frame

    def latest(self, robot: str) -> Frame | None:
        return self._frames.get(robot)

    async def newer(self, robot: str, than: int, timeout: float) -> Frame | None:
        """The robot's frame once it is newer than seq `than`; None if none comes within `timeout` seconds."""
        deadline = asyncio.get_running_loop().time() + timeout
        while True:
            frame = self._frames.get(robot)
            if frame is not None and frame.seq > than:
                return frame
            remaining = deadline - asyncio.get_running_loop().time()
            if remaining <= 0:
                return None
            with contextlib.suppress(TimeoutError):
                await asyncio.wait_for(self._arrived.wait(), remaining)
