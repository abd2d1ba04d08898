"""The recorder through the real thing: a Zenoh router on loopback, the recorder process, a test client publishing
task events at a steady rate; then `kill -9` of the recorder, and the `frankenbot` command reading, recovering and
replaying what it left. Also roll-over by time and by size, and a replay across the rolled files."""

from __future__ import annotations

import asyncio
import contextlib
import itertools
import json
import os
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from mcap.reader import make_reader

from services.cluster import REPO, router
from shared.bus import Envelope, ZenohBus, keys
from shared.messages import TaskEvent
from shared.recording import Recorded, read_recordings, recording_files, summarize
from tests.services.util import wait_alive

pytestmark = [pytest.mark.bus, pytest.mark.timeout(240)]

RATE_HZ = 100  # about a task's rate on the bus (state 50 Hz, scene 20 Hz, camera 2 x 5 Hz, events, heartbeats)
TASK = "t1"


def env_for(endpoint: str, record_dir: Path, **extra: str) -> dict[str, str]:
    return {
        **os.environ,
        "FB_ZENOH_CONNECT": endpoint,
        "FB_RECORD_DIR": str(record_dir),
        "FB_LOG_LEVEL": "WARNING",
        "PYTHONPATH": str(REPO),
        **extra,
    }


@contextlib.contextmanager
def recorder(endpoint: str, record_dir: Path, **extra: str) -> Iterator[subprocess.Popen[bytes]]:
    """`python -m services.recorder` as `make up` starts it; killed at the end if a test left it running."""
    proc = subprocess.Popen(
        [sys.executable, "-m", "services.recorder"], cwd=REPO, env=env_for(endpoint, record_dir, **extra)
    )
    try:
        yield proc
    finally:
        if proc.poll() is None:
            proc.kill()
        proc.wait(timeout=10)


def frankenbot(endpoint: str, record_dir: Path, *args: str) -> subprocess.CompletedProcess[str]:
    """The `frankenbot` command (services.cli, as pyproject's script runs it) in its own process."""
    return subprocess.run(
        [sys.executable, "-m", "services.cli", *args],
        cwd=REPO,
        env=env_for(endpoint, record_dir),
        capture_output=True,
        text=True,
        timeout=120,
    )


def ours(messages: list[Recorded]) -> list[Recorded]:
    return [m for m in messages if m.topic == keys.task_event(TASK) and m.source.startswith("test/")]


def readable(record_dir: Path) -> list[Recorded]:
    """The test's messages that the recorder's files hold right now (the open file read up to its last chunk)."""
    files = sorted(record_dir.glob("*.mcap"))
    return ours(read_recordings(files)) if files else []


async def until(cond: Any, timeout_s: float, what: str) -> Any:
    deadline = time.monotonic() + timeout_s
    while True:
        got = cond()
        if got:
            return got
        assert time.monotonic() < deadline, f"{what} not within {timeout_s} s"
        await asyncio.sleep(0.05)


async def recorder_listens(bus: ZenohBus, record_dir: Path) -> None:
    """Until a warm-up sample is on disk: the recorder's subscription has reached this session through the router."""
    await wait_alive(bus, {"recorder"}, 60)
    warm = keys.task_event("warm-up")
    n = 0
    deadline = time.monotonic() + 60
    while not any(m.topic == warm for f in sorted(record_dir.glob("*.mcap")) for m in read_recordings([f])):
        assert time.monotonic() < deadline, "the recorder wrote no warm-up sample within 60 s"
        await bus.publish(warm, TaskEvent(task_id="warm-up", kind="info", message=str(n)))
        n += 1
        await asyncio.sleep(0.1)


class Steady:
    """Publishes numbered task events at RATE_HZ (paced by the loop's clock) until stopped or `n` are out."""

    def __init__(self, bus: ZenohBus, n: int | None = None) -> None:
        self.bus = bus
        self.n = n
        self.sent: list[bytes] = []
        self.stopped = False

    async def run(self) -> None:
        t0 = time.monotonic()
        while not self.stopped and (self.n is None or len(self.sent) < self.n):
            i = len(self.sent)
            ev = TaskEvent(task_id=TASK, kind="info", message=str(i))
            await self.bus.publish(keys.task_event(TASK), ev)
            self.sent.append(ev.to_bytes())
            delay = t0 + (i + 1) / RATE_HZ - time.monotonic()
            await asyncio.sleep(max(delay, 0))


def assert_a_gap_free_prefix(got: list[Recorded], sent: list[bytes]) -> None:
    assert [m.sequence for m in got] == list(range(len(got))), "a gap or a reordering in what was kept"
    assert [m.data for m in got] == sent[: len(got)]


async def test_a_recording_cut_by_kill_9_is_read_and_recovered(tmp_path: Path) -> None:
    record_dir = tmp_path / "recordings"
    n = 300
    with router() as endpoint, recorder(endpoint, record_dir) as proc:
        bus = await ZenohBus.connect("test", [endpoint], timeout_s=30)
        try:
            await recorder_listens(bus, record_dir)
            pub = Steady(bus, n)
            await pub.run()
            # Until the recorder has flushed every one of them (it flushes each FB_RECORD_FLUSH_S).
            await until(lambda: len(readable(record_dir)) >= n, 60, f"all {n} messages on disk")
            proc.send_signal(signal.SIGKILL)
            assert proc.wait(timeout=10) == -signal.SIGKILL
        finally:
            await bus.close()
        [cut] = sorted(record_dir.glob("*.mcap"))
        info = frankenbot(endpoint, record_dir, "info", str(cut))
    assert info.returncode == 0, info.stderr
    summary = json.loads(info.stdout)
    assert summary["finished"] is False and summary["cut"]["reason"], summary
    assert summary["topics"][keys.task_event(TASK)] == n
    assert summary["start"] < summary["end"] and summary["channels"] >= 2  # warm-up, ours, the heartbeats
    assert "cut short" in info.stderr

    out = tmp_path / "recovered.mcap"
    rec = frankenbot("tcp/127.0.0.1:1", record_dir, "recover", str(cut), "-o", str(out))
    assert rec.returncode == 0, rec.stderr
    report = json.loads(rec.stdout)
    assert report["finished"] is True and report["messages"] == summary["messages"]
    with out.open("rb") as f:  # the standard reader, which refuses the cut file, takes the copy
        reader = make_reader(f)
        stats = reader.get_summary()
        assert stats is not None and stats.statistics is not None
        assert stats.statistics.message_count == summary["messages"]
        kept = [(m.sequence, m.data) for _, _, m in reader.iter_messages(topics=[keys.task_event(TASK)])]
    assert kept == list(enumerate(pub.sent))
    assert_a_gap_free_prefix(ours(read_recordings([cut])), pub.sent)


async def test_a_kill_9_while_publishing_loses_only_what_was_not_flushed(tmp_path: Path) -> None:
    record_dir = tmp_path / "recordings"
    with router() as endpoint, recorder(endpoint, record_dir) as proc:
        bus = await ZenohBus.connect("test", [endpoint], timeout_s=30)
        try:
            await recorder_listens(bus, record_dir)
            pub = Steady(bus)
            publishing = asyncio.create_task(pub.run())
            # Kill right after a flush was seen on disk, while messages are still going out.
            seen = len(await until(lambda: readable(record_dir) or None, 60, "a first flushed chunk"))
            seen = len(await until(lambda: (r := readable(record_dir)) and len(r) > seen and r, 60, "a second flush"))
            proc.send_signal(signal.SIGKILL)
            proc.wait(timeout=10)
            published = len(pub.sent)
            pub.stopped = True
            await publishing
        finally:
            await bus.close()
    got = readable(record_dir)
    lost = published - len(got)
    assert seen <= len(got) <= published, (seen, len(got), published)  # nothing flushed is lost
    assert_a_gap_free_prefix(got, pub.sent)
    print(f"published {published} before the kill, {len(got)} readable, {lost} lost (at {RATE_HZ} msg/s)")


async def test_files_roll_over_and_a_task_across_them_replays(tmp_path: Path) -> None:
    record_dir = tmp_path / "recordings"
    n = 300
    roll = {"FB_RECORD_ROLL_S": "1", "FB_RECORD_ROLL_MB": "0.02", "FB_RECORD_CHUNK_KB": "4", "FB_RECORD_FLUSH_S": "0.2"}
    with router() as endpoint:
        with recorder(endpoint, record_dir, **roll) as proc:
            bus = await ZenohBus.connect("test", [endpoint], timeout_s=30)
            try:
                await recorder_listens(bus, record_dir)
                pub = Steady(bus, n)
                await pub.run()
                await until(lambda: len(readable(record_dir)) >= n, 60, f"all {n} messages on disk")
                proc.send_signal(signal.SIGTERM)  # stopped as Ctrl-C stops it: the open file is finished too
                assert proc.wait(timeout=30) == 0
            finally:
                await bus.close()
        files = sorted(record_dir.glob("*.mcap"))
        assert len(files) >= 3, files  # 3 s of messages, a new file every second
        spans = []
        for f in files:
            s = summarize(f)
            assert s["finished"] is True, s
            assert s["messages"] > 0 and s["start"] is not None
            spans.append((s["start"], s["end"]))
        assert spans == sorted(spans) and all(a[1] <= b[0] for a, b in itertools.pairwise(spans))
        per_file = [len(ours(read_recordings([f]))) for f in files]
        assert sum(1 for k in per_file if k) >= 2, per_file  # the task's messages span several files
        assert_a_gap_free_prefix(ours(read_recordings(recording_files([record_dir]))), pub.sent)
        assert len(ours(read_recordings(files))) == n

        # `frankenbot replay` of the folder puts the whole task back on the bus, in order.
        listener = await ZenohBus.connect("listener", [endpoint], timeout_s=30)
        try:
            heard: list[bytes] = []

            def on_event(env: Envelope) -> None:
                heard.append(env.payload)

            listener.subscribe(keys.task_event(TASK), on_event)
            replayed = await asyncio.to_thread(
                frankenbot, endpoint, record_dir, "replay", str(record_dir), "--speed", "0", "--wait", "1",
                "--topic", keys.task_event(TASK),
            )  # fmt: skip
            assert replayed.returncode == 0, replayed.stderr
            assert f"replayed {n} messages from {len(files)} file(s)" in replayed.stdout
            await until(lambda: len(heard) >= n, 30, "the replayed task")
        finally:
            await listener.close()
    assert heard == pub.sent
