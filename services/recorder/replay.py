"""Replay: republish the messages of MCAP recordings on the bus, as fast as possible or at recorded speed."""

from __future__ import annotations

import asyncio
import time
from collections.abc import Sequence
from pathlib import Path

from shared.bus import Bus
from shared.bus.keys import key_matches
from shared.recording import Recorded, read_recordings, recording_files


def select(messages: list[Recorded], topics: list[str] | None) -> list[Recorded]:
    """The messages whose topic matches one of the key expressions (all when `topics` is empty)."""
    if not topics:
        return messages
    return [m for m in messages if any(key_matches(t, m.topic) for t in topics)]


async def replay(bus: Bus, paths: Path | Sequence[Path], topics: list[str] | None = None, speed: float = 0.0) -> int:
    """Publish every selected message of the recordings on its recorded key; returns how many were published.

    `paths` are files or directories (see shared.recording.recording_files): the files a run rolled over
    to replay as one, merged in log-time order, and a file cut short by a crash up to its last chunk.
    speed 0 publishes as fast as possible; 1.0 keeps the recorded timing; 2.0 is twice as fast.
    The republished samples carry the replay's own attachment (source "replay/...", fresh sequence).
    """
    files = recording_files([paths] if isinstance(paths, Path) else paths)
    messages = select(read_recordings(files), topics)
    if not messages:
        return 0
    t0_rec = messages[0].log_time
    t0 = time.monotonic()
    for m in messages:
        if speed > 0:
            due = (m.log_time - t0_rec) / 1e9 / speed
            delay = due - (time.monotonic() - t0)
            if delay > 0:
                await asyncio.sleep(delay)
        await bus.publish_raw(m.topic, m.data, m.schema)
    return len(messages)
