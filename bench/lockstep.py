"""Lock-step time, measured: what it costs, and whether runs repeat.

- `rtf`: the whole loop's real-time factor (simulated seconds of each task's run over its wall seconds, from the
  first skill to the result) in lock-step (running ahead of the brain by a frame, as by default, and waiting at each
  frame, FB_SIM_LOCKSTEP_AHEAD=0) against the free-running fast mode (FB_SIM_LOCKSTEP=0), on the same machine in
  one run, each with no modelled model latency (FB_MODEL_LATENCY=none: a free-running world does not
  wait for a model, so neither does this one); the ten tasks' reference instructions on seeds below 1000. With it,
  what the loop cost the machine: each process's CPU seconds per simulated second (from /proc, Linux), and how many
  of the machine's cores the cluster kept busy while the tasks ran (CPU seconds over wall seconds).
- `repeat`: one anomaly trial (the e2e test's) run N times quiet and N times beside two CPU-bound processes, in
  lock-step with the modelled latency on: how many distinct records, wall-clock fields aside (the goal: one).

Usage: python -m bench.lockstep rtf [--seeds 2] [--tasks a,b]   |   python -m bench.lockstep repeat [--runs 5]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import httpx

from bench.task_suite import EXAMPLES
from services.cluster import Cluster, programs

# A stack whose base is pushed as the top block is grasped: a monitor sees it, tier 1 handles it. Memory off: a
# second run would reuse the first one's program, which is memory at work, not a different run.
TRIAL = {
    "instruction": "put the red_block on the blue_block",
    "scene": {"name": "block_stacking", "seed": 3},
    "inject": [{"type": "object_displacement", "on": "grasped"}],
    "brain": {"memory": False, "skill_pool": False},
}
# The wall clock's: when things happened and how long they took in seconds of it (the record's ids differ too), and
# the gateway's allocation (when it was decided, how long that took, the bids' expected times).
WALL = {"id", "task_id", "time", "penalty_s", "latency_s", "generation_s", "wall_s", "allocation"}


def simulated(x: Any) -> Any:
    """The record without its wall-clock fields: every `*_at`, every timing but `sim_s`, and those of WALL."""
    if isinstance(x, dict):
        return {
            k: simulated(v)
            for k, v in x.items()
            if k not in WALL and not k.endswith("_at") and "wall" not in k and not (k.endswith("_s") and "sim" not in k)
        }
    if isinstance(x, list):
        return [simulated(v) for v in x]
    return x


def differences(a: Any, b: Any, path: str = "") -> list[str]:
    if isinstance(a, dict) and isinstance(b, dict):
        out = [f"{path}.{k}: only in one" for k in sorted(set(a) ^ set(b))]
        for k in sorted(set(a) & set(b)):
            out += differences(a[k], b[k], f"{path}.{k}")
        return out
    if isinstance(a, list) and isinstance(b, list):
        out = [f"{path}: {len(a)} against {len(b)} items"] if len(a) != len(b) else []
        for i, (x, y) in enumerate(zip(a, b, strict=False)):
            out += differences(x, y, f"{path}[{i}]")
        return out
    return [] if a == b else [f"{path}: {a!r} against {b!r}"]


def _loop_rtf(rec: dict[str, Any]) -> float | None:
    """Simulated seconds over wall seconds, from the first skill's start to the brain's result."""
    nodes = [e for e in rec["events"] if e["kind"] == "node" and e.get("sim_time") is not None]
    if len(nodes) < 2:
        return None
    sim = nodes[-1]["sim_time"] - nodes[0]["sim_time"]
    wall = nodes[-1]["time"] - nodes[0]["time"]
    return sim / wall if wall > 0 else None


def cpu_seconds(pid: int) -> float:
    """User and system CPU seconds of a process so far (0 once it is gone)."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except (OSError, IndexError):
        return 0.0
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def _cpu(cluster: Cluster) -> dict[str, float]:
    """Each of the cluster's processes' CPU seconds so far, by program name."""
    return {name: cpu_seconds(cluster.info(name)["pid"]) for name in programs(cluster.config.read_text())}


def rtf(seeds: int, tasks: list[str]) -> None:
    rows: dict[str, list[float]] = {}
    use: dict[str, dict[str, float]] = {}  # mode -> program -> CPU seconds, and "wall" and "sim" seconds
    modes = (
        ("lock-step", {"FB_SIM_LOCKSTEP": "1", "FB_SIM_LOCKSTEP_AHEAD": "1"}),
        ("at-each-frame", {"FB_SIM_LOCKSTEP": "1", "FB_SIM_LOCKSTEP_AHEAD": "0"}),
        ("free-running", {"FB_SIM_LOCKSTEP": "0"}),
    )
    for mode, env in modes:
        with tempfile.TemporaryDirectory(prefix="fb-ls-") as tmp:
            cluster = Cluster(Path(tmp), realtime=False, env={**env, "FB_MODEL_LATENCY": "none"}).start()
            try:
                cluster.wait_healthy(timeout_s=180)
                for task in tasks:
                    instruction = EXAMPLES[task]
                    for seed in range(seeds):
                        body = {"instruction": instruction, "scene": {"name": task, "seed": seed}}
                        before, t0 = _cpu(cluster), time.monotonic()
                        accepted = httpx.post(f"{cluster.url}/tasks", json=body, timeout=10).json()
                        rec = cluster.wait_task(accepted["id"], timeout_s=600)
                        spent = use.setdefault(mode, {})
                        for name, seconds in _cpu(cluster).items():
                            spent[name] = spent.get(name, 0.0) + seconds - before.get(name, 0.0)
                        spent["wall"] = spent.get("wall", 0.0) + time.monotonic() - t0
                        spent["sim"] = spent.get("sim", 0.0) + rec["timings"].get("sim_s", 0.0)
                        r = _loop_rtf(rec)
                        print(f"{mode:12s} {task:16s} seed {seed}: {rec['status']:9s} RTF {r or float('nan'):.2f}")
                        if r is not None:
                            rows.setdefault(mode, []).append(r)
            finally:
                cluster.stop()
    free = statistics.median(rows["free-running"])
    print(f"\nwhole-loop real-time factor, median of {len(rows['free-running'])} runs each (this machine, one run):")
    print(f"  free-running {free:.2f}")
    for mode in ("lock-step", "at-each-frame"):
        r = statistics.median(rows[mode])
        print(f"  {mode} {r:.2f}: costs {100 * (1 - r / free):.1f} % against free-running")
    print("\nCPU seconds per simulated second, by process, over every task (POST to result), and cores kept busy:")
    names = sorted({n for spent in use.values() for n in spent} - {"wall", "sim"})
    print(f"  {'mode':14s}" + "".join(f"{n[:11]:>12s}" for n in names) + f"{'all':>8s}{'cores':>7s}")
    for mode, spent in use.items():
        cpu = {n: spent.get(n, 0.0) for n in names}
        line = "".join(f"{cpu[n] / spent['sim']:12.3f}" for n in names)
        print(f"  {mode:14s}{line}{sum(cpu.values()) / spent['sim']:8.3f}{sum(cpu.values()) / spent['wall']:7.2f}")


def repeat(runs: int) -> None:
    with tempfile.TemporaryDirectory(prefix="fb-rep-") as tmp:
        cluster = Cluster(Path(tmp), realtime=False).start()
        records: list[tuple[str, dict[str, Any]]] = []
        try:
            cluster.wait_healthy(timeout_s=180)
            for busy in [False] * runs + [True] * runs:
                hogs = [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(2 if busy else 0)]
                try:
                    accepted = httpx.post(f"{cluster.url}/tasks", json=TRIAL, timeout=10).json()
                    rec = cluster.wait_task(accepted["id"], timeout_s=600)
                finally:
                    for h in hogs:
                        h.kill()
                        h.wait()
                records.append(("beside two busy processes" if busy else "quiet", rec))
                print(f"{records[-1][0]:26s} {rec['status']:9s} detections at {_detections(rec)}")
        finally:
            cluster.stop()
    distinct: list[dict[str, Any]] = []
    for _, rec in records:
        s = simulated(rec)
        if not any(differences(s, d) == [] for d in distinct):
            distinct.append(s)
    print(f"\n{len(records)} runs ({runs} quiet, {runs} beside two CPU-bound processes): {len(distinct)} distinct")
    if len(distinct) > 1:
        print("first differences:", json.dumps(differences(distinct[0], distinct[1])[:5], indent=1))


def _detections(rec: dict[str, Any]) -> list[float]:
    return [a.get("detected_sim_s") for a in rec.get("anomalies", [])]


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = ap.add_subparsers(dest="what", required=True)
    r = sub.add_parser("rtf")
    r.add_argument("--seeds", type=int, default=2)
    r.add_argument("--tasks", default=",".join(EXAMPLES), help="comma-separated (default: all ten)")
    sub.add_parser("repeat").add_argument("--runs", type=int, default=5)
    args = ap.parse_args(argv)
    if args.what == "rtf":
        rtf(args.seeds, args.tasks.split(","))
    else:
        repeat(args.runs)


if __name__ == "__main__":
    main()
