"""Writing bus samples into MCAP; no Zenoh in here. Reading recordings back is shared.recording."""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import IO

from mcap.writer import CompressionType, Writer

from shared.bus import Envelope
from shared.messages import message_type

UNKNOWN_SCHEMA = {"title": "fb.Unknown", "type": "object", "$comment": "payload of an unregistered schema"}


def new_recording_path(record_dir: Path, now: float | None = None) -> Path:
    """A fresh file name for this run: fb-YYYYmmdd-HHMMSS[-N].mcap."""
    record_dir.mkdir(parents=True, exist_ok=True)
    stamp = time.strftime("%Y%m%d-%H%M%S", time.localtime(now if now is not None else time.time()))
    path = record_dir / f"fb-{stamp}.mcap"
    n = 1
    while path.exists():
        path = record_dir / f"fb-{stamp}-{n}.mcap"
        n += 1
    return path


class McapRecorder:
    """One MCAP file: zstd chunks, JSON messages, the JSON Schema of each message model.

    A channel is a (key, source) pair whose topic is the Zenoh key, so each publisher's sequence numbers
    stay contiguous within its channel; with one publisher per key that is one channel per key.
    """

    def __init__(self, path: Path) -> None:
        self.path = path
        self._file: IO[bytes] = path.open("wb")
        self._writer = Writer(self._file, compression=CompressionType.ZSTD)
        self._writer.start(profile="", library="frankenbot")
        self._schemas: dict[str, int] = {}
        self._channels: dict[tuple[str, str], int] = {}
        self.messages = 0
        self.finished = False

    def _schema_id(self, schema: str) -> int:
        sid = self._schemas.get(schema)
        if sid is None:
            model = message_type(schema) if schema else None
            body = model.json_schema() if model is not None else dict(UNKNOWN_SCHEMA, title=schema or "fb.Unknown")
            sid = self._writer.register_schema(
                name=model.SCHEMA if model is not None else (schema or "fb.Unknown"),
                encoding="jsonschema",
                data=json.dumps(body).encode(),
            )
            self._schemas[schema] = sid
        return sid

    def write(self, env: Envelope) -> None:
        meta = env.meta
        source = meta.source if meta else "unknown"
        schema = meta.schema if meta else ""
        ch = self._channels.get((env.key, source))
        if ch is None:
            ch = self._writer.register_channel(
                topic=env.key,
                message_encoding="json",
                schema_id=self._schema_id(schema),
                metadata={"source": source, "schema": schema},
            )
            self._channels[(env.key, source)] = ch
        self._writer.add_message(
            channel_id=ch,
            log_time=env.received_ns,
            data=env.payload,
            publish_time=meta.ts_ns if meta else env.received_ns,
            sequence=(meta.seq if meta else 0) & 0xFFFFFFFF,
        )
        self.messages += 1

    def flush(self) -> None:
        """Close the open chunk and push it to disk, so a crash loses at most one flush period."""
        self._writer.flush()
        self._file.flush()

    def finish(self) -> None:
        if not self.finished:
            self._writer.finish()
            self._file.close()
            self.finished = True

    @property
    def channels(self) -> int:
        return len(self._channels)
