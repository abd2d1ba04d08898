"""Recorder service: subscribes to fb/** and writes every sample to a new MCAP file under FB_RECORD_DIR."""

from __future__ import annotations

import asyncio
import logging

from services.recorder.core import McapRecorder, new_recording_path
from shared import keys
from shared.bus import Bus, Envelope
from shared.service import run
from shared.settings import Settings

log = logging.getLogger("fb.recorder")


class RecorderService:
    def __init__(self, bus: Bus, settings: Settings) -> None:
        self.bus = bus
        self.settings = settings
        self.recorder = McapRecorder(new_recording_path(settings.record_dir))
        self._flusher: asyncio.Task[None] | None = None

    async def start(self) -> None:
        self.bus.subscribe(keys.ALL, self.on_sample)
        self._flusher = asyncio.create_task(self._flush_loop())
        log.info("recording to %s", self.recorder.path)

    def on_sample(self, env: Envelope) -> None:
        if not self.recorder.finished:  # samples still queued when shutdown began
            self.recorder.write(env)

    async def _flush_loop(self) -> None:
        while True:
            await asyncio.sleep(self.settings.record_flush_s)
            self.recorder.flush()

    async def stop(self) -> None:
        if self._flusher is not None:
            self._flusher.cancel()
        self.recorder.finish()
        log.info(
            "finished %s: %d messages on %d channels",
            self.recorder.path,
            self.recorder.messages,
            self.recorder.channels,
        )


if __name__ == "__main__":
    run("recorder", RecorderService)
