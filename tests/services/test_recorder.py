"""MCAP recording: writing envelopes, reading them back, summaries, sequence gaps, cut files, recovery, roll-over
and replay."""

from __future__ import annotations

import asyncio
import json
import shutil
import time
from pathlib import Path

import pytest
from mcap.reader import make_reader

from services.recorder.core import McapRecorder, RollingRecorder, new_recording_path
from services.recorder.replay import replay, select
from shared.bus import Envelope, MemoryBus, MemoryHub, Meta, Role, keys
from shared.messages import Heartbeat, Message, TaskEvent, TaskRequest, message_type
from shared.recording import (
    RecordingError,
    RecordingReader,
    read_recording,
    read_recordings,
    recording_files,
    recover,
    recovered_path,
    sequence_gaps,
    summarize,
)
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


def event(feed: Feed, i: int, key: str | None = None) -> Envelope:
    return feed.env("executor/1", key or keys.task_event("t1"), TaskEvent(task_id="t1", kind="info", message=str(i)))


def three_chunks(path: Path) -> tuple[list[int], list[int], Feed]:
    """A file the recorder flushed three times (3, 4 and 2 messages) and then finished: its size after each."""
    rec = McapRecorder(path)
    feed = Feed()
    sizes, counts, i = [], [], 0
    for n in (3, 4, 2):
        for _ in range(n):
            rec.write(event(feed, i))
            i += 1
        rec.flush()
        sizes.append(path.stat().st_size)
        counts.append(i)
    rec.finish()
    return sizes, counts, feed


def test_a_cut_at_any_byte_reads_the_chunks_before_it(tmp_path: Path) -> None:
    path = tmp_path / "live.mcap"
    sizes, counts, feed = three_chunks(path)
    data = path.read_bytes()
    cut = tmp_path / "cut.mcap"
    last = 0
    near = {at + d for at in (8, *sizes, len(data)) for d in range(-24, 25)}  # around each boundary, every byte
    for at in sorted({*range(0, len(data), 17), *near} & set(range(len(data) + 1))):
        cut.write_bytes(data[:at])
        reader = RecordingReader(cut)
        got = [m.json()["message"] for m in reader.recorded()]
        assert got == [str(i) for i in range(len(got))], at  # a prefix, in order, whatever the cut
        assert len(got) >= last, at  # more file never reads less
        last = len(got)
        if at in sizes:
            assert len(got) == counts[sizes.index(at)], at  # everything flushed before the cut
        assert reader.finished == (at == len(data)), at
        assert (reader.cut is None) == reader.finished, at
        if reader.cut is not None:
            assert reader.cut.size == at and 0 <= reader.cut.readable_bytes <= at, at
    assert last == len(feed.sent)


def test_a_cut_file_is_summarized_up_to_the_cut(tmp_path: Path) -> None:
    path = tmp_path / "live.mcap"
    sizes, counts, _ = three_chunks(path)
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(path.read_bytes()[: sizes[1] + 20])  # inside the third chunk
    s = summarize(cut)
    assert s["finished"] is False
    assert s["cut"]["readable_bytes"] == sizes[1] and s["cut"]["unread_bytes"] == 20
    assert "incomplete or damaged" in s["cut"]["reason"]
    assert s["messages"] == counts[1] == 7 and s["topics"] == {"fb/task/t1/event": 7}
    assert (s["channels"], s["schemas"]) == (1, 1)
    assert s["start"] == "2023-11-14T22:13:20.000+00:00"  # T0 in UTC
    assert s["duration_s"] == pytest.approx(6 * STEP / 1e9)
    cut.write_bytes(path.read_bytes()[: sizes[2]])  # right after the last flush: only the footer is missing
    s = summarize(cut)
    assert s["messages"] == 9 and s["cut"]["unread_bytes"] == 0 and "no footer" in s["cut"]["reason"]
    finished = summarize(path)
    assert finished["finished"] is True and finished["cut"] is None and finished["messages"] == 9


def test_an_empty_file_is_a_cut_recording_and_text_is_an_error(tmp_path: Path) -> None:
    empty = tmp_path / "empty.mcap"
    empty.write_bytes(b"")
    s = summarize(empty)
    assert s["messages"] == 0 and s["finished"] is False and s["start"] is None
    assert "nothing was flushed" in s["cut"]["reason"]
    text = tmp_path / "notes.mcap"
    text.write_text("not an mcap file\n")
    with pytest.raises(RecordingError, match="not an MCAP recording"):
        summarize(text)
    with pytest.raises(RecordingError, match="not an MCAP recording"):
        list(read_recording(text))


def test_a_recording_has_its_header_on_disk_before_the_first_flush(tmp_path: Path) -> None:
    rec = McapRecorder(tmp_path / "new.mcap")
    rec.write(event(Feed(), 0))
    s = summarize(rec.path)  # as a crash right now would leave it: a valid, empty MCAP
    assert s["messages"] == 0 and "no footer" in s["cut"]["reason"]
    rec.finish()


def test_recover_writes_a_finished_copy_a_standard_reader_accepts(tmp_path: Path) -> None:
    path = tmp_path / "live.mcap"
    rec = McapRecorder(path)
    feed = Feed()
    episode(rec, feed)
    rec.flush()
    cut = tmp_path / "fb-cut.mcap"
    shutil.copy(path, cut)
    rec.finish()
    out = recovered_path(cut)
    assert out.name == "fb-cut.recovered.mcap"
    report = recover(cut, out)
    assert report["finished"] is True and report["messages"] == 13 and report["channels"] == 6
    assert report["source"] == str(cut) and "no footer" in report["source_cut"]["reason"]
    assert not out.with_name(out.name + ".part").exists()
    with out.open("rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        assert summary is not None and summary.statistics is not None
        assert summary.statistics.message_count == 13
        got = [
            (c.topic, c.metadata, m.sequence, m.log_time, m.publish_time, m.data) for _, c, m in reader.iter_messages()
        ]
    want = [
        (e.key, {"source": e.meta.source, "schema": e.meta.schema}, e.meta.seq, e.received_ns, e.meta.ts_ns, e.payload)
        for e in feed.sent
        if e.meta is not None
    ]
    assert got == want
    with path.open("rb") as f:
        original = make_reader(f).get_summary()
    assert original is not None
    assert sorted((s.name, s.data) for s in summary.schemas.values()) == sorted(
        (s.name, s.data) for s in original.schemas.values()
    )
    with pytest.raises(RecordingError, match="exists already"):
        recover(cut, out)


def test_new_file_names_sort_in_the_order_they_were_made(tmp_path: Path) -> None:
    made = []
    for now in (1_700_000_000.9995, 1_700_000_000.9995, 1_700_000_000.9995, 1_700_000_001.0, 1_700_000_001.0004):
        path = new_recording_path(tmp_path, now)
        path.touch()
        made.append(path)
    assert len(set(made)) == 5
    assert sorted(made) == made
    assert made[0].name == "fb-20231114-221321-000.mcap"  # UTC, milliseconds
    assert made[3].name == "fb-20231114-221321-003.mcap"  # 001 and 002 were taken by the same-moment files


class FakeClock:
    def __init__(self, t: float) -> None:
        self.t = t

    def __call__(self) -> float:
        return self.t


def test_files_roll_over_by_time(tmp_path: Path) -> None:
    clock = FakeClock(1_700_000_000.0)
    rec = RollingRecorder(tmp_path, roll_s=10.0, clock=clock)
    feed = Feed()
    rolled = []
    for i in range(25):
        rolled.append(rec.write(event(feed, i)))
        clock.t += 1.0  # one message a second
    rec.finish()
    assert [p is not None for p in rolled].count(True) == 2  # the 11th and the 21st start new files
    assert rolled[10] == rec.paths[1] and rolled[20] == rec.paths[2]
    assert sorted(tmp_path.glob("*.mcap")) == rec.paths
    assert [summarize(p)["messages"] for p in rec.paths] == [10, 10, 5]
    assert all(summarize(p)["finished"] for p in rec.paths)
    assert rec.messages == 25
    assert [m.json()["message"] for m in read_recordings(recording_files([tmp_path]))] == [str(i) for i in range(25)]


def test_files_roll_over_by_size_within_a_chunk(tmp_path: Path) -> None:
    rec = RollingRecorder(tmp_path, roll_bytes=4000, chunk_bytes=1000)
    feed = Feed()
    for i in range(200):
        rec.write(event(feed, i))
    rec.finish()
    assert len(rec.paths) >= 3
    for p in rec.paths[:-1]:
        assert 4000 <= p.stat().st_size < 4000 + 3 * 1000 + 1500  # two chunks over at most, and the summary
    counts = [summarize(p)["messages"] for p in rec.paths]
    assert sum(counts) == 200 and all(counts)
    assert len(read_recordings(rec.paths)) == 200


def test_a_quiet_bus_rolls_no_empty_file(tmp_path: Path) -> None:
    clock = FakeClock(1_700_000_000.0)
    rec = RollingRecorder(tmp_path, roll_s=1.0, clock=clock)
    clock.t += 100
    rec.flush()
    rec.write(event(Feed(), 0))  # the open file is old, but holds nothing yet: this goes into it
    rec.finish()
    assert rec.paths == sorted(tmp_path.glob("*.mcap")) and len(rec.paths) == 1


def test_recording_files_of_a_folder(tmp_path: Path) -> None:
    for name in ("fb-2.mcap", "fb-1.mcap", "fb-3.mcap", "fb-3.recovered.mcap", "notes.txt"):
        (tmp_path / name).touch()
    other = tmp_path / "sub"
    other.mkdir()
    (other / "x.mcap").touch()
    assert [p.name for p in recording_files([tmp_path, other / "x.mcap"])] == [
        "fb-1.mcap",
        "fb-2.mcap",
        "fb-3.recovered.mcap",  # stands in for the cut fb-3.mcap it was recovered from
        "x.mcap",
    ]
    with pytest.raises(RecordingError, match="no such recording"):
        recording_files([tmp_path / "nope.mcap"])
    empty = tmp_path / "empty"
    empty.mkdir()
    with pytest.raises(RecordingError, match="holds no recording"):
        recording_files([empty])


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
    sink = MemoryBus(hub, "sink", role=Role.OBSERVER)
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


async def test_replay_across_rolled_files(tmp_path: Path, hub: MemoryHub, probe: Probe) -> None:
    """A task whose messages span two files (and a cut third) replays whole, in order, from the folder."""
    clock = FakeClock(1_700_000_000.0)
    rec = RollingRecorder(tmp_path, roll_s=5.0, clock=clock)
    feed = Feed()
    for i in range(12):
        rec.write(event(feed, i, keys.task_event("t1") if i % 2 else keys.task_event("t2")))
        clock.t += 1.0
    rec.flush()
    shutil.copy(rec.path, tmp_path / "cut.tmp")
    rec.finish()
    (tmp_path / "cut.tmp").replace(rec.path)  # the last file as a crash would leave it
    assert len(rec.paths) == 3 and [summarize(p)["finished"] for p in rec.paths] == [True, True, False]
    bus = MemoryBus(hub, "replay")
    n = await replay(bus, [tmp_path], topics=[keys.task_event("t1")])
    await asyncio.sleep(0.01)
    assert n == 6
    assert [e.decode(TaskEvent).message for e in probe.samples] == ["1", "3", "5", "7", "9", "11"]
    await bus.close()
