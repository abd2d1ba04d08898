"""Runs repeat exactly: in the fast mode the simulation is in lock-step with the brain, so one anomaly trial run
twice, the second beside two CPU-bound processes, gives the same record field by field, wall-clock fields aside
(the same events at the same simulated times, the same detection, the same verdict)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import httpx
import pytest

from bench.lockstep import TRIAL, differences, simulated
from services.cluster import Cluster

pytestmark = [pytest.mark.e2e, pytest.mark.timeout(600)]


def test_one_trial_twice_quiet_and_beside_two_busy_processes_gives_one_record(tmp_path: Path) -> None:
    cluster = Cluster(tmp_path, realtime=False, env={"FB_MODEL_LATENCY": "modelled"}).start()
    try:
        cluster.wait_healthy(timeout_s=120)
        records = []
        for loaded in (False, True):
            hogs = [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(2 if loaded else 0)]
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
