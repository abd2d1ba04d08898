"""Recorder service: subscribes to fb/** and writes every sample to MCAP files under FB_RECORD_DIR.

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

    async def start(self) -> None:
        self._sub = self.bus.subscribe(keys.ALL, self.on_sample)
        self._flusher = asyncio.create_task(self._flush_loop())
        log.info("recording to %s", self.recorder.path)

    def on_sample(self, env: Envelope) -> None:
        self._last_sample = time.monotonic()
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
            "finished %s: %d messages in %d file(s)",
            self.recorder.path,
            self.recorder.messages,
            len(self.recorder.paths),
        )


if __name__ == "__main__":
    run("recorder", RecorderService)
