"""Writing bus samples into MCAP and reading them back; no Zenoh in here."""

from __future__ import annotations

import json
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any

from mcap.reader import NonSeekingReader, make_reader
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


@dataclass(frozen=True)
class Recorded:
    """One message read back from a recording."""

    topic: str
    source: str
    schema: str
    sequence: int
    log_time: int
    publish_time: int
    data: bytes

    def json(self) -> Any:
        return json.loads(self.data)


def read_recording(path: Path) -> Iterator[Recorded]:
    """Every message in log-time order; a file cut short by a crash is read in file order up to the cut."""
    with path.open("rb") as f:
        try:
            reader = make_reader(f)
            reader.get_summary()  # raises on a file that never reached finish()
            items = list(reader.iter_messages(log_time_order=True))
        except Exception:  # no summary: a crash cut the file; mcap raises McapError, EndOfFile, struct errors
            items = None
        if items is not None:
            for _schema, channel, message in items:
                yield _recorded(channel, message)
            return
    with path.open("rb") as f:
        try:
            for _schema, channel, message in NonSeekingReader(f).iter_messages(log_time_order=False):
                yield _recorded(channel, message)
        except Exception:
            return  # the cut: everything flushed before it was read


def _recorded(channel: Any, message: Any) -> Recorded:
    return Recorded(
        topic=channel.topic,
        source=channel.metadata.get("source", "unknown"),
        schema=channel.metadata.get("schema", ""),
        sequence=message.sequence,
        log_time=message.log_time,
        publish_time=message.publish_time,
        data=message.data,
    )


def summarize(path: Path) -> dict[str, Any]:
    """Messages, channels and topics of a finished recording, from its summary section."""
    try:
        with path.open("rb") as f:
            summary = make_reader(f).get_summary()
    except Exception as exc:  # mcap raises several types (McapError, struct errors, EndOfFile) on a bad file
        raise ValueError(f"{path} is not a finished MCAP recording: {exc}") from None
    if summary is None or summary.statistics is None:
        raise ValueError(f"{path} has no summary (was it finished?)")
    topics: dict[str, int] = {}
    for cid, count in summary.statistics.channel_message_counts.items():
        topic = summary.channels[cid].topic
        topics[topic] = topics.get(topic, 0) + count
    return {
        "messages": summary.statistics.message_count,
        "channels": summary.statistics.channel_count,
        "schemas": summary.statistics.schema_count,
        "topics": topics,
        "duration_s": (summary.statistics.message_end_time - summary.statistics.message_start_time) / 1e9,
    }


def sequence_gaps(messages: list[Recorded]) -> dict[tuple[str, str], list[tuple[int, int]]]:
    """Per (source, topic): the (expected, got) pairs where a sequence number was skipped."""
    last: dict[tuple[str, str], int] = {}
    gaps: dict[tuple[str, str], list[tuple[int, int]]] = {}
    for m in sorted(messages, key=lambda m: (m.source, m.topic, m.sequence)):
        k = (m.source, m.topic)
        if k in last and m.sequence != last[k] + 1:
            gaps.setdefault(k, []).append((last[k] + 1, m.sequence))
        last[k] = m.sequence
    return gaps
