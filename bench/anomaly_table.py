"""The paper's Table 2 for FrankenBot's MAH: each anomaly type injected on a task where it fits, over seeds.

Starts the cluster (FB_SIM_REALTIME=0), runs each (type, task) on N seeds, and prints per type: successes,
which tier handled the injected anomaly, detection latency (simulated and wall), time penalty, VLM calls.
Usage: python -m bench.anomaly_table [--seeds 10] [--types gripper_slip,...]
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
from collections import Counter
from pathlib import Path
from typing import Any

import httpx

from services.cluster import Cluster

STACK = ("stack the red block on the blue block", "block_stacking")
PICK = ("pick up the red block", "block_picking")
# (task, trigger) where each type fits; the triggers put the anomaly where the program is exposed to it.
ROWS: dict[str, tuple[tuple[str, str], dict[str, Any]]] = {
    "object_displacement": (STACK, {"after": "locate"}),
    "sensor_noise": (STACK, {"after": "locate"}),
    "pose_deviation": (STACK, {"after": "locate"}),
    "expected_collision": (PICK, {"after": "locate"}),
    "temporary_occlusion": (PICK, {"after": "locate"}),
    "gripper_slip": (PICK, {"after": "lift"}),
    "partial_drop": (PICK, {"after": "grasp"}),  # drops during the lift: after it, the hold is already met
    "mid_task_obstruction": (STACK, {"after": "lift"}),
    "topology_change": (STACK, {"after": "locate"}),
    "cross_task_conflict": (STACK, {"after": "lift"}),
}


def med(xs: list[float]) -> str:
    return f"{statistics.median(xs):.2f}" if xs else "-"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--seeds", type=int, default=10)
    ap.add_argument("--types", default=",".join(ROWS))
    args = ap.parse_args()
    types = [t for t in args.types.split(",") if t]
    with tempfile.TemporaryDirectory() as tmp:
        cluster = Cluster(Path(tmp)).start()
        try:
            cluster.wait_healthy()
            head = f"{'anomaly':<22}{'task':<16}{'ok':>6}  {'tiers':<18}"
            print(head + f"{'lat sim':>8}{'lat wall':>9}{'pen sim':>8}{'calls':>6}")
            for kind in types:
                (instruction, scene), trigger = ROWS[kind]
                ok, tiers, lat_sim, lat_wall, pen, calls = 0, Counter(), [], [], [], []
                for seed in range(args.seeds):
                    body = {
                        "instruction": instruction,
                        "scene": {"name": scene, "seed": seed},
                        "inject": [{"type": kind, **trigger}],
                    }
                    resp = httpx.post(f"{cluster.url}/tasks", json=body, timeout=10)
                    rec = cluster.wait_task(resp.json()["id"], timeout_s=200)
                    ok += rec["status"] == "succeeded"
                    calls.append(rec["vlm_calls"])
                    paired = [a for a in rec["anomalies"] if a.get("type") == kind]
                    if not paired:
                        tiers["none"] += 1
                        continue
                    a = paired[0]
                    tiers[f"t{a['tier']}{'' if a['resolved'] else 'x'}"] += 1
                    lat_sim.append(a.get("latency_sim_s", float("nan")))
                    lat_wall.append(a.get("latency_s", float("nan")))
                    if "penalty_sim_s" in a:
                        pen.append(a["penalty_sim_s"])
                tier_text = " ".join(f"{k}:{v}" for k, v in sorted(tiers.items()))
                print(
                    f"{kind:<22}{scene:<16}{ok:>3}/{args.seeds:<2}  {tier_text:<18}{med(lat_sim):>8}{med(lat_wall):>9}"
                    f"{med(pen):>8}{statistics.mean(calls):>6.1f}",
                    flush=True,
                )
        finally:
            cluster.stop()
    print("tiers: tN = the tier that handled the injected anomaly (x: not resolved), none = no tier noticed it")


if __name__ == "__main__":
    main()
