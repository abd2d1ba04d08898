"""Success per task through the whole cluster: each of the ten tasks on seeds, judged by the referee.

Starts the cluster (FB_SIM_REALTIME=0), submits each task's example instruction on each seed, and prints per task
the referee's successes, the brain's completed runs, VLM calls and the median time. Environment variables pass on
to the cluster, so `FB_PERCEPTION=oracle python -m bench.task_suite` compares perception pipelines; with memory on
(the default) a task's later seeds reuse its first program, `FB_MEMORY=off` plans each afresh.
Usage: python -m bench.task_suite [--seeds 10] [--tasks block_picking,...]
"""

from __future__ import annotations

import argparse
import math
import os
import statistics
import tempfile
import time
from pathlib import Path

import httpx

from services.cluster import Cluster
from services.planner.offline import RULES

EXAMPLES = {r.name: r.example for r in RULES}


HELD_OUT = 1000  # the benchmark's seeds start here; tests, tuning and debugging use seeds below (docs/benchmarks.md)


def wilson(k: int, n: int, z: float = 1.96) -> tuple[float, float]:
    """The 95 % Wilson score interval of k successes in n trials."""
    if n == 0:
        return 0.0, 1.0
    p = k / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
    return max(0.0, centre - half), min(1.0, centre + half)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seeds", type=int, default=10)
    ap.add_argument("--tasks", default=",".join(EXAMPLES))
    args = ap.parse_args()
    tasks = [t for t in args.tasks.split(",") if t]
    perception = os.environ.get("FB_PERCEPTION", "rgbd (default)")
    print(f"perception: {perception}; seeds 0-{args.seeds - 1}")
    print(f"{'task':<18}{'ok':>7}  {'95 % interval':<14}{'completed':>10}{'calls':>6}{'time s':>8}  failures")
    total_ok = total = 0
    with tempfile.TemporaryDirectory() as tmp:
        cluster = Cluster(Path(tmp)).start()
        try:
            cluster.wait_healthy()
            for task in tasks:
                ok = completed = 0
                calls, times, why = [], [], []
                for seed in range(args.seeds):
                    body = {"instruction": EXAMPLES[task], "scene": {"name": task, "seed": seed}}
                    t0 = time.monotonic()
                    resp = httpx.post(f"{cluster.url}/tasks", json=body, timeout=10)
                    rec = cluster.wait_task(resp.json()["id"], timeout_s=300)
                    times.append(time.monotonic() - t0)
                    ok += rec["status"] == "succeeded"
                    completed += (rec.get("outcome") or {}).get("outcome") == "completed"
                    calls.append(rec["vlm_calls"])
                    if rec["status"] != "succeeded":
                        why.append(f"seed {seed}: {rec['reason'][:70]}")
                lo, hi = wilson(ok, args.seeds)
                total_ok, total = total_ok + ok, total + args.seeds
                mean_calls, med_time = statistics.mean(calls), statistics.median(times)
                print(
                    f"{task:<18}{ok:>4}/{args.seeds:<2}  [{lo:.2f}, {hi:.2f}]  {completed:>8}  {mean_calls:>5.1f}"
                    f"{med_time:>8.1f}  {'; '.join(why)}",
                    flush=True,
                )
        finally:
            cluster.stop()
    print(f"all tasks: {total_ok}/{total}")


if __name__ == "__main__":
    main()
