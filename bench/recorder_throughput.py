"""Recorder throughput: how many messages per second it keeps, with no sequence gap.

Starts a router and the recorder service, publishes N small messages from another process as fast as the
bus takes them, stops the recorder (SIGTERM) and reads its MCAP back: counts, gaps and the rate.
Usage: python -m bench.recorder_throughput [--messages 50000]
"""

from __future__ import annotations

import argparse
import asyncio
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from services.cluster import REPO, free_port
from shared.bus import ZenohBus, keys
from shared.messages import Heartbeat
from shared.recording import read_recording, sequence_gaps


async def publish(endpoint: str, n: int) -> float:
    bus = await ZenohBus.connect("bench", [endpoint], 20)
    await asyncio.sleep(1.0)
    key = keys.heartbeat("bench", "load")
    msg = Heartbeat(service="bench", instance="load", pid=os.getpid(), started_at=0.0, uptime_s=0.0)
    t0 = time.perf_counter()
    for _ in range(n):
        await bus.publish(key, msg)
    elapsed = time.perf_counter() - t0
    await asyncio.sleep(0.5)
    await bus.close()
    return elapsed


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--messages", type=int, default=50_000)
    args = ap.parse_args()
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    with tempfile.TemporaryDirectory() as tmp:
        env = {
            **os.environ,
            "FB_ZENOH_LISTEN": endpoint,
            "FB_ZENOH_CONNECT": endpoint,
            "FB_RECORD_DIR": tmp,
            "FB_LOG_LEVEL": "WARNING",
            "PYTHONPATH": str(REPO),
        }
        router = subprocess.Popen([sys.executable, "-m", "services.router"], cwd=REPO, env=env)
        recorder = subprocess.Popen([sys.executable, "-m", "services.recorder"], cwd=REPO, env=env)
        try:
            time.sleep(2.0)
            t0 = time.perf_counter()
            pub_s = asyncio.run(publish(endpoint, args.messages))
            recorder.send_signal(signal.SIGTERM)
            recorder.wait(timeout=120)
            total_s = time.perf_counter() - t0 - 1.0  # less the publisher's start-up pause
        finally:
            for p in (recorder, router):
                if p.poll() is None:
                    p.terminate()
                    p.wait(timeout=10)
        msgs = [m for m in read_recording(next(Path(tmp).glob("*.mcap"))) if m.source.startswith("bench/")]
        gaps = sequence_gaps(msgs)
        times = sorted(m.log_time for m in msgs)
        span = (times[-1] - times[0]) / 1e9 if len(times) > 1 else float("nan")
        print(f"published {args.messages} messages in {pub_s:.2f} s ({args.messages / pub_s:,.0f} msg/s)")
        lost = args.messages - len(msgs)
        print(f"recorded {len(msgs)} of them ({lost} lost), {sum(len(g) for g in gaps.values())} sequence gaps")
        print(
            f"recorder kept {len(msgs) / span:,.0f} msg/s over {span:.2f} s of arrivals "
            f"(total with shutdown {total_s:.2f} s)"
        )


if __name__ == "__main__":
    main()
