"""Reading FrankenBot's MCAP recordings back, finished or cut short by a crash: messages, summaries, gaps, recovery.

Every reader of a recording in FrankenBot (info, replay, the planner's replay backend, the tests and the
benchmarks) goes through `RecordingReader`. It reads the file record by record in file order, as MCAP's
`StreamReader` does, and stops at the first record it cannot read: a file the recorder never finished
(killed, or the machine lost power) is read up to its last complete chunk, and `cut` says where and why.
"""

from __future__ import annotations

import datetime
import json
import os
import struct
from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import zstandard
from mcap.exceptions import McapError
from mcap.reader import make_reader
from mcap.records import Channel, DataEnd, Header, Message, Schema
from mcap.stream_reader import StreamReader
from mcap.writer import CompressionType, Writer

from shared.bus.keys import SIM_ALL, is_sim_key
from shared.errors import FrankenBotError

MAGIC = b"\x89MCAP0\r\n"
RECOVERED = ".recovered"  # `frankenbot recover X.mcap` writes X.recovered.mcap by default
# What mcap and its decompressor raise on a record cut in the middle or overwritten: the end of the
# readable part, not a reason to give up on what came before it.
_UNREADABLE = (McapError, struct.error, ValueError, zstandard.ZstdError)


class RecordingError(FrankenBotError):
    """A file is not an MCAP recording, or a recording cannot be written."""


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


@dataclass(frozen=True)
class Cut:
    """Where a recording that was never finished stops being readable, and why."""

    readable_bytes: int
    size: int
    reason: str

    @property
    def unread_bytes(self) -> int:
        return self.size - self.readable_bytes

    def as_dict(self) -> dict[str, Any]:
        return {"reason": self.reason, "readable_bytes": self.readable_bytes, "unread_bytes": self.unread_bytes}


class RecordingReader:
    """One MCAP file, read record by record in file order up to its footer or to the cut.

    `records()` may be iterated once. While it runs, `schemas` and `channels` fill up; once it is
    exhausted, `finished` says whether the file reached its footer and `cut` (for one that did not) where
    the readable part ends.
    """

    def __init__(self, path: Path) -> None:
        self.path = path
        self.header: Header | None = None
        self.schemas: dict[int, Schema] = {}
        self.channels: dict[int, Channel] = {}
        self.finished = False
        self.cut: Cut | None = None

    def records(self) -> Iterator[Schema | Channel | Message]:
        """The schemas, channels and messages of the data section, in file order.

        Raises:
            RecordingError: the file does not start as an MCAP file does (a file cut inside its first
                8 bytes, an empty one included, reads as a cut recording with nothing in it).
        """
        with self.path.open("rb") as f:
            size = os.fstat(f.fileno()).st_size
            head = f.read(len(MAGIC))
            if head != MAGIC:
                if MAGIC.startswith(head):
                    self.cut = Cut(0, size, "nothing was flushed: the file ends before its header")
                    return
                raise RecordingError(f"{self.path} is not an MCAP recording (it does not start with MCAP's magic)")
            f.seek(0)
            records = StreamReader(f, validate_crcs=True).records
            good = len(MAGIC)  # the file is readable up to here
            data_end = False
            while True:
                try:
                    record = next(records)
                except StopIteration:  # after the footer and the closing magic
                    self.finished = True
                    break
                except _UNREADABLE as exc:
                    self.cut = Cut(good, size, _why(good, size, data_end, exc))
                    return
                if isinstance(record, Header):
                    self.header = record
                elif isinstance(record, Schema):
                    self.schemas[record.id] = record
                    if not data_end:
                        yield record
                elif isinstance(record, Channel):
                    self.channels[record.id] = record
                    if not data_end:
                        yield record
                elif isinstance(record, Message):
                    if record.channel_id not in self.channels:
                        self.cut = Cut(
                            good,
                            size,
                            f"a message at byte {good} names channel {record.channel_id}, "
                            "which no record before it declares",
                        )
                        return
                    yield record
                elif isinstance(record, DataEnd):
                    data_end = True
                good = f.tell()
            if not self.finished:  # the stream ended without a footer and without an error
                self.cut = Cut(good, size, "the file has no footer")

    def messages(self) -> Iterator[tuple[Channel, Message]]:
        """Every readable message with its channel, in file order."""
        for record in self.records():
            if isinstance(record, Message):
                yield self.channels[record.channel_id], record

    def recorded(self, topics: Callable[[str], bool] | None = None) -> Iterator[Recorded]:
        """Every readable message as a `Recorded`, in file order; with `topics`, only those on a topic it keeps
        (decided on the channel, before the message becomes a Recorded)."""
        for channel, message in self.messages():
            if topics is None or topics(channel.topic):
                yield _recorded(channel, message)


def _why(good: int, size: int, data_end: bool, exc: Exception) -> str:
    if data_end:
        return "cut in its summary, after every message: the recorder was stopped while finishing the file"
    if good == size:
        return "no footer after the last complete chunk: the recorder did not finish the file"
    detail = str(exc) or type(exc).__name__
    return f"the record at byte {good} is incomplete or damaged, so nothing after it is read: {detail}"


def _recorded(channel: Channel, message: Message) -> Recorded:
    return Recorded(
        topic=channel.topic,
        source=channel.metadata.get("source", "unknown"),
        schema=channel.metadata.get("schema", ""),
        sequence=message.sequence,
        log_time=message.log_time,
        publish_time=message.publish_time,
        data=message.data,
    )


def read_recording(path: Path) -> Iterator[Recorded]:
    """Every readable message of one recording in log-time order (a cut file: up to its last complete chunk)."""
    return iter(sorted(RecordingReader(path).recorded(), key=lambda m: m.log_time))


def recording_files(paths: Iterable[Path]) -> list[Path]:
    """The recordings that files and directories name, in order; a directory gives its *.mcap in name order.

    In a directory, X.recovered.mcap (what `frankenbot recover` writes) stands in for X.mcap: both hold the
    same messages. Rolled files are named by their start, so name order is time order.

    Raises:
        RecordingError: a path does not exist, or a directory holds no recording.
    """
    files: list[Path] = []
    for path in paths:
        if path.is_dir():
            found = sorted(path.glob("*.mcap"))
            names = {p.name for p in found}
            found = [p for p in found if p.name.removesuffix(".mcap") + RECOVERED + ".mcap" not in names]
            if not found:
                raise RecordingError(f"{path} holds no recording (*.mcap)")
            files.extend(found)
        elif path.is_file():
            files.append(path)
        else:
            raise RecordingError(f"no such recording: {path}")
    return files


class BrainTopics:
    """A topic filter for `read_recordings` that keeps what the brain may read: nothing that intersects fb/sim/**
    (the simulator's answer key, which a recording holds like any other key). It counts what it left, by topic,
    so that a reader can say so (`summary`)."""

    def __init__(self) -> None:
        self.left: dict[str, int] = {}

    def __call__(self, topic: str) -> bool:
        if is_sim_key(topic):
            self.left[topic] = self.left.get(topic, 0) + 1
            return False
        return True

    def summary(self) -> str:
        """What was left in the recordings, in words ('' when nothing was)."""
        if not self.left:
            return ""
        topics = sorted(self.left)
        listed = ", ".join(topics[:8]) + (" ..." if len(topics) > 8 else "")
        return (
            f"left {sum(self.left.values())} messages on {len(topics)} topics under {SIM_ALL} (the simulator's "
            f"answer key) in the recording: {listed}"
        )


def read_recordings(paths: Sequence[Path], topics: Callable[[str], bool] | None = None) -> list[Recorded]:
    """Every readable message of several recordings (rolled files of one run, say), merged in log-time order;
    with `topics`, only the messages on a topic it keeps."""
    messages: list[Recorded] = []
    for path in paths:
        messages.extend(RecordingReader(path).recorded(topics))
    messages.sort(key=lambda m: m.log_time)
    return messages


def _iso(ns: int) -> str:
    return datetime.datetime.fromtimestamp(ns / 1e9, datetime.UTC).isoformat(timespec="milliseconds")


def _report(
    path: Path, messages: int, schemas: int, channels: int, topics: dict[str, int], t0: int, t1: int, cut: Cut | None
) -> dict[str, Any]:
    return {
        "file": str(path),
        "finished": cut is None,
        "cut": cut.as_dict() if cut is not None else None,
        "messages": messages,
        "channels": channels,
        "schemas": schemas,
        "topics": topics,
        "start": _iso(t0) if messages else None,
        "end": _iso(t1) if messages else None,
        "duration_s": (t1 - t0) / 1e9 if messages else 0.0,
    }


def summarize(path: Path) -> dict[str, Any]:
    """Messages, channels, topics and time range of a recording; whether it was finished, and if not, its cut.

    A finished file is summarized from its summary section; one without (cut short) is read to the cut.

    Raises:
        RecordingError: the file is not an MCAP recording.
    """
    summary = None
    try:
        with path.open("rb") as f:
            summary = make_reader(f).get_summary()
    except (*_UNREADABLE, OSError):  # no footer to seek to: read it record by record below
        summary = None
    if summary is not None and summary.statistics is not None:
        stats = summary.statistics
        topics: dict[str, int] = {}
        for cid, count in stats.channel_message_counts.items():
            topic = summary.channels[cid].topic
            topics[topic] = topics.get(topic, 0) + count
        return _report(
            path,
            stats.message_count,
            stats.schema_count,
            stats.channel_count,
            topics,
            stats.message_start_time,
            stats.message_end_time,
            None,
        )
    reader = RecordingReader(path)
    counts: dict[str, int] = {}
    n, t0, t1 = 0, 0, 0
    for channel, message in reader.messages():
        counts[channel.topic] = counts.get(channel.topic, 0) + 1
        t0 = message.log_time if n == 0 else min(t0, message.log_time)
        t1 = max(t1, message.log_time)
        n += 1
    return _report(path, n, len(reader.schemas), len(reader.channels), counts, t0, t1, reader.cut)


def recovered_path(path: Path) -> Path:
    """Where `frankenbot recover` writes by default: X.mcap → X.recovered.mcap, beside it."""
    return path.with_name(path.name.removesuffix(".mcap") + RECOVERED + ".mcap")


def recover(path: Path, out: Path, chunk_bytes: int = 1024 * 1024) -> dict[str, Any]:
    """Write a finished copy of `path` at `out`: its schemas, channels and every readable message, with a summary.

    The copy keeps each message's channel, sequence, log and publish time; ids are renumbered in order.
    It is written beside `out` and renamed into place once finished. Returns `out`'s summary, and the cut
    of the source (None when the source was already finished) under "source_cut".

    Raises:
        RecordingError: the source is not an MCAP recording, or `out` exists or is the source.
    """
    if out.exists():
        raise RecordingError(f"{out} exists already; name another output with -o")
    partial = out.with_name(out.name + ".part")
    reader = RecordingReader(path)
    try:
        with partial.open("wb") as f:
            writer = Writer(f, chunk_size=chunk_bytes, compression=CompressionType.ZSTD)
            writer.start(profile="", library="frankenbot recover")
            schema_ids: dict[int, int] = {}
            channel_ids: dict[int, int] = {}
            for record in reader.records():
                if isinstance(record, Schema):
                    schema_ids[record.id] = writer.register_schema(record.name, record.encoding, record.data)
                elif isinstance(record, Channel):
                    channel_ids[record.id] = writer.register_channel(
                        record.topic, record.message_encoding, schema_ids.get(record.schema_id, 0), record.metadata
                    )
                else:
                    writer.add_message(
                        channel_ids[record.channel_id],
                        log_time=record.log_time,
                        data=record.data,
                        publish_time=record.publish_time,
                        sequence=record.sequence,
                    )
            cut = reader.cut.reason if reader.cut is not None else ""
            writer.add_metadata("frankenbot.recovered", {"source": path.name, "cut": cut})
            writer.finish()
        partial.replace(out)
    finally:
        partial.unlink(missing_ok=True)
    report = summarize(out)
    report["source"] = str(path)
    report["source_cut"] = reader.cut.as_dict() if reader.cut is not None else None
    return report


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
