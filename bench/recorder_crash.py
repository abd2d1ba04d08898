"""What a crash of the recorder costs: messages published vs readable after `kill -9`, and the time window lost.

Starts a router, then for each trial a fresh recorder process; publishes the bus traffic of a task (the streams
and sizes of a recorded block-picking task at the simulator's default rates: robot state 50 Hz of ~340 B, scene
metadata 20 Hz of ~500 B, ground truth 10 Hz of ~650 B, RGB 5 Hz of ~10 kB, depth 5 Hz of ~205 kB, skill
feedback 5 Hz, task events 4 Hz: about 100 messages and 1.1 MB a second), kills the recorder with SIGKILL at a
random moment, and reads what it left with the tolerant reader, then recovers it into a finished copy.
Usage: python -m bench.recorder_crash [--trials 5] [--seed 1] [--flush-s 1.0] [--chunk-kb 1024]
"""

from __future__ import annotations

import argparse
import asyncio
import os
import random
import signal
import statistics
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

from services.cluster import REPO, router
from shared.bus import ZenohBus, keys
from shared.recording import RecordingReader, recover, sequence_gaps

ROBOT = "bench-robot"
# (key, rate in Hz, payload bytes): a task's traffic on the bus
STREAMS = [
    (keys.robot_state(ROBOT), 50.0, 340),
    (keys.perception_scene(ROBOT), 20.0, 500),
    (keys.sim_truth(ROBOT), 10.0, 650),
    (keys.camera_rgb(ROBOT), 5.0, 10_000),
    (keys.camera_depth(ROBOT), 5.0, 205_000),
    (keys.arm_result(ROBOT), 5.0, 600),
    (keys.task_event("bench"), 4.0, 330),
]


def payload(size: int, rng: random.Random) -> bytes:
    """JSON of about `size` bytes that compresses as little as a camera frame's base64 does."""
    return b'{"pad":"' + rng.randbytes(size * 3 // 4).hex().encode()[: max(size - 10, 0)] + b'"}'


@dataclass
class Publisher:
    bus: ZenohBus
    rng: random.Random
    sent: dict[str, int] = field(default_factory=dict)  # per key, how many went out
    last_ns: int = 0
    stopped: bool = False

    async def run(self) -> None:
        bodies = {key: payload(size, self.rng) for key, _, size in STREAMS}
        t0 = time.monotonic()
        due = {key: t0 + self.rng.random() / hz for key, hz, _ in STREAMS}
        period = {key: 1.0 / hz for key, hz, _ in STREAMS}
        while not self.stopped:
            key = min(due, key=due.__getitem__)
            delay = due[key] - time.monotonic()
            if delay > 0:
                await asyncio.sleep(delay)
                if self.stopped:
                    return
            await self.bus.publish_raw(key, bodies[key], "bench.Load/1")
            self.last_ns = time.time_ns()
            self.sent[key] = self.sent.get(key, 0) + 1
            due[key] += period[key]


async def wait_listening(bus: ZenohBus, record_dir: Path, timeout_s: float = 60.0) -> Path:
    """Publish a warm-up sample until the recorder has one on disk; returns the file it writes."""
    key = keys.heartbeat("bench", "warm-up")
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        await bus.publish_raw(key, b"{}", "bench.WarmUp/1")
        for f in sorted(record_dir.glob("*.mcap")):
            if any(m.topic == key for m in RecordingReader(f).recorded()):
                return f
        await asyncio.sleep(0.1)
    raise RuntimeError(f"the recorder wrote nothing within {timeout_s} s")


@dataclass
class Trial:
    ran_s: float
    published: int
    readable: int
    gaps: int
    window_s: float  # from the last readable message's publication to the kill
    recovered: int
    recover_s: float
    cut: str

    @property
    def lost(self) -> int:
        return self.published - self.readable


async def trial(endpoint: str, tmp: Path, k: int, args: argparse.Namespace, rng: random.Random) -> Trial:
    record_dir = tmp / f"trial-{k}"
    env = {
        **os.environ,
        "FB_ZENOH_CONNECT": endpoint,
        "FB_RECORD_DIR": str(record_dir),
        "FB_RECORD_FLUSH_S": str(args.flush_s),
        "FB_RECORD_CHUNK_KB": str(args.chunk_kb),
        "FB_LOG_LEVEL": "WARNING",
        "PYTHONPATH": str(REPO),
    }
    proc = subprocess.Popen([sys.executable, "-m", "services.recorder"], cwd=REPO, env=env)
    bus = await ZenohBus.connect("bench", [endpoint], 30, instance=f"crash{k}")
    try:
        path = await wait_listening(bus, record_dir)
        pub = Publisher(bus, rng)
        publishing = asyncio.create_task(pub.run())
        ran_s = rng.uniform(args.min_s, args.max_s)
        await asyncio.sleep(ran_s)
        proc.send_signal(signal.SIGKILL)
        kill_ns = time.time_ns()
        published = sum(pub.sent.values())
        pub.stopped = True
        await publishing
        proc.wait(timeout=10)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(timeout=10)
        await bus.close()
    reader = RecordingReader(path)
    everything = list(reader.recorded())  # the load, the warm-up and the recorder's own heartbeats
    ours = [m for m in everything if m.source == bus.source and m.schema == "bench.Load/1"]
    last = max((m.publish_time for m in ours), default=kill_ns)
    t0 = time.perf_counter()
    report = recover(path, tmp / f"trial-{k}.recovered.mcap", args.chunk_kb * 1024)
    recover_s = time.perf_counter() - t0
    return Trial(
        ran_s=ran_s,
        published=published,
        readable=len(ours),
        gaps=sum(len(g) for g in sequence_gaps(ours).values()),
        window_s=(kill_ns - last) / 1e9,
        recovered=report["messages"] - len(everything) + len(ours),  # the load's messages in the copy
        recover_s=recover_s,
        cut=reader.cut.reason if reader.cut is not None else "finished (no cut)",
    )


async def run(args: argparse.Namespace) -> list[Trial]:
    rng = random.Random(args.seed)
    trials = []
    with router() as endpoint, tempfile.TemporaryDirectory() as tmp:
        for k in range(args.trials):
            t = await trial(endpoint, Path(tmp), k, args, rng)
            trials.append(t)
            print(
                f"trial {k + 1}: killed after {t.ran_s:.2f} s: published {t.published}, readable {t.readable}, "
                f"lost {t.lost} ({100 * t.lost / max(t.published, 1):.1f} %), window lost {t.window_s:.2f} s, "
                f"gaps {t.gaps}; recovered {t.recovered} messages in {t.recover_s:.2f} s; cut: {t.cut}"
            )
    return trials


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--trials", type=int, default=5)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--min-s", type=float, default=3.0, help="earliest kill, seconds after publishing starts")
    ap.add_argument("--max-s", type=float, default=8.0, help="latest kill")
    ap.add_argument("--flush-s", type=float, default=1.0, help="FB_RECORD_FLUSH_S of the recorder")
    ap.add_argument("--chunk-kb", type=int, default=1024, help="FB_RECORD_CHUNK_KB of the recorder")
    args = ap.parse_args()
    rate = sum(hz for _, hz, _ in STREAMS)
    mb_s = sum(hz * size for _, hz, size in STREAMS) / 1e6
    print(
        f"a task's traffic: {rate:.0f} msg/s, {mb_s:.2f} MB/s; recorder flush {args.flush_s} s, "
        f"chunk {args.chunk_kb} KiB; {args.trials} kills at random moments"
    )
    trials = asyncio.run(run(args))
    lost = [t.lost for t in trials]
    windows = [t.window_s for t in trials]
    print(
        f"lost per crash: median {statistics.median(lost):.0f} messages, max {max(lost)} "
        f"({sum(lost)} of {sum(t.published for t in trials)} over {len(trials)} crashes); "
        f"window lost: median {statistics.median(windows):.2f} s, max {max(windows):.2f} s; "
        f"gaps before the cut: {sum(t.gaps for t in trials)}; "
        f"recovered = readable in {sum(t.recovered == t.readable for t in trials)} of {len(trials)}"
    )


if __name__ == "__main__":
    main()
