"""Runs repeat exactly: in the fast mode the simulation is in lock-step with the brain, so one anomaly trial run
twice, the second beside two CPU-bound processes, gives the same record field by field, wall-clock fields aside
(the same events at the same simulated times, the same detection, the same verdict)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path
from typing import Any

import httpx
import pytest

from services.cluster import Cluster

pytestmark = [pytest.mark.e2e, pytest.mark.timeout(600)]

# A stack whose base is pushed as the top block is grasped: a monitor sees it, tier 1 handles it. Memory off: a
# second run would reuse the first one's program, which is memory at work, not a different run.
TRIAL = {
    "instruction": "put the red_block on the blue_block",
    "scene": {"name": "block_stacking", "seed": 3},
    "inject": [{"type": "object_displacement", "on": "grasped"}],
    "brain": {"memory": False, "skill_pool": False},
}
# The wall clock's: when things happened and how long they took in seconds of it (the record's ids differ too).
WALL = {"id", "task_id", "time", "penalty_s", "latency_s", "generation_s", "wall_s"}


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


def test_one_trial_twice_quiet_and_beside_two_busy_processes_gives_one_record(tmp_path: Path) -> None:
    cluster = Cluster(tmp_path, realtime=False).start()
    try:
        cluster.wait_healthy(timeout_s=120)
        records = []
        for busy in (False, True):
            hogs = [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(2 if busy else 0)]
            try:
                accepted = httpx.post(f"{cluster.url}/tasks", json=TRIAL, timeout=10)
                assert accepted.status_code == 202, accepted.text
                records.append(cluster.wait_task(accepted.json()["id"], timeout_s=300))
            finally:
                for h in hogs:
                    h.kill()
                    h.wait()
    finally:
        cluster.stop()
    quiet, busy = records
    assert quiet["status"] == "succeeded", quiet["reason"]
    assert [i["status"] for i in quiet["injected"]] == ["detected"], quiet["injected"]
    assert any(e.get("sim_time", 0) > 1.0 for e in quiet["events"])  # the events carry the robot's clock
    # The program's modelled latency passed in simulated time before the first skill started.
    thought = quiet["timings"]["modelled_s"]
    first = next(e for e in quiet["events"] if e["kind"] == "node" and e["data"].get("state") == "started")
    assert thought > 1.0 and first["sim_time"] >= thought - 0.06, (thought, first)
    assert differences(simulated(quiet), simulated(busy)) == []
