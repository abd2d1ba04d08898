"""Writing bus samples into MCAP; no Zenoh in here. Reading recordings back is shared.recording."""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from pathlib import Path
from typing import IO

from mcap.writer import CompressionType, Writer

from shared.bus import Envelope
from shared.messages import message_type

UNKNOWN_SCHEMA = {"title": "fb.Unknown", "type": "object", "$comment": "payload of an unregistered schema"}


def new_recording_path(record_dir: Path, now: float | None = None) -> Path:
    """A fresh file name, by the time the file starts: fb-YYYYmmdd-HHMMSS-mmm.mcap (UTC, milliseconds).

    Name order is time order, across runs and across the files one run rolls over to: a name that is
    taken moves on to the next free millisecond, so a file never sorts before one made earlier.
    """
    record_dir.mkdir(parents=True, exist_ok=True)
    ms = round((now if now is not None else time.time()) * 1000)
    while True:
        stamp = time.strftime("%Y%m%d-%H%M%S", time.gmtime(ms // 1000))
        path = record_dir / f"fb-{stamp}-{ms % 1000:03d}.mcap"
        if not path.exists():
            return path
        ms += 1


class McapRecorder:
    """One MCAP file: zstd chunks, JSON messages, the JSON Schema of each message model.

    A channel is a (key, source) pair whose topic is the Zenoh key, so each publisher's sequence numbers
    stay contiguous within its channel; with one publisher per key that is one channel per key.
    """

    def __init__(self, path: Path, chunk_bytes: int = 1024 * 1024, opened: float | None = None) -> None:
        self.path = path
        self.opened = opened if opened is not None else time.time()
        self._file: IO[bytes] = path.open("wb")
        self._writer = Writer(self._file, chunk_size=chunk_bytes, compression=CompressionType.ZSTD)
        self._writer.start(profile="", library="frankenbot")
        self._file.flush()  # the header is on disk at once: a crash before the first flush leaves an MCAP file
        self._chunk_bytes = chunk_bytes
        self._size = self._file.tell()
        self._unsized = 0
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
        # The file grows a chunk at a time; its position is read again once a chunk's worth has arrived,
        # not on every message.
        self._unsized += len(env.payload)
        if self._unsized >= self._chunk_bytes:
            self._size = self._file.tell()
            self._unsized = 0

    def flush(self) -> None:
        """Write the open chunk out, so a crash loses at most what arrived since (the OS keeps what is written)."""
        if not self.finished:
            self._writer.flush()
            self._file.flush()
            self._size = self._file.tell()
            self._unsized = 0

    @property
    def size(self) -> int:
        """Bytes written to the file, as of the last flush or the last chunk's worth of messages."""
        return self._size

    def finish(self) -> None:
        if not self.finished:
            self._writer.finish()
            self._size = self._file.tell()
            self._file.close()
            self.finished = True

    @property
    def channels(self) -> int:
        return len(self._channels)


class RollingRecorder:
    """The recorder's files: a new one once the open one holds `roll_bytes` or is `roll_s` old (0: never).

    The check comes before each write, so a file is never empty and a quiet bus rolls nothing; a file
    passes `roll_bytes` by about two chunks at most. Each file is finished (summary, footer) when it rolls.
    """

    def __init__(
        self,
        record_dir: Path,
        roll_bytes: int = 0,
        roll_s: float = 0.0,
        chunk_bytes: int = 1024 * 1024,
        clock: Callable[[], float] = time.time,
    ) -> None:
        self.record_dir = record_dir
        self.roll_bytes = roll_bytes
        self.roll_s = roll_s
        self.chunk_bytes = chunk_bytes
        self.clock = clock
        self.paths: list[Path] = []
        self.earlier_messages = 0  # in the files rolled over from
        self.current = self._open()

    def _open(self) -> McapRecorder:
        now = self.clock()
        rec = McapRecorder(new_recording_path(self.record_dir, now), self.chunk_bytes, opened=now)
        self.paths.append(rec.path)
        return rec

    def _due(self) -> bool:
        cur = self.current
        if cur.messages == 0:
            return False
        if self.roll_bytes > 0 and cur.size >= self.roll_bytes:
            return True
        return self.roll_s > 0 and self.clock() - cur.opened >= self.roll_s

    def write(self, env: Envelope) -> Path | None:
        """Record one sample; returns the new file's path when this sample started one."""
        rolled = None
        if self._due():
            self.current.finish()
            self.earlier_messages += self.current.messages
            self.current = self._open()
            rolled = self.current.path
        self.current.write(env)
        return rolled

    def flush(self) -> None:
        self.current.flush()

    def finish(self) -> None:
        self.current.finish()

    @property
    def finished(self) -> bool:
        return self.current.finished

    @property
    def path(self) -> Path:
        return self.current.path

    @property
    def messages(self) -> int:
        """Messages recorded over every file of this run."""
        return self.earlier_messages + self.current.messages
