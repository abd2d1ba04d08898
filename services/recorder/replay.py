"""Replay: republish the messages of MCAP recordings on the bus, as fast as possible or at recorded speed.

A recording holds the simulator's answer key (fb/sim/**: true poses, injection labels, verdicts), since the
recorder keeps everything. A replay goes onto the bus the brain reads, or straight to a brain service, so it
republishes only what the brain may read: messages on topics that intersect fb/sim/** are left in the file, not
read into memory and then dropped, and how many were left is logged. The replay's bus is a brain's too (its
role, see shared.bus.roles), so a slip here would be refused by the bus, not published.
"""

from __future__ import annotations

import asyncio
import logging
import time
from collections.abc import Sequence
from pathlib import Path

from shared.bus import Bus
from shared.bus.keys import key_matches
from shared.recording import BrainTopics, Recorded, read_recordings, recording_files

log = logging.getLogger("fb.replay")


def select(messages: list[Recorded], topics: list[str] | None) -> list[Recorded]:
    """The messages whose topic matches one of the key expressions (all when `topics` is empty)."""
    if not topics:
        return messages
    return [m for m in messages if any(key_matches(t, m.topic) for t in topics)]


def load(files: Sequence[Path]) -> list[Recorded]:
    """The messages of the recordings the brain may read, in log-time order; logs what it left in the files."""
    brain = BrainTopics()
    messages = read_recordings(files, brain)
    if brain.left:
        log.info("replay %s", brain.summary())
    return messages


async def replay(bus: Bus, paths: Path | Sequence[Path], topics: list[str] | None = None, speed: float = 0.0) -> int:
    """Publish every selected message of the recordings on its recorded key; returns how many were published.

    `paths` are files or directories (see shared.recording.recording_files): the files a run rolled over
    to replay as one, merged in log-time order, and a file cut short by a crash up to its last chunk.
    Nothing under fb/sim/** is read (see the module's docstring), whatever `topics` asks for.
    speed 0 publishes as fast as possible; 1.0 keeps the recorded timing; 2.0 is twice as fast.
    The republished samples carry the replay's own attachment (source "replay/...", fresh sequence).
    """
    files = recording_files([paths] if isinstance(paths, Path) else paths)
    messages = select(load(files), topics)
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
