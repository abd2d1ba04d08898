"""Recorder service: subscribes to fb/** and writes every sample to MCAP files under FB_RECORD_DIR.

Every sample but most camera frames: perception's lossless frames (about 0.5 MB each, 20 per simulated second
while a task runs) are kept at FB_RECORD_FRAMES_HZ per wall second; the rest are counted, and the count logged
when it stops. Perception's scene metadata of every frame is kept.

A new file each run and each roll-over (FB_RECORD_ROLL_MB, FB_RECORD_ROLL_S); the open chunk is written
every FB_RECORD_FLUSH_S, which bounds what a crash loses; SIGTERM/SIGINT finish the file.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import time

from services.recorder.core import RollingRecorder
from shared.bus import Bus, Envelope, Role, keys
from shared.bus.service import run
from shared.settings import Settings

log = logging.getLogger("fb.recorder")

FRAMES_SUFFIX = keys.camera_frames(keys.ANY).rsplit("*", 1)[1]  # "/camera/frames"
QUIET_S = 0.2  # on shutdown, the recorder stops once nothing has arrived for this long...
SETTLE_MAX_S = 5.0  # ...or after this long at most


class RecorderService:
    ROLE = Role.OBSERVER  # it records fb/**, the answer key included

    def __init__(self, bus: Bus, settings: Settings) -> None:
        self.bus = bus
        self.settings = settings
        self.recorder = RollingRecorder(
            settings.record_dir,
            roll_bytes=round(settings.record_roll_mb * 1024 * 1024),
            roll_s=settings.record_roll_s,
            chunk_bytes=settings.record_chunk_kb * 1024,
        )
        self._flusher: asyncio.Task[None] | None = None
        self._last_sample = time.monotonic()
        self._frames_hz = settings.record_frames_hz
        self._next_frame: dict[str, float] = {}  # per frames key: the wall time the next one may be kept
        self.frames_left_out = 0

    async def start(self) -> None:
        self._sub = self.bus.subscribe(keys.ALL, self.on_sample)
        self._flusher = asyncio.create_task(self._flush_loop())
        log.info("recording to %s", self.recorder.path)

    def _left_out(self, env: Envelope) -> bool:
        """A camera frame beyond FB_RECORD_FRAMES_HZ."""
        if not env.key.endswith(FRAMES_SUFFIX):
            return False
        now = self._last_sample
        if self._frames_hz <= 0 or now < self._next_frame.get(env.key, 0.0):
            self.frames_left_out += 1
            return True
        self._next_frame[env.key] = now + 1.0 / self._frames_hz
        return False

    def on_sample(self, env: Envelope) -> None:
        self._last_sample = time.monotonic()
        if self._left_out(env):
            return
        if not self.recorder.finished:
            rolled = self.recorder.write(env)
            if rolled is not None:
                log.info("rolled over to %s", rolled)

    async def _settle(self) -> None:
        """Keep recording what is still in flight: until the bus is quiet for QUIET_S (at most SETTLE_MAX_S)."""
        deadline = time.monotonic() + SETTLE_MAX_S
        while time.monotonic() < deadline and time.monotonic() - self._last_sample < QUIET_S:
            await asyncio.sleep(QUIET_S / 4)
        with contextlib.suppress(TimeoutError):
            await asyncio.wait_for(self._sub.idle(), max(0.1, deadline - time.monotonic()))

    async def _flush_loop(self) -> None:
        while True:
            await asyncio.sleep(self.settings.record_flush_s)
            self.recorder.flush()

    async def stop(self) -> None:
        if self._flusher is not None:
            self._flusher.cancel()
        await self._settle()
        self.recorder.finish()
        log.info(
            "finished %s: %d messages in %d file(s); %d camera frames left out (FB_RECORD_FRAMES_HZ)",
            self.recorder.path,
            self.recorder.messages,
            len(self.recorder.paths),
            self.frames_left_out,
        )


if __name__ == "__main__":
    run("recorder", RecorderService)
