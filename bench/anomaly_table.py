"""The paper's Table 2 for FrankenBot's MAH: each anomaly type injected on a task where it fits, over seeds.

Starts the cluster (FB_SIM_REALTIME=0), runs each (type, task) on N seeds, and prints per type: successes (the
referee's verdict), which tier detected the injected anomaly, how many were undetected or not applied, detection
latency (simulated, from the injection's effect, and wall), tier-1 time penalty, VLM calls. An injection counts as
detected only when the gateway paired it with a detection about the thing injected, of a kind that can see it,
within that kind's window (services/gateway/attribution.py, sightings.py): the brain is told nothing of what was
injected.
Each trial is planned afresh (FB_MEMORY=off), so its VLM calls count what its anomaly cost, not what memory saved.
Usage: python -m bench.anomaly_table [--seeds 10] [--types gripper_slip,...] [--containers]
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
    "object_displacement": (STACK, {"on": "motion_started"}),
    "sensor_noise": (STACK, {"on": "motion_started"}),
    "pose_deviation": (STACK, {"on": "motion_started"}),
    "expected_collision": (PICK, {"on": "motion_started"}),
    "temporary_occlusion": (PICK, {"on": "motion_started"}),
    "gripper_slip": (PICK, {"on": "lifted"}),
    "partial_drop": (PICK, {"on": "grasped"}),  # drops during the lift: after it, the hold is already met
    "mid_task_obstruction": (STACK, {"on": "lifted"}),
    "topology_change": (STACK, {"on": "motion_started"}),
    "cross_task_conflict": (STACK, {"on": "lifted"}),
}
# The same types on tasks with containers (--containers): what lands in a bin or box must come out of it again.
TOY = ("put the toy in the box", "toy_storing")
TRASH = ("sort the trash", "trash_sorting")
CONTAINER_ROWS: list[tuple[str, tuple[str, str], dict[str, Any]]] = [
    ("mid_task_obstruction", TOY, {"on": "lifted"}),
    ("mid_task_obstruction", TRASH, {"on": "lifted"}),
    ("cross_task_conflict", TRASH, {"on": "lifted"}),
]


def med(xs: list[float]) -> str:
    return f"{statistics.median(xs):.2f}" if xs else "-"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--seeds", type=int, default=10)
    ap.add_argument("--types", default=",".join(ROWS))
    ap.add_argument("--containers", action="store_true", help="also the container rows (toy_storing, trash_sorting)")
    args = ap.parse_args()
    rows = [(t, *ROWS[t]) for t in args.types.split(",") if t]
    if args.containers:
        rows += [r for r in CONTAINER_ROWS if r[0] in args.types.split(",")]
    with tempfile.TemporaryDirectory() as tmp:
        cluster = Cluster(Path(tmp), env={"FB_MEMORY": "off"}).start()
        try:
            cluster.wait_healthy()
            head = f"{'anomaly':<22}{'task':<16}{'ok':>6}  {'detected by tier':<18}{'undet':>6}{'n/a':>5}"
            print(head + f"{'lat sim':>8}{'lat wall':>9}{'pen sim':>8}{'calls':>6}")
            for kind, (instruction, scene), trigger in rows:
                ok, tiers = 0, Counter[str]()
                lat_sim: list[float] = []
                lat_wall: list[float] = []
                pen: list[float] = []
                calls: list[int] = []
                failures: list[str] = []
                undetected = not_applied = 0
                for seed in range(args.seeds):
                    body = {
                        "instruction": instruction,
                        "scene": {"name": scene, "seed": seed},
                        "inject": [{"type": kind, **trigger}],
                    }
                    resp = httpx.post(f"{cluster.url}/tasks", json=body, timeout=10)
                    rec = cluster.wait_task(resp.json()["id"], timeout_s=200)
                    ok += rec["status"] == "succeeded"
                    if rec["status"] != "succeeded":
                        failures.append(f"seed {seed}: {rec['reason'][:90]}")
                    calls.append(rec["vlm_calls"])
                    entries = [i for i in rec["injected"] if i["type"] == kind]
                    a: dict[str, Any] = entries[0] if entries else {"status": "undetected"}
                    if a["status"] == "not_applied":
                        not_applied += 1
                        continue
                    if a["status"] != "detected":
                        undetected += 1
                        continue
                    tiers[f"t{a['tier']}{'' if a['resolved'] else 'x'}"] += 1
                    lat_sim.append(a.get("latency_sim_s", float("nan")))
                    lat_wall.append(a.get("latency_s", float("nan")))
                    if "penalty_sim_s" in a:
                        pen.append(a["penalty_sim_s"])
                tier_text = " ".join(f"{k}:{v}" for k, v in sorted(tiers.items())) or "-"
                print(
                    f"{kind:<22}{scene:<16}{ok:>3}/{args.seeds:<2}  {tier_text:<18}{undetected:>6}{not_applied:>5}"
                    f"{med(lat_sim):>8}{med(lat_wall):>9}{med(pen):>8}{statistics.mean(calls):>6.1f}",
                    flush=True,
                )
                for why in failures:
                    print(f"    failed {why}", flush=True)
        finally:
            cluster.stop()
    print(
        "detected by tier: tN = the tier whose detection was about the injected anomaly (x: not resolved); "
        "undet = no detection about it (a success all the same counts here); n/a = the injection did nothing"
    )


if __name__ == "__main__":
    main()
