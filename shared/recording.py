"""Reading FrankenBot's MCAP recordings back: messages, summaries, sequence gaps (used by replay and tests)."""

from __future__ import annotations

import json
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from mcap.reader import NonSeekingReader, make_reader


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
