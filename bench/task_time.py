"""Time from POST /tasks to succeeded through the whole cluster, in real time and with FB_SIM_REALTIME=0.

Starts the cluster from deploy/supervisord.conf (as `make up` does) in a temporary folder, runs the block task on a
few seeds, stops it, and prints the median and each run, plus the messages and channels of the recording.
Usage: python -m bench.task_time [--seeds 3]
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from pathlib import Path

import httpx

from services.cluster import Cluster
from shared.recording import summarize


def run(realtime: bool, seeds: int) -> None:
    with tempfile.TemporaryDirectory() as tmp:
        cluster = Cluster(Path(tmp), realtime=realtime).start()
        times, statuses = [], []
        try:
            cluster.wait_healthy()
            for seed in range(seeds):
                t0 = time.perf_counter()
                task = {"instruction": "pick up the red block", "scene": {"name": "block_picking", "seed": seed}}
                task_id = httpx.post(f"{cluster.url}/tasks", json=task, timeout=10).json()["id"]
                while True:
                    rec = httpx.get(f"{cluster.url}/tasks/{task_id}", timeout=10).json()
                    if rec["status"] in ("succeeded", "failed", "cancelled"):
                        break
                    time.sleep(0.02)
                times.append(time.perf_counter() - t0)
                statuses.append(
                    f"{rec['status']} (vlm_calls {rec['vlm_calls']}, sim {rec['timings'].get('sim_s', 0):.2f} s)"
                )
        finally:
            cluster.stop()
        summary = summarize(cluster.recordings()[0])
        mode = "real time" if realtime else "FB_SIM_REALTIME=0"
        print(f"{mode}: POST -> finished median {statistics.median(times):.2f} s over {seeds} seeds")
        for seed, (t, s) in enumerate(zip(times, statuses, strict=True)):
            print(f"    seed {seed}: {t:.2f} s, {s}")
        state_hz = summary["topics"].get("fb/robot/ur5e-1/state", 0) / max(summary["duration_s"], 1e-9)
        print(
            f"    recording: {summary['messages']} messages, {summary['channels']} channels, "
            f"{summary['duration_s']:.1f} s, state {state_hz:.0f} Hz"
        )


# Its printing and argparse head look like bus_latency's: each benchmark prints its own figures, nothing to share.
def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--seeds", type=int, default=3)
    args = ap.parse_args()
    for realtime in (True, False):
        run(realtime, args.seeds)


if __name__ == "__main__":
    main()
