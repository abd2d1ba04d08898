"""MCAP recording: writing envelopes, reading them back, summaries, sequence gaps, cut files and replay."""

from __future__ import annotations

import asyncio
import json
import shutil
import time
from pathlib import Path

import pytest
from mcap.reader import make_reader

from services.recorder.core import McapRecorder
from services.recorder.replay import replay, select
from shared.bus import Envelope, MemoryBus, MemoryHub, Meta, keys
from shared.messages import Heartbeat, Message, TaskEvent, TaskRequest, message_type
from shared.recording import read_recording, sequence_gaps, summarize
from tests.services.util import Probe

T0 = 1_700_000_000_000_000_000
STEP = 10_000_000  # 10 ms between samples


class Feed:
    """Envelopes as two services would have published them, with their own sequence numbers per key."""

    def __init__(self) -> None:
        self.seq: dict[tuple[str, str], int] = {}
        self.n = 0
        self.sent: list[Envelope] = []

    def env(self, source: str, key: str, msg: Message, skip: int = 0) -> Envelope:
        seq = self.seq.get((source, key), 0) + skip
        self.seq[(source, key)] = seq + 1
        t = T0 + self.n * STEP
        self.n += 1
        env = Envelope(
            key=key, payload=msg.to_bytes(), meta=Meta(source, seq, t - 1000, msg.schema_id()), received_ns=t
        )
        self.sent.append(env)
        return env


def heartbeat(service: str) -> Heartbeat:
    return Heartbeat(service=service, instance="1", pid=1, started_at=0.0, uptime_s=1.0)


def episode(rec: McapRecorder, feed: Feed, gap_at: int | None = None) -> None:
    """Two sources on four keys: 3 + 6 + 2 + 2 samples."""
    rec.write(feed.env("gateway/1", keys.task_request("t1"), TaskRequest(task_id="t1", instruction="pick", robot="r")))
    for i in range(6):
        ev = TaskEvent(task_id="t1", kind="info", message=f"step {i}")
        rec.write(feed.env("executor/1", keys.task_event("t1"), ev, skip=1 if i == gap_at else 0))
    for _ in range(2):
        rec.write(feed.env("gateway/1", keys.heartbeat("gateway", "1"), heartbeat("gateway")))
        rec.write(feed.env("executor/1", keys.heartbeat("executor", "1"), heartbeat("executor")))
    rec.write(feed.env("gateway/1", keys.task_event("t1"), TaskEvent(task_id="t1", kind="status", status="queued")))
    rec.write(feed.env("gateway/1", keys.task_request("t2"), TaskRequest(task_id="t2", instruction="pick", robot="r")))


@pytest.fixture
def recording(tmp_path: Path) -> tuple[Path, Feed]:
    path = tmp_path / "run.mcap"
    rec = McapRecorder(path)
    feed = Feed()
    episode(rec, feed)
    assert rec.messages == 13 and rec.channels == 6
    rec.finish()
    rec.finish()  # twice is harmless
    return path, feed


def test_summary(recording: tuple[Path, Feed]) -> None:
    path, _ = recording
    s = summarize(path)
    assert s["messages"] == 13
    assert s["channels"] == 6  # (key, source) pairs: fb/task/t1/event has two sources
    assert s["schemas"] == 3
    assert s["topics"] == {
        "fb/task/t1/request": 1,
        "fb/task/t1/event": 7,
        "fb/heartbeat/gateway/1": 2,
        "fb/heartbeat/executor/1": 2,
        "fb/task/t2/request": 1,
    }
    assert s["duration_s"] == pytest.approx(12 * STEP / 1e9)


def test_read_back_with_meta(recording: tuple[Path, Feed]) -> None:
    path, feed = recording
    got = list(read_recording(path))
    assert [m.data for m in got] == [e.payload for e in feed.sent]  # log-time order is the write order here
    for m, e in zip(got, feed.sent, strict=True):
        assert e.meta is not None
        assert (m.topic, m.source, m.schema) == (e.key, e.meta.source, e.meta.schema)
        assert (m.sequence, m.publish_time, m.log_time) == (e.meta.seq, e.meta.ts_ns, e.received_ns)
    assert got[1].json()["message"] == "step 0"
    assert [m.sequence for m in got if m.topic == "fb/task/t1/event" and m.source == "executor/1"] == list(range(6))


def test_each_channel_carries_its_json_schema(recording: tuple[Path, Feed]) -> None:
    path, _ = recording
    with path.open("rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None
    for channel in summary.channels.values():
        assert channel.message_encoding == "json"
        schema = summary.schemas[channel.schema_id]
        model = message_type(channel.metadata["schema"])
        assert model is not None
        assert schema.encoding == "jsonschema" and schema.name == model.SCHEMA
        body = json.loads(schema.data)
        assert body["title"] == model.SCHEMA
        assert body == model.json_schema()


def test_unregistered_schema_and_missing_meta(tmp_path: Path) -> None:
    path = tmp_path / "odd.mcap"
    rec = McapRecorder(path)
    rec.write(Envelope(key="fb/x", payload=b'{"a": 1}', meta=Meta("odd/1", 0, T0, "vendor.Thing/3"), received_ns=T0))
    rec.write(Envelope(key="fb/y", payload=b"{}", meta=None, received_ns=T0 + 1))
    rec.finish()
    got = list(read_recording(path))
    assert [(m.topic, m.source, m.schema) for m in got] == [
        ("fb/x", "odd/1", "vendor.Thing/3"),
        ("fb/y", "unknown", ""),
    ]
    assert got[1].publish_time == T0 + 1
    with path.open("rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None
    assert sorted(s.name for s in summary.schemas.values()) == ["fb.Unknown", "vendor.Thing/3"]


def test_no_gaps_in_a_complete_recording(recording: tuple[Path, Feed]) -> None:
    assert sequence_gaps(list(read_recording(recording[0]))) == {}


def test_an_injected_gap_is_found(tmp_path: Path) -> None:
    path = tmp_path / "gap.mcap"
    rec = McapRecorder(path)
    episode(rec, Feed(), gap_at=3)  # the executor's 4th event has sequence 4: number 3 was lost
    rec.finish()
    assert sequence_gaps(list(read_recording(path))) == {("executor/1", "fb/task/t1/event"): [(3, 4)]}


@pytest.mark.parametrize("cut", ["copied after flush", "truncated mid-chunk"])
def test_a_file_cut_short_is_read_up_to_the_cut(tmp_path: Path, cut: str) -> None:
    path = tmp_path / "live.mcap"
    cut_path = tmp_path / "cut.mcap"
    rec = McapRecorder(path)
    feed = Feed()
    for i in range(5):
        rec.write(feed.env("executor/1", keys.task_event("t1"), TaskEvent(task_id="t1", kind="info", message=str(i))))
    rec.flush()
    flushed = path.stat().st_size
    if cut == "copied after flush":
        shutil.copy(path, cut_path)  # what a crash right now would leave
    for i in range(5, 8):
        rec.write(feed.env("executor/1", keys.task_event("t1"), TaskEvent(task_id="t1", kind="info", message=str(i))))
    rec.flush()
    if cut == "truncated mid-chunk":
        second = path.stat().st_size - flushed
        cut_path.write_bytes(path.read_bytes()[: flushed + second // 3])  # inside the second chunk
    rec.finish()
    got = list(read_recording(cut_path))
    assert [m.json()["message"] for m in got] == ["0", "1", "2", "3", "4"]


def test_a_file_cut_short_does_not_raise(tmp_path: Path) -> None:
    path = tmp_path / "live.mcap"
    rec = McapRecorder(path)
    rec.write(Feed().env("executor/1", keys.task_event("t1"), TaskEvent(task_id="t1", kind="info")))
    rec.flush()
    cut = tmp_path / "cut.mcap"
    shutil.copy(path, cut)
    rec.finish()
    list(read_recording(cut))  # whatever it reads, it must not raise
    (tmp_path / "empty.mcap").write_bytes(b"")
    assert list(read_recording(tmp_path / "empty.mcap")) == []


# ---------------------------------------------------------------- replay
async def test_replay_republishes_everything_in_order(
    recording: tuple[Path, Feed], hub: MemoryHub, probe: Probe
) -> None:
    path, feed = recording
    bus = MemoryBus(hub, "replay")
    n = await replay(bus, path)
    await asyncio.sleep(0.01)
    assert n == 13
    assert [(e.key, e.payload) for e in probe.samples] == [(e.key, e.payload) for e in feed.sent]
    for got, sent in zip(probe.samples, feed.sent, strict=True):
        assert got.meta is not None and sent.meta is not None
        assert got.meta.schema == sent.meta.schema and got.meta.source == "replay/mem"
    await bus.close()


async def test_replay_with_a_topic_filter(recording: tuple[Path, Feed], hub: MemoryHub, probe: Probe) -> None:
    path, feed = recording
    bus = MemoryBus(hub, "replay")
    n = await replay(bus, path, topics=[keys.task_event("*"), "fb/heartbeat/gateway/*"])
    await asyncio.sleep(0.01)
    want = [e for e in feed.sent if e.key == "fb/task/t1/event" or e.key == "fb/heartbeat/gateway/1"]
    assert n == len(want) == 9
    assert [e.payload for e in probe.samples] == [e.payload for e in want]
    assert await replay(bus, path, topics=["fb/nothing/**"]) == 0
    await bus.close()


def test_select_without_topics_keeps_all(recording: tuple[Path, Feed]) -> None:
    msgs = list(read_recording(recording[0]))
    assert select(msgs, None) == msgs and select(msgs, []) == msgs


async def test_replay_at_recorded_speed_keeps_the_spacing(recording: tuple[Path, Feed], hub: MemoryHub) -> None:
    path, _ = recording  # 13 samples over 120 ms
    times: list[float] = []
    sink = MemoryBus(hub, "sink")
    sink.subscribe("fb/**", lambda env: times.append(time.monotonic()))
    bus = MemoryBus(hub, "replay")
    t0 = time.monotonic()
    await replay(bus, path, speed=1.0)
    elapsed = time.monotonic() - t0
    assert 0.10 <= elapsed < 1.0
    t0 = time.monotonic()
    await replay(bus, path, speed=4.0)
    assert 0.025 <= time.monotonic() - t0 < elapsed
    t0 = time.monotonic()
    await replay(bus, path, speed=0)
    assert time.monotonic() - t0 < 0.1
    await asyncio.sleep(0.01)
    assert len(times) == 39
    await bus.close()
    await sink.close()
