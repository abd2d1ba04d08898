"""The local model (`make local-llm`) through the whole cluster: as the anomaly expert, and as the cortex.

expert: the Table-2 anomaly types that reach tier 2 (bench.anomaly_table's rows), on seeds, with the local model
as the anomaly expert (Cluster(local_llm="expert"), as FB_LOCAL_LLM=expert for `make up`). Per type: the expert's
decisions, those answered within the executor's wait, those the model answered (in time for the expert's own
limit), its answers used (valid) versus the rules taking over (and why), the wait per decision p50 / p95 (the
anomaly record's expert_s), and the referee's successes. --rules runs the same with the rules alone, for reference.
cortex: the ten tasks (bench.task_suite), one seed each, with the local model as the cortex: the first plan's
program valid on the first answer, after the one repair, or not at all (from the planner's fb.Program in the
recording), its calls' time and tokens, and the referee's successes.
Both plan afresh (FB_MEMORY=off) on simulated time (FB_SIM_REALTIME=0), and print the load average (the machine
may be shared) at the start, at the end and the mean of one sample per trial.
Usage: python -m bench.local_llm expert [--seeds 10] [--types gripper_slip,partial_drop] [--rules]
       python -m bench.local_llm cortex [--seeds 1] [--tasks block_picking,...] [--max-tokens 512] [--timeout 180]
"""

from __future__ import annotations

import argparse
import os
import re
import statistics
import tempfile
from collections import Counter
from pathlib import Path
from typing import Any

import httpx

from bench.anomaly_table import ROWS
from bench.task_suite import EXAMPLES
from services.cluster import Cluster
from shared.messages import ProgramMessage, VLMResponse
from shared.recording import read_recordings

TIER2 = ("gripper_slip", "partial_drop")  # Table 2's rows whose anomaly goes to the expert and is resolved there


def pct(xs: list[float], q: float) -> str:
    """The q-quantile (nearest rank) of xs, or - when there are none."""
    if not xs:
        return "-"
    ordered = sorted(xs)
    return f"{ordered[min(len(ordered) - 1, max(0, round(q * len(ordered) + 0.5) - 1))]:.1f}"


class Load:
    """The 1-minute load average at the start, at each sample and at the end."""

    def __init__(self) -> None:
        self.start = os.getloadavg()[0]
        self.samples: list[float] = []

    def sample(self) -> None:
        self.samples.append(os.getloadavg()[0])

    def __str__(self) -> str:
        mean = statistics.mean(self.samples) if self.samples else float("nan")
        end = os.getloadavg()[0]
        return f"load average (1 min, {os.cpu_count()} cores): start {self.start:.1f}, mean {mean:.1f}, end {end:.1f}"


def run_task(cluster: Cluster, body: dict[str, Any], timeout_s: float) -> dict[str, Any]:
    resp = httpx.post(f"{cluster.url}/tasks", json=body, timeout=10)
    if resp.status_code != 202:
        raise SystemExit(f"the gateway refused {body}: {resp.status_code} {resp.text}")
    return cluster.wait_task(resp.json()["id"], timeout_s=timeout_s)


def why_rules(refused: str) -> str:
    """What kind of failure made the rules decide: no answer from the model, or an answer the checks refused."""
    if refused.startswith("VLM endpoint"):
        return "no answer: " + re.sub(r"^VLM endpoint \S+ ", "", refused)[:60]
    return refused.split(" (allowed")[0].split(" (post-condition")[0][:70]


def expert(args: argparse.Namespace) -> None:
    types = [t for t in args.types.split(",") if t]
    backend = "the rules alone" if args.rules else "the local model (gemma3-270m)"
    print(f"anomaly expert: {backend}; seeds 0-{args.seeds - 1}; FB_MEMORY=off, FB_SIM_REALTIME=0")
    head = f"{'anomaly':<16}{'ok':>6}{'asked':>6}{'in time':>8}{'model':>6}{'used':>5}{'rules':>6}"
    print(head + f"{'p50 s':>7}{'p95 s':>7}  rules took over because")
    load = Load()
    all_waits: list[float] = []
    with tempfile.TemporaryDirectory() as tmp:
        cluster = Cluster(Path(tmp), env={"FB_MEMORY": "off"}, local_llm="" if args.rules else "expert").start()
        try:
            cluster.wait_healthy(timeout_s=180)
            for kind in types:
                (instruction, scene), trigger = ROWS[kind]
                ok = asked = in_time = answered = used = rules = 0
                waits: list[float] = []
                why: Counter[str] = Counter()
                for seed in range(args.seeds):
                    body = {
                        "instruction": instruction,
                        "scene": {"name": scene, "seed": seed},
                        "inject": [{"type": kind, **trigger}],
                    }
                    rec = run_task(cluster, body, timeout_s=900)
                    load.sample()
                    ok += rec["status"] == "succeeded"
                    for a in rec["anomalies"]:
                        if "expert" not in a:
                            continue
                        asked += 1
                        waits.append(a["expert_s"])
                        in_time += a["expert"] != "none"
                        used += a["expert"].startswith("llm:")
                        rules += a["expert"] == "rules"
                        refused = a.get("expert_model_refused", "")
                        answered += a["expert"].startswith("llm:") or bool(
                            refused and not why_rules(refused).startswith("no answer")
                        )
                        if refused:
                            why[why_rules(refused)] += 1
                all_waits += waits
                reasons = "; ".join(f"{n}x {w}" for w, n in why.most_common()) or "-"
                print(
                    f"{kind:<16}{ok:>3}/{args.seeds:<2}{asked:>6}{in_time:>8}{answered if not args.rules else '-':>6}"
                    f"{used:>5}{rules:>6}{pct(waits, 0.5):>7}{pct(waits, 0.95):>7}  {reasons}",
                    flush=True,
                )
        finally:
            cluster.stop()
    print(f"every decision: p50 {pct(all_waits, 0.5)} s, p95 {pct(all_waits, 0.95)} s over {len(all_waits)}")
    print(load)
    print(
        "ok: the referee's successes; asked: decisions asked of the expert; in time: answered within the executor's "
        "wait; model: the model's answer came (within the expert's own limit); used: the model's answer passed the "
        "checks and decided; rules: the rules decided instead; p50/p95: the executor's wait per decision"
    )


def cortex(args: argparse.Namespace) -> None:
    tasks = [t for t in args.tasks.split(",") if t]
    env = {
        "FB_MEMORY": "off",
        "FB_VLM_MAX_TOKENS": str(args.max_tokens),
        "FB_VLM_TIMEOUT_S": str(args.timeout),
        "FB_VLM_RETRIES": "0",
    }
    print(
        f"cortex: the local model (gemma3-270m), text only; seeds 0-{args.seeds - 1}; FB_MEMORY=off, "
        f"FB_SIM_REALTIME=0, FB_VLM_MAX_TOKENS={args.max_tokens}, FB_VLM_TIMEOUT_S={args.timeout}, FB_VLM_RETRIES=0"
    )
    load = Load()
    records: list[tuple[str, int, dict[str, Any]]] = []
    with tempfile.TemporaryDirectory() as tmp:
        cluster = Cluster(Path(tmp), env=env, local_llm="cortex").start()
        try:
            cluster.wait_healthy(timeout_s=180)
            for task in tasks:
                for seed in range(args.seeds):
                    body = {"instruction": EXAMPLES[task], "scene": {"name": task, "seed": seed}}
                    rec = run_task(cluster, body, timeout_s=900)
                    load.sample()
                    records.append((task, seed, rec))
                    print(f"  {task} seed {seed}: {rec['status']}: {rec['reason'][:110]}", flush=True)
        finally:
            cluster.stop()
        recorded = read_recordings(cluster.recordings())
    first: dict[str, dict[str, Any]] = {}
    calls: dict[str, list[dict[str, Any]]] = {}
    for m in recorded:
        if m.schema == ProgramMessage.schema_id() and m.json().get("attempt") == 1:
            first.setdefault(m.json()["task_id"], m.json())
        elif m.schema == VLMResponse.schema_id():
            calls.setdefault(m.json()["task_id"], []).append(m.json())
    print(f"{'task':<18}{'ok':>3}  {'first plan':<14}{'calls':>6}{'call s':>8}{'tokens out':>11}  why not")
    firsts: Counter[str] = Counter()
    succeeded = 0
    for task, _seed, rec in records:
        plan = first.get(rec["id"], {})
        verdict = "first answer" if plan.get("ok") and plan.get("vlm_calls") == 1 else ""
        verdict = verdict or ("after repair" if plan.get("ok") else "none")
        firsts[verdict] += 1
        succeeded += rec["status"] == "succeeded"
        mine = calls.get(rec["id"], [])
        secs = statistics.mean(c["latency_s"] for c in mine if c["ok"]) if any(c["ok"] for c in mine) else 0.0
        out = sum(c.get("usage", {}).get("completion_tokens", 0) for c in mine)
        print(
            f"{task:<18}{rec['status'] == 'succeeded':>3}  {verdict:<14}{len(mine):>6}{secs:>8.1f}{out:>11}  "
            f"{(plan.get('error') or rec['reason'])[:90] if rec['status'] != 'succeeded' else ''}"
        )
    n = len(records)
    print(
        f"first plans valid on the first answer {firsts['first answer']}/{n}, after the repair "
        f"{firsts['after repair']}/{n}, none {firsts['none']}/{n}; success {succeeded}/{n}"
    )
    print(load)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = ap.add_subparsers(dest="part", required=True)
    e = sub.add_parser("expert", help="the local model as the anomaly expert")
    e.add_argument("--seeds", type=int, default=10)
    e.add_argument("--types", default=",".join(TIER2))
    e.add_argument("--rules", action="store_true", help="the rules alone (no local model), for reference")
    c = sub.add_parser("cortex", help="the local model as the cortex")
    c.add_argument("--seeds", type=int, default=1)
    c.add_argument("--tasks", default=",".join(EXAMPLES))
    c.add_argument("--max-tokens", type=int, default=512)
    c.add_argument("--timeout", type=float, default=180.0)
    args = ap.parse_args()
    expert(args) if args.part == "expert" else cortex(args)


if __name__ == "__main__":
    main()
