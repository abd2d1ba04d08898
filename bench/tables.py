"""The paper's three tables, reproduced in simulation through the real cluster, with baselines and ablations.

Every trial is a task sent to the gateway (POST /tasks) of a cluster started as `make up` starts it
(services.cluster, FB_SIM_REALTIME=0), judged by the simulator's referee, with the injection paired to the
brain's detections by the gateway (outside the brain). The systems differ only in the task's `brain` options:

- Table 1, task success: the ten tasks on N seeds, clean and disturbed (each disturbed trial draws, from its seed,
  whether one anomaly that fits the task is injected, which, and at which event of the robot), for FrankenBot
  (full), open loop (the same first program without its monitors, the tiers off: the first failure ends the task, what
  single-shot code generation as in Code as Policies does) and step-wise (the cortex picks one skill call at a
  time, one call per step and per failure, what ReAct-style controllers such as ROSA do).
- Table 2, anomaly handling: each anomaly type on a task where it fits, N seeds, under naive rollback, full replan,
  local LLM (every anomaly to the anomaly expert's model alone: "not run" without a reachable model) and MAH;
  the time penalty is against a clean run of the same task and seed.
- Table 3, ablation: one session of tasks with repeats, on a fresh cluster (fresh memory) per configuration: full,
  without HIMM (memory off), without the tree (flat programs, anomalies to replanning), without the skill pool.
- The error breakdown: each failed trial in one class.

The offline planner answers in milliseconds where a hosted VLM takes seconds: time figures are shown measured,
and again with a modelled VLM latency per call (MODEL_LATENCY), labelled as modelled. Tables 1 and 2 plan each
trial afresh (memory off), so calls count what the trial cost; Table 3 shows what memory saves.

Usage: python -m bench.tables [--seeds 3] [--tables 1,2,3] [--out DIR] [--expert-url URL]
Output in bench/results/<UTC date-time>/: table1.md, table2.md, table3.md, errors.md, PNG plots, trials.jsonl
(one row per trial, its recordings' paths included) and run.json (commit, machine, settings).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import random
import shutil
import sqlite3
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from collections import Counter, defaultdict
from collections.abc import Callable, Iterable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import httpx

from bench import paper
from bench.anomaly_table import ROWS
from bench.memory_session import session
from bench.task_suite import EXAMPLES, HELD_OUT, wilson
from services.cluster import Cluster
from services.planner.prompt import tokens
from shared.messages import BrainOptions
from shared.recording import read_recordings, recording_files

RESULTS = Path(__file__).resolve().parent / "results"
TASKS = list(paper.TABLE1)  # the paper's order
CAMERA_OFF = {"FB_SIM_CAMERA_HZ": "0"}  # no subscriber of the brain reads the camera stream: it is not rendered

# What a hosted VLM costs per call, modelled (the offline planner answers in milliseconds): a fixed round trip,
# prompt processing and generation. GPT-4o-class figures, stated so they can be changed.
MODEL_LATENCY = {"per_call_s": 1.0, "prompt_tok_per_s": 2000.0, "completion_tok_per_s": 60.0}


def modelled_latency_s(calls: int, prompt_tokens: int, completion_tokens: int) -> float:
    m = MODEL_LATENCY
    return (
        calls * m["per_call_s"] + prompt_tokens / m["prompt_tok_per_s"] + completion_tokens / m["completion_tok_per_s"]
    )


# Where each type fits (its task and the event of the robot at which it fires): bench.anomaly_table's rows.
STACK, PICK = "block_stacking", "block_picking"
TABLE2_ROWS: dict[str, tuple[str, str]] = {
    kind: (scene, str(trigger["on"])) for kind, ((_, scene), trigger) in ROWS.items()
}
CLASSES = {
    "predictable": [
        "object_displacement",
        "sensor_noise",
        "pose_deviation",
        "expected_collision",
        "temporary_occlusion",
    ],
    "recoverable": ["gripper_slip", "partial_drop", "mid_task_obstruction"],
    "complex": ["topology_change", "cross_task_conflict"],
}
# Table 1's disturbed condition: the anomalies that fit each task, with the event of the robot at which each fires.
_ANY = [("object_displacement", "motion_started"), ("sensor_noise", "motion_started")]
_HELD = [("gripper_slip", "lifted"), ("partial_drop", "grasped")]
FITS: dict[str, list[tuple[str, str]]] = {
    PICK: [
        *_ANY,
        ("pose_deviation", "motion_started"),
        ("expected_collision", "motion_started"),
        ("temporary_occlusion", "motion_started"),
        *_HELD,
    ],
    STACK: [
        *_ANY,
        ("pose_deviation", "motion_started"),
        *_HELD,
        ("mid_task_obstruction", "lifted"),
        ("topology_change", "motion_started"),
    ],
    "drawer_closing": [*_ANY, ("pose_deviation", "motion_started")],
    "button_pressing": [*_ANY, ("pose_deviation", "motion_started")],
    "toy_storing": [*_ANY, *_HELD, ("mid_task_obstruction", "lifted")],
    "shoes_packing": [*_ANY, *_HELD],
    "trash_sorting": [*_ANY, ("gripper_slip", "lifted"), ("cross_task_conflict", "lifted")],
    "usb_plugging": [*_ANY, ("gripper_slip", "lifted")],
    "pen_reorienting": [*_ANY, ("gripper_slip", "lifted")],
    "tea_pouring": [*_ANY, ("gripper_slip", "lifted")],
}
DISTURB_P = 0.75  # a disturbed trial injects one anomaly with this probability
# The magnitudes an injected anomaly is drawn with, uniformly per parameter and by its seed (the same for every
# system and strategy of that seed): inside each type's registered range (sim/anomalies), which reaches what no
# benchmark would call an anomaly of the type (a minute of sensor noise), and around the defaults the rule planner's
# monitors were written against. Types not listed keep their defaults (they have no magnitude to draw).
MAGNITUDES: dict[str, dict[str, tuple[float, float]]] = {
    "object_displacement": {"distance": (0.03, 0.12)},
    "pose_deviation": {"angle_deg": (3.0, 15.0), "shift": (0.005, 0.02)},
    "sensor_noise": {
        "duration": (1.0, 4.0),
        "depth_std": (0.002, 0.008),
        "rgb_std": (10.0, 30.0),
        "jitter": (0.005, 0.015),
    },
    "temporary_occlusion": {"duration": (1.0, 4.0)},
    "expected_collision": {"gap": (0.0, 0.01)},
    "gripper_slip": {"push": (0.1, 0.6), "window": (0.1, 0.5)},
    "partial_drop": {"slide": (0.005, 0.025), "tilt_deg": (10.0, 35.0), "delay": (0.1, 1.0)},
}
# When after its event it fires (simulated s, uniform, delay_s): into the motion that began (a short one may end first),
# while the grasp closes and the lift begins, or into whatever follows the lift once the arm came to rest.
DELAYS: dict[str, tuple[float, float]] = {"motion_started": (0.0, 0.6), "grasped": (0.0, 0.2), "lifted": (0.0, 0.4)}


def drawn(kind: str, event: str, key: str) -> dict[str, Any]:
    """The injection of `kind` at `event`, its magnitudes and delay drawn from MAGNITUDES and DELAYS by `key`."""
    rng = random.Random(f"magnitude/{key}")
    spec: dict[str, Any] = {"type": kind, "on": event}
    lo, hi = DELAYS.get(event, (0.0, 0.0))
    delay = round(rng.uniform(lo, hi), 2)
    if delay > 0:
        spec["delay_s"] = delay
    params = {name: round(rng.uniform(a, b), 4) for name, (a, b) in MAGNITUDES.get(kind, {}).items()}
    if params:
        spec["params"] = params
    return spec


T1_SYSTEMS: dict[str, dict[str, Any]] = {
    "full": {},
    "open_loop": {"handling": "open_loop"},
    "stepwise": {"programs": "stepwise"},
}
T2_STRATEGIES: dict[str, dict[str, Any]] = {
    "rollback": {"handling": "rollback"},
    "replan": {"handling": "replan"},
    "expert": {"handling": "expert"},
    "mah": {},
}
T3_RUNS, T3_STACKS = 3, 10  # Table 3 as the paper ran it: runs of consecutive block stackings, each with an anomaly
STACKING = "stacking run"  # a Table 3 row's kind, with the run's number
T3_CONFIGS: dict[str, dict[str, Any]] = {
    "full": {},
    "no_memory": {"memory": False},
    "no_context": {"memory_context": False},  # memory's ablation split: its context out of the prompt ...
    "no_reuse": {"reuse": False},  # ... or no stored program reused (0 calls)
    "no_tree": {"programs": "flat", "handling": "replan"},
    "no_skill_pool": {"skill_pool": False},
}
# What a configuration cannot show with the rule planner, said in its row in place of figures (it is not run).
RULE_PLANNER_BLIND = {"no_context": "cannot differ with the rule planner: it does not read the prompt's memory context"}


def t3_configs() -> dict[str, dict[str, Any]]:
    """Table 3's configurations that can differ from the full system with what writes the programs."""
    blind = RULE_PLANNER_BLIND if programs_by() == PROGRAMS_BY else {}
    return {name: options for name, options in T3_CONFIGS.items() if name not in blind}


LABELS = {
    "full": "FrankenBot (full)",
    "open_loop": "open loop",
    "stepwise": "step-wise",
    "rollback": "naive rollback",
    "replan": "full replan",
    "expert": "local LLM",
    "mah": "MAH",
    "no_memory": "w/o HIMM",
    "no_context": "w/o memory context",
    "no_reuse": "w/o reuse",
    "no_tree": "w/o tree",
    "no_skill_pool": "w/o skill pool",
}
ERROR_CLASSES = [
    "planning refused",
    "program rejected",
    "perception",
    "skill execution",
    "anomaly undetected",
    "anomaly unresolved",
    "time limit",
]


@dataclass
class Trial:
    table: str
    system: str
    task: str
    seed: int
    instruction: str
    condition: str = "clean"
    inject: dict[str, Any] | None = None
    brain: dict[str, Any] = field(default_factory=dict)
    cluster: str = "main"
    kind: str = ""  # table 3: first, repeat, paraphrase, variant
    perturb: dict[str, Any] | None = None  # bench.perturb: SceneSpec.perturb
    also: dict[str, Any] | None = None  # a second anomaly, beside `inject` (Table 1's disturbed trials, some)

    def body(self) -> dict[str, Any]:
        out: dict[str, Any] = {"instruction": self.instruction, "scene": {"name": self.task, "seed": self.seed}}
        if self.perturb:
            out["scene"]["perturb"] = self.perturb
        if self.inject:
            out["inject"] = [self.inject, *([self.also] if self.also else [])]
        if self.brain:
            out["brain"] = self.brain
        return out


def disturbance(task: str, seed: int, table: str = "1", p: float = DISTURB_P) -> dict[str, Any] | None:
    """A disturbed trial's anomaly, drawn from its table, task and seed: one that fits the task (with probability p),
    or none."""
    rng = random.Random(f"table{table}/{task}/{seed}")
    if rng.random() >= p:
        return None
    kind, event = rng.choice(FITS[task])
    return drawn(kind, event, f"table{table}/{task}/{seed}")


SECOND_P = 0.3  # a disturbed trial of Table 1 with an anomaly has a second one, of another type, with this probability


def second(task: str, seed: int, first: dict[str, Any] | None) -> dict[str, Any] | None:
    """A second anomaly for Table 1's disturbed trial of `task` and `seed` beside `first`: another type that fits the
    task, drawn by the seed, or none."""
    rng = random.Random(f"table1/{task}/{seed}/second")
    others = [(kind, event) for kind, event in FITS[task] if first is not None and kind != first["type"]]
    if not others or rng.random() >= SECOND_P:
        return None
    kind, event = rng.choice(others)
    return drawn(kind, event, f"table1/{task}/{seed}/second")


def plan_trials(
    tables: set[str],
    seeds: int,
    expert: bool,
    tasks: list[str] | None = None,
    types: list[str] | None = None,
    session_len: int | None = None,
) -> list[Trial]:
    """Every trial of the tables asked for: tasks (Table 1) and types (Table 2) default to all; the session
    (Table 3) has 10 + 2 x seeds tasks unless session_len says."""
    trials: list[Trial] = []
    if "1" in tables:
        for task in tasks or TASKS:
            for seed in range(HELD_OUT, HELD_OUT + seeds):
                for condition in ("clean", "disturbed"):
                    inject = disturbance(task, seed) if condition == "disturbed" else None
                    also = second(task, seed, inject)
                    for system, brain in T1_SYSTEMS.items():
                        brain = {**brain, "memory": False}
                        trials.append(
                            Trial("1", system, task, seed, EXAMPLES[task], condition, inject, brain, also=also)
                        )
    if "2" in tables:
        for kind, (task, event) in TABLE2_ROWS.items():
            if types is not None and kind not in types:
                continue
            for seed in range(HELD_OUT, HELD_OUT + seeds):
                trials.append(Trial("2", "clean", task, seed, EXAMPLES[task], brain={"memory": False}))
                for strategy, brain in T2_STRATEGIES.items():
                    if strategy == "expert" and not expert:
                        continue
                    inject = drawn(kind, event, f"table2/{kind}/{seed}")
                    t = Trial(
                        "2", strategy, task, seed, EXAMPLES[task], "disturbed", inject, {**brain, "memory": False}
                    )
                    t.cluster = "expert" if strategy == "expert" else "main"
                    trials.append(t)
        # the clean runs are shared by the rows of a task and seed: once each
        seen: set[tuple[str, int]] = set()
        kept = []
        for t in trials:
            if t.table == "2" and t.system == "clean":
                if (t.task, t.seed) in seen:
                    continue
                seen.add((t.task, t.seed))
            kept.append(t)
        trials = kept
    if "3" in tables:
        # The mixed session, with anomalies on (drawn as Table 1's disturbed trials are), each step on a held-out seed
        # of its own (HELD_OUT + its index: the session was on seeds 0-29, the tuning range, before).
        steps = session(session_len or 10 + 2 * seeds, seed=0)
        configs = t3_configs()
        for name, options in configs.items():
            for s in steps:
                inject = disturbance(s.scene, HELD_OUT + s.index, table="3")
                trials.append(
                    Trial(
                        "3",
                        name,
                        s.scene,
                        HELD_OUT + s.index,
                        s.instruction,
                        "disturbed" if inject else "clean",
                        inject,
                        options,
                        cluster=f"t3-{name}",
                        kind=s.kind,
                    )
                )
        # The paper's: ten block stackings in a row, each with an anomaly, three runs, each on fresh memory (a quick
        # run, fewer seeds: two runs of three).
        runs, stacks = (T3_RUNS, T3_STACKS) if seeds >= 10 else (2, 3)
        for name, options in configs.items():
            for run in range(runs):
                for i in range(stacks):
                    seed = HELD_OUT + 100 * run + i
                    inject = disturbance(STACK, seed, table="3", p=1.0)
                    trials.append(
                        Trial(
                            "3",
                            name,
                            STACK,
                            seed,
                            EXAMPLES[STACK],
                            "disturbed",
                            inject,
                            options,
                            cluster=f"t3s-{name}-{run + 1}",
                            kind=f"{STACKING} {run + 1}",
                        )
                    )
    return trials


# ---------------------------------------------------------------- running
def classify(rec: dict[str, Any]) -> str | None:
    """The error class of a failed trial (None: it succeeded)."""
    if rec["status"] == "succeeded":
        return None
    reason = (rec.get("reason") or "").lower()
    if "longer than" in reason or "no result from the executor within" in reason:
        return "time limit"
    if not rec.get("program"):
        return "program rejected" if "rejected" in reason else "planning refused"
    injected = [i for i in rec.get("injected", []) if i.get("status") != "not_applied"]
    if any(i.get("status") != "detected" for i in injected):
        return "anomaly undetected"
    if injected:
        return "anomaly unresolved"
    if "locate" in reason or "not visible" in reason or "cannot see" in reason:
        return "perception"
    return "skill execution"


class Runner:
    """The clusters the trials need, started on first use; `robots` robots in each cluster whose trials may run
    side by side (Tables 1 and 2). A Table 3 session runs in its order on one robot of a cluster of its own: up to
    `robots` of those run at once, so as many simulations run at a time either way."""

    def __init__(self, out: Path, expert_url: str | None, robots: int = 1) -> None:
        self.out = out
        self.expert_url = expert_url
        self.robots = robots
        self.clusters: dict[str, Cluster] = {}

    def robots_of(self, name: str) -> list[str]:
        n = 1 if name.startswith("t3") else self.robots
        return [f"ur5e-{i}" for i in range(1, n + 1)]

    def cluster(self, name: str, beside: Iterable[str] = ()) -> Cluster:
        """The cluster `name`, started if it is not up; any other cluster up, except those `beside` it, is stopped
        first (the machine's cores go to the trials)."""
        if name not in self.clusters:
            for other in [c for c in self.clusters if c not in set(beside)]:
                self.stop(other)
            env = dict(CAMERA_OFF)
            if name == "expert":
                assert self.expert_url is not None
                env["FB_EXPERT_BASE_URL"] = self.expert_url
            robots = self.robots_of(name)
            # A short folder of its own (supervisord's socket path is bounded); its recordings move to the results.
            cluster = Cluster(Path(tempfile.mkdtemp(prefix="fb-bench-")), env=env, robots=tuple(robots[1:])).start()
            cluster.wait_healthy(timeout_s=180)
            deadline = time.monotonic() + 120
            while {r["id"] for r in httpx.get(f"{cluster.url}/robots", timeout=10).json()} < set(robots):
                if time.monotonic() > deadline:
                    raise RuntimeError(f"robots {robots} not all connected within 120 s:\n{cluster.log()}")
                time.sleep(0.5)
            self.clusters[name] = cluster
        return self.clusters[name]

    def open(self, names: list[str]) -> None:
        """The clusters `names` up, and no other: the others are stopped first, and those not up start side by side
        (a start is mostly its processes' imports, which both cores share)."""
        for other in [c for c in self.clusters if c not in names]:
            self.stop(other)
        with ThreadPoolExecutor(len(names)) as pool:
            futures = [pool.submit(self.cluster, name, names) for name in names]
        for f in futures:
            f.result()  # the first that failed raises (the ones that started are up: run_all stops them)

    def stop(self, name: str) -> tuple[str, str]:
        """Stop the cluster; its recordings go to <out>/recordings/<name>. Returns (old, new) folder."""
        cluster = self.clusters.pop(name)
        cluster.stop()
        dest = self.out / "recordings" / name
        dest.parent.mkdir(parents=True, exist_ok=True)
        if cluster.record_dir.exists():
            shutil.move(str(cluster.record_dir), dest)
        shutil.rmtree(cluster.tmp, ignore_errors=True)
        return str(cluster.record_dir), str(dest)

    def close(self) -> None:
        for name in list(self.clusters):
            self.stop(name)

    def run(self, trial: Trial, robot: str) -> dict[str, Any]:
        cluster = self.clusters.get(trial.cluster) or self.cluster(trial.cluster)
        t0 = time.monotonic()
        body = {**trial.body(), "robot": robot}
        resp = httpx.post(f"{cluster.url}/tasks", json=body, timeout=30)
        if resp.status_code != 202:
            raise RuntimeError(f"the gateway refused {body}: {resp.status_code} {resp.text}")
        rec = cluster.wait_task(resp.json()["id"], timeout_s=400)
        wall = time.monotonic() - t0
        return {**row(trial, rec, wall), "robot": robot}


def row(trial: Trial, rec: dict[str, Any], wall: float) -> dict[str, Any]:
    timings = rec.get("timings") or {}
    # The gateway's pairings, by type (in the order the injections fired; one that never fired has none).
    by_type = {i.get("type"): i for i in rec.get("injected") or []}

    def fired(spec: dict[str, Any]) -> dict[str, Any]:
        return by_type.get(spec["type"], {"type": spec["type"], "status": "not_fired"})

    injected = fired(trial.inject) if trial.inject else None
    also = [fired(trial.also)] if trial.also else []
    return {
        **asdict(trial),
        "task_id": rec["id"],
        "status": rec["status"],
        "success": rec["status"] == "succeeded",
        "reason": rec.get("reason", ""),
        "error": classify(rec),
        "injected": injected,
        "injected_also": also[0] if also else None,
        "detections": [
            {k: a.get(k) for k in ("detector", "name", "objects", "tier", "resolved")} for a in rec.get("anomalies", [])
        ],
        "wall_s": wall,
        "sim_s": timings.get("sim_s"),
        "robot_s": timings.get("robot_s"),
        "generation_s": timings.get("generation_s", 0.0),
        "planning_s": timings.get("planning_s", 0.0),
        "execution_s": timings.get("execution_s"),
        "vlm_calls": rec.get("vlm_calls", 0),
        "lines_of_code": rec.get("lines_of_code", 0),
        "plan_source": (rec.get("plan_source") or {}).get("kind"),
        "recordings": [],
    }


def _triggers(t: Trial) -> list[tuple[str, str]]:
    """The type and event of each anomaly the trial injects, in order."""
    return [(i["type"], i["on"]) for i in ([t.inject, *([t.also] if t.also else [])] if t.inject else [])]


def rows_from_gateway(db: Path, pending: list[Trial]) -> list[dict[str, Any]]:
    """The rows of the trials a cluster's gateway ended, read from its SQLite file (a run cut short: what it did),
    each record matched to the first trial in `pending` of the same task, seed, instruction, injection and brain
    (which leaves `pending`)."""
    con = sqlite3.connect(f"file:{db}?mode=ro", uri=True)
    records = [json.loads(r) for (r,) in con.execute("SELECT record FROM tasks ORDER BY submitted_at, rowid")]
    con.close()
    rows = []
    for rec in records:
        if rec["status"] not in ("succeeded", "failed", "cancelled") or not rec.get("scene"):
            continue
        inject = [(i["type"], i.get("on")) for i in rec.get("inject", [])]
        brain = BrainOptions(**rec.get("brain", {}))
        for t in pending:
            if (
                (t.task, t.seed, t.instruction) == (rec["scene"]["name"], rec["scene"]["seed"], rec["instruction"])
                and inject == _triggers(t)
                and BrainOptions(**t.brain) == brain
            ):
                pending.remove(t)
                timings = rec.get("timings", {})
                wall = timings.get(f"{rec['status']}_at", 0.0) - timings.get("submitted_at", 0.0)
                rows.append({**row(t, rec, wall), "robot": rec["robot"]})
                break
    return rows


def add_tokens(rows: list[dict[str, Any]], record_dir: Path) -> None:
    """Each trial's prompt and completion tokens (estimated from the texts: the offline planner reports none),
    from the VLM requests and responses its cluster recorded; and the recording files that hold its samples."""
    files = recording_files([record_dir]) if record_dir.exists() else []
    prompt: Counter[str] = Counter()
    completion: Counter[str] = Counter()
    where: dict[str, set[str]] = defaultdict(set)
    for f in files:
        for m in read_recordings([f]):
            parts = m.topic.split("/")
            if len(parts) == 4 and parts[:2] == ["fb", "vlm"]:
                data = m.json()
                if parts[3] == "request":
                    prompt[parts[2]] += sum(tokens(_text(msg["content"])) for msg in data.get("messages", []))
                elif parts[3] == "response" and data.get("ok"):
                    completion[parts[2]] += tokens(data.get("text", ""))
                where[parts[2]].add(str(f))
            elif len(parts) >= 3 and parts[:2] == ["fb", "task"]:
                where[parts[2]].add(str(f))
    for r in rows:  # added up: a trial's samples may be in more than one folder given
        r["prompt_tokens"] = r.get("prompt_tokens", 0) + prompt[r["task_id"]]
        r["completion_tokens"] = r.get("completion_tokens", 0) + completion[r["task_id"]]
        r["recordings"] = sorted({*r.get("recordings", []), *where.get(r["task_id"], set())})
        r["modelled_vlm_s"] = modelled_latency_s(r["vlm_calls"], r["prompt_tokens"], r["completion_tokens"])


def _text(content: Any) -> str:
    if isinstance(content, str):
        return content
    return "\n".join(p.get("text", "") for p in content if isinstance(p, dict) and p.get("type") == "text")


def reachable(url: str | None) -> bool:
    if not url:
        return False
    try:
        return httpx.get(url.rstrip("/") + "/models", timeout=5).status_code == 200
    except httpx.HTTPError:
        return False


def waves(clusters: list[str], runner: Runner) -> list[list[str]]:
    """The clusters in the order they first come, in groups that run at once: a cluster of several robots alone,
    consecutive one-robot clusters (Table 3's sessions) up to `runner.robots` together."""
    out: list[list[str]] = []
    for name in clusters:
        single = len(runner.robots_of(name)) == 1
        if out and single and len(out[-1]) < runner.robots and all(len(runner.robots_of(c)) == 1 for c in out[-1]):
            out[-1].append(name)
        else:
            out.append([name])
    return out


def same_run(trial: Trial) -> tuple[str, str]:
    """What a trial sends, and where: two trials alike in this are one run (a disturbed trial whose draw injects
    nothing is its seed's clean trial; Table 2's clean run of a task and seed is Table 1's full clean one)."""
    return trial.cluster, json.dumps(trial.body(), sort_keys=True)


def shared_rows(trials: list[Trial], rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """The rows of the trials that were not run because a trial alike (same_run) was: its row, as theirs."""
    fields = list(Trial.__dataclass_fields__)
    ran: dict[tuple[str, str], dict[str, Any]] = {}
    have: set[tuple[str, ...]] = set()  # the run's key and the row's table, system and condition
    for r in rows:
        key = same_run(Trial(**{f: r[f] for f in fields}))
        ran.setdefault(key, r)
        have.add((*key, r["table"], r["system"], r["condition"]))
    out = []
    for t in trials:
        key = same_run(t)
        if key in ran and (*key, t.table, t.system, t.condition) not in have:
            first = ran[key]
            like = f"T{first['table']} {first['system']} {first['condition']}"
            out.append({**first, **asdict(t), "same_run_as": like})
            have.add((*key, t.table, t.system, t.condition))
    return out


def run_all(
    trials: list[Trial], runner: Runner, progress: Callable[[int, int, Trial, dict[str, Any]], None]
) -> list[dict[str, Any]]:
    """The trials, wave by wave (waves()): each robot of a wave's clusters takes its cluster's next trial as it is
    free; each cluster's rows get their tokens and recordings once its wave is done. Trials alike (same_run) run
    once, and share the row (marked `same_run_as`)."""
    every, trials, seen = trials, [], set()
    for t in every:  # the first of each kind
        if same_run(t) not in seen:
            seen.add(same_run(t))
            trials.append(t)
    total = len(trials)
    rows: list[dict[str, Any]] = []
    lock = threading.Lock()
    for wave in waves(list(dict.fromkeys(t.cluster for t in trials)), runner):
        queues = {name: [t for t in trials if t.cluster == name] for name in wave}
        done: dict[str, list[dict[str, Any]]] = {name: [] for name in wave}

        def work(
            name: str, robot: str, queues: dict[str, list[Trial]] = queues, done: dict[str, list[dict]] = done
        ) -> None:
            queue = queues[name]
            while True:
                with lock:
                    if not queue:
                        return
                    trial = queue.pop(0)
                r = runner.run(trial, robot)
                with lock:
                    done[name].append(r)
                    rows.append(r)
                    progress(len(rows), total, trial, r)

        try:
            runner.open(wave)
            jobs = [(name, robot) for name in wave for robot in runner.robots_of(name)]
            with ThreadPoolExecutor(len(jobs)) as pool:
                for f in [pool.submit(work, name, robot) for name, robot in jobs]:
                    f.result()
            for name in wave:
                add_tokens(done[name], runner.clusters[name].record_dir)
        finally:
            for name in wave:
                if name in runner.clusters:
                    old, new = runner.stop(name)
                    for r in done[name]:  # relative to the results folder, where they now are
                        moved = [p.replace(old, new, 1) for p in r.get("recordings", [])]
                        r["recordings"] = [os.path.relpath(p, runner.out) for p in moved]
    return rows + shared_rows(every, rows)


# ---------------------------------------------------------------- tables
def pct(k: int, n: int) -> str:
    return f"{k}/{n} ({100 * k / n:.0f} %)" if n else "-"


def interval(k: int, n: int) -> str:
    lo, hi = wilson(k, n)
    return f"[{lo:.2f}, {hi:.2f}]" if n else "-"


def mean(xs: Iterable[float | None]) -> float | None:
    vals = [x for x in xs if x is not None and not math.isnan(x)]
    return statistics.mean(vals) if vals else None


def med(xs: Iterable[float | None]) -> float | None:
    vals = [x for x in xs if x is not None and not math.isnan(x)]
    return statistics.median(vals) if vals else None


def percentile(xs: Iterable[float | None], q: float) -> float | None:
    """The q-th percentile (0-100) of the numbers given, interpolated between the two nearest ranks as numpy's
    default does (None: no numbers)."""
    vals = sorted(x for x in xs if x is not None and not math.isnan(x))
    if not vals:
        return None
    k = (len(vals) - 1) * q / 100
    lo = math.floor(k)
    hi = min(lo + 1, len(vals) - 1)
    return vals[lo] + (vals[hi] - vals[lo]) * (k - lo)


def latency_cell(rs: list[dict[str, Any]]) -> str:
    """p50 and p95 of the detection latency (simulated s from the injection's effect) over the paired injections."""
    lat = [(r["injected"] or {}).get("latency_sim_s") for r in rs if (r["injected"] or {}).get("status") == "detected"]
    p50, p95 = percentile(lat, 50), percentile(lat, 95)
    return "-" if p50 is None or p95 is None else f"{p50:.2f}, {p95:.2f}"


def f1(x: float | None, unit: str = "") -> str:
    return "-" if x is None else f"{x:.1f}{unit}"


def table1(rows: list[dict[str, Any]], head: str = "") -> str:
    t1 = [r for r in rows if r["table"] == "1"]
    out = [
        "# Table 1: task success (simulation)",
        "",
        *([head, ""] if head else []),
        "Each task on the same seeds and trials for each system. A disturbed trial injects one anomaly that fits the "
        "task, drawn by its seed (which, and at which event of the robot), with probability "
        f"{DISTURB_P:g}, and with probability {SECOND_P:g} a second one of another type beside it; the disturbed rows "
        "count the trials that had any injected, and each cell says how many "
        "(k/n). Success is the referee's verdict; the interval is the 95 % Wilson interval. "
        "Time is the robot's: its skills' simulated seconds and the planning's wall seconds (the offline planner's "
        "milliseconds; the simulation runs faster than real time, and its wall time says how fast the simulator "
        "was, which is not the same for every system: it perceives less while no monitor watches), and again with a "
        f"modelled VLM latency per call instead ({MODEL_LATENCY['per_call_s']:g} s + prompt tokens / "
        f"{MODEL_LATENCY['prompt_tok_per_s']:g} + completion tokens / {MODEL_LATENCY['completion_tok_per_s']:g} per "
        "second; modelled). Calls and tokens are per trial (tokens estimated from the texts). Injected: how many "
        "anomalies were injected (a trial may have two), how many did anything (applied), and how many the gateway "
        "paired with a detection about them.",
        "",
        "- **open loop**: the same first program with its monitors removed and the tiers off; the first failure ends "
        "the task (single-shot code generation, as in Code as Policies).",
        "- **step-wise**: the cortex picks one skill call at a time from the scene and the history, one call per step "
        "and per failure (ReAct-style controllers, as in ROSA).",
        "- The paper's baselines, VoxPoser and ReKep, are other systems and are not run here; its column is its own "
        "real-robot FrankenBot figure (10 trials per task; VoxPoser 46 %, ReKep 55 % overall there).",
        "",
    ]
    head = (
        "| task | system | success | 95 % interval | robot time s | robot time s (modelled VLM) | calls | tokens "
        "| injected: applied / detected | paper (real robot) |"
    )
    for condition in ("clean", "disturbed"):
        out += [f"## {condition}", "", head, "|---|---|---|---|---|---|---|---|---|---|"]
        for task in [*TASKS, "**all**"]:
            for system in T1_SYSTEMS:
                rs = [
                    r
                    for r in t1
                    if task in (r["task"], "**all**")
                    and r["system"] == system
                    and r["condition"] == condition
                    and (condition == "clean" or r["inject"])  # disturbed: the trials with an anomaly injected
                ]
                if not rs:
                    continue
                theirs = ""
                if system == "full":
                    ok, ptime = paper.TABLE1.get(task, (sum(v[0] for v in paper.TABLE1.values()), None))
                    theirs = f"{ok}/10, {ptime:g} s" if ptime is not None else f"{ok}/100"
                out.append(f"| {task} | {LABELS[system]} | {_t1_cells(rs)} | {theirs} |")
        out.append("")
    return "\n".join(out)


def _t1_cells(rs: list[dict[str, Any]]) -> str:
    k, n = sum(r["success"] for r in rs), len(rs)
    robot = mean(robot_s(r) for r in rs)
    modelled = mean(robot_s(r, modelled=True) for r in rs)
    calls = mean(r["vlm_calls"] for r in rs)
    toks = mean(r["prompt_tokens"] + r["completion_tokens"] for r in rs)
    injected = [r["injected"] or {} for r in rs if r["inject"]]
    injected += [r.get("injected_also") or {} for r in rs if r.get("also")]  # the second anomalies
    applied = sum(i.get("status") in ("detected", "undetected") for i in injected)  # did something
    detected = sum(i.get("status") == "detected" for i in injected)
    anomalies = f"{len(injected)}: {applied} / {detected}" if injected else "-"
    return f"{pct(k, n)} | {interval(k, n)} | {f1(robot)} | {f1(modelled)} | {f1(calls)} | {f1(toks)} | {anomalies}"


def robot_s(r: dict[str, Any], modelled: bool = False) -> float | None:
    """A trial's time on the robot's clock: its skills' simulated seconds plus the planning's wall seconds; modelled:
    with the modelled VLM latency of its calls in place of the generation's own (None: no simulated time)."""
    if r.get("sim_s") is None:
        return None
    t = r["sim_s"] + (r.get("planning_s") or 0.0)
    return t - (r.get("generation_s") or 0.0) + r["modelled_vlm_s"] if modelled else t


def penalties(rows: list[dict[str, Any]]) -> dict[str, dict[str, float | None]]:
    """Per trial of Table 2: its time penalty against the clean run of the same task and seed."""
    # Table 2's clean run of a task and seed is Table 1's full clean one where Table 1 ran it (same_run_as): a run cut
    # short has only that one.
    clean = {
        (r["task"], r["seed"]): r
        for r in rows
        if r["table"] == "1" and r["system"] == "full" and r["condition"] == "clean"
    }
    clean.update({(r["task"], r["seed"]): r for r in rows if r["table"] == "2" and r["system"] == "clean"})
    out: dict[str, dict[str, float | None]] = {}
    for r in rows:
        c = clean.get((r["task"], r["seed"]))
        if r["table"] != "2" or r["system"] == "clean" or c is None or not c["success"]:
            continue  # (a failed clean run is no measure of what the anomaly cost)
        sim = r["sim_s"] - c["sim_s"] if r["sim_s"] is not None and c["sim_s"] is not None else None
        robot = r["robot_s"] - c["robot_s"] if r.get("robot_s") is not None and c.get("robot_s") is not None else None
        wall = r["wall_s"] - c["wall_s"]
        model = wall + r["modelled_vlm_s"] - c["modelled_vlm_s"]
        out[r["task_id"]] = {"sim": sim, "robot": robot, "wall": wall, "modelled": model}
    return out


def spread(xs: Iterable[float | None]) -> str:
    """Median [interquartile range] of the numbers given; N/A where there are none."""
    vals = [x for x in xs if x is not None and not math.isnan(x)]
    if not vals:
        return "N/A"
    return f"{med(vals):.1f} [{percentile(vals, 25):.1f}, {percentile(vals, 75):.1f}]"


def table2(rows: list[dict[str, Any]], expert_note: str, head: str = "") -> str:
    pen = penalties(rows)
    t2 = [r for r in rows if r["table"] == "2" and r["system"] != "clean"]
    out = [
        "# Table 2: anomaly handling (simulation)",
        "",
        *([head, ""] if head else []),
        "Each type injected on a task where it fits, on N seeds, under four strategies. SR: the referee's success, "
        "with its 95 % Wilson interval. Detected: the injection paired with a detection about the thing injected, by "
        "the gateway (outside the brain); an undetected injection is a failure of detection even where the task "
        "succeeds. Latency: of the paired detections, simulated seconds from the injection's effect to the "
        "detection, p50 and p95 (services/gateway/sightings.py says which detections can see each type, and within "
        "what window). Δt: the time penalty against the clean run of the same task and seed, over the trials that "
        "succeeded (N/A: none did), median [interquartile range]: on the robot's clock (from the task's beginning "
        "to its end, the brain's modelled thinking lived through in simulated time), and on the wall clock "
        "(how fast this machine simulated).",
        "",
        "- **naive rollback**: on a detected anomaly, back to the failed stage's start (the first of its locates: its "
        "objects located afresh) and on from there, up to 3 times, no diagnosis.",
        "- **full replan**: every detected anomaly straight to the cortex (tier 3), with MAH's budget of attempts "
        "beyond the tree's own handlers (its tier-2 recoveries as replans too: 5).",
        f"- **local LLM**: every anomaly to the anomaly expert's language model alone. {expert_note}",
        "- **MAH**: the three tiers.",
        "- paper: its real-robot SR and Δt for the same type and strategy.",
        "- magnitudes, drawn by each seed (the same for every strategy), uniformly from: "
        + "; ".join(
            f"{kind} " + ", ".join(f"{p} {a:g}-{b:g}" for p, (a, b) in ranges.items())
            for kind, ranges in MAGNITUDES.items()
        )
        + "; the rest at their defaults. Each fires "
        + ", ".join(f"{a:g}-{b:g} s after {event}" for event, (a, b) in DELAYS.items())
        + " (the trials' rows in trials.jsonl hold each draw).",
        "",
        "| class | anomaly | task | strategy | SR | 95 % interval | detected | latency sim s p50, p95 "
        "| Δt robot s | Δt wall s | calls | paper SR, Δt |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for cls, kinds in CLASSES.items():
        for kind in kinds:
            task = TABLE2_ROWS[kind][0]
            for strategy in T2_STRATEGIES:
                rs = [r for r in t2 if r["inject"]["type"] == kind and r["system"] == strategy]
                psr, pdt = paper.TABLE2[kind][strategy]
                theirs = f"{psr:.0%}, {'N/A' if pdt is None else f'{pdt:g} s'}"
                if not rs:
                    out.append(f"| {cls} | {kind} | {task} | {LABELS[strategy]} | not run | | | | | | | {theirs} |")
                    continue
                k = sum(r["success"] for r in rs)
                det = sum((r["injected"] or {}).get("status") == "detected" for r in rs)
                applied = sum((r["injected"] or {}).get("status") in ("detected", "undetected") for r in rs)
                p = [pen[r["task_id"]] for r in rs if r["task_id"] in pen and r["success"]]
                out.append(
                    f"| {cls} | {kind} | {task} | {LABELS[strategy]} | {pct(k, len(rs))} | {interval(k, len(rs))} | "
                    f"{det}/{applied} | {latency_cell(rs)} | {spread(x['robot'] for x in p)} | "
                    f"{spread(x['wall'] for x in p)} | {f1(mean(r['vlm_calls'] for r in rs))} | {theirs} |"
                )
    return "\n".join(out) + "\n"


def table3(rows: list[dict[str, Any]], head: str = "") -> str:
    t3 = [r for r in rows if r["table"] == "3" and not r["kind"].startswith(STACKING)]
    n = len({r["seed"] for r in t3})
    disturbed = sum(bool(r["inject"]) for r in t3 if r["system"] == "full")
    kinds = Counter(r["kind"] for r in t3 if r["system"] == "full")
    out = [
        "# Table 3: ablation (simulation)",
        "",
        *([head, ""] if head else []),
        f"One session of {n} tasks ({', '.join(f'{v} {k}' for k, v in kinds.items())}; {disturbed} with an anomaly "
        "injected, drawn as Table 1's disturbed trials are), each configuration on a fresh cluster (empty memory). "
        "Success: the referee's; calls per task; lines of code per program the cortex "
        "wrote (main and its monitors, as the record counts them); generation: the time planning took per task "
        "(and with the modelled VLM latency, modelled); execution: the simulated seconds its skills took (the "
        "robot's time; the simulation's wall time depends on how much it perceives, less without monitors).",
        "",
        "- **w/o HIMM**: no stored program reused, no memory in prompts (FB_MEMORY=off for the task).",
        "- **w/o tree**: programs restricted to a flat sequence of skill calls (no if, loops, jumps, composites or "
        "monitors); anomalies go to replanning.",
        "- **w/o memory context**: memory's lessons, similar tasks and short-term memory out of the prompt (stored "
        "programs still reused).",
        "- **w/o reuse**: no stored program reused with no call (the prompt's memory stays).",
        "- **w/o skill pool**: no learned skill or kept template offered or called.",
        "",
        "| configuration | success | 95 % interval | VLM calls / task | LOC / program | generation s "
        "| generation s (modelled VLM) | execution s (simulated) | paper (real robot) |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for name in T3_CONFIGS:
        rs = [r for r in t3 if r["system"] == name]
        if not rs:
            if t3 and name in RULE_PLANNER_BLIND and (not head or PROGRAMS_BY in head):
                out.append(f"| {LABELS[name]} | {RULE_PLANNER_BLIND[name]} (not run) | | | | | | | {_paper3(name)} |")
            continue
        k = sum(r["success"] for r in rs)
        out.append(
            f"| {LABELS[name]} | {pct(k, len(rs))} | {interval(k, len(rs))} | {f1(mean(r['vlm_calls'] for r in rs))} | "
            f"{f1(mean(_written(rs)))} | {f1(mean(r['generation_s'] for r in rs))} | "
            f"{f1(mean(r['generation_s'] + r['modelled_vlm_s'] for r in rs))} | "
            f"{f1(mean(r['sim_s'] for r in rs))} | {_paper3(name)} |"
        )
    return "\n".join(out) + "\n" + _table3_stacking(rows)


def _paper3(name: str) -> str:
    """The paper's own Table 3 figures for a configuration ("-": it has none, such as memory's split)."""
    if name not in paper.TABLE3:
        return "-"
    sr, calls, loc, gen, exe = paper.TABLE3[name]
    return f"{sr:.0%}, {calls:g} calls, {loc} LOC, {gen:g} / {exe:g} s"


def _over(
    runs: list[list[dict[str, Any]]], per_run: Callable[[list[dict[str, Any]]], float | None], fmt: str = ".1f"
) -> str:
    """Each run's figure, then their mean ± standard deviation ("-": no run has one)."""
    vals = [v for v in (per_run(rs) for rs in runs) if v is not None]
    if not vals:
        return "-"
    sd = statistics.stdev(vals) if len(vals) > 1 else 0.0
    return f"{statistics.mean(vals):{fmt}} ± {sd:{fmt}}"


def _written(rs: list[dict[str, Any]]) -> list[int]:
    """The lines of code of each program the cortex wrote (not a stored one)."""
    return [r["lines_of_code"] for r in rs if r["plan_source"] == "vlm" and r["lines_of_code"]]


def _table3_stacking(rows: list[dict[str, Any]]) -> str:
    """Table 3 as the paper ran it: each configuration's runs of consecutive block stackings with an anomaly each,
    mean and standard deviation over the runs of each run's figure."""
    t3 = [r for r in rows if r["table"] == "3" and r["kind"].startswith(STACKING)]
    if not t3:
        return ""
    out = [
        "",
        f"## Block stackings in a row, each with an anomaly, over runs (the paper's: {T3_STACKS} in a row, "
        f"{T3_RUNS} runs)",
        "",
        "Each run on a fresh cluster (empty memory); each trial's anomaly drawn by its seed, as Table 1's are, with "
        "its magnitudes. Each figure is the run's (success rate, mean per task), then mean ± standard deviation over "
        "the runs.",
        "",
        "| configuration | runs | success | VLM calls / task | LOC / program | generation s (modelled VLM) "
        "| execution s (simulated) | paper (real robot) |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for name in T3_CONFIGS:
        runs = [[r for r in t3 if r["system"] == name and r["kind"] == f"{STACKING} {i + 1}"] for i in range(T3_RUNS)]
        runs = [rs for rs in runs if rs]
        if not runs:
            if name in RULE_PLANNER_BLIND:
                out.append(f"| {LABELS[name]} | | {RULE_PLANNER_BLIND[name]} (not run) | | | | | {_paper3(name)} |")
            continue
        out.append(
            f"| {LABELS[name]} | {len(runs)} | "
            f"{_over(runs, lambda rs: 100 * sum(r['success'] for r in rs) / len(rs), '.0f')} % | "
            f"{_over(runs, lambda rs: mean(r['vlm_calls'] for r in rs))} | "
            f"{_over(runs, lambda rs: mean(_written(rs)))} | "
            f"{_over(runs, lambda rs: mean(r['generation_s'] + r['modelled_vlm_s'] for r in rs))} | "
            f"{_over(runs, lambda rs: mean(r['sim_s'] for r in rs))} | {_paper3(name)} |"
        )
    return "\n".join(out) + "\n"


def errors(rows: list[dict[str, Any]]) -> tuple[str, Counter[str]]:
    failed = [r for r in rows if r["error"]]
    counts = Counter(r["error"] for r in failed)
    out = [
        "# Error breakdown",
        "",
        f"Every failed trial of this run ({len(failed)} of {len(rows)}), in one class: the planner refused, its "
        "program was rejected, perception (a locate that failed), a skill that failed, an injected anomaly not "
        "detected, one detected and not resolved, the time limit.",
        "",
        "| class | failed trials | share |",
        "|---|---|---|",
    ]
    for c in ERROR_CLASSES:
        out.append(f"| {c} | {counts[c]} | {counts[c] / len(failed):.0%} |" if failed else f"| {c} | 0 | - |")
    out += [
        "",
        "## By table and system",
        "",
        "| table | system | " + " | ".join(ERROR_CLASSES) + " |",
        "|---|---|" + "---|" * len(ERROR_CLASSES),
    ]
    for (table, system), group in sorted(_groups(failed).items()):
        each = Counter(r["error"] for r in group)
        cells = " | ".join(str(each[e]) for e in ERROR_CLASSES)
        out.append(f"| {table} | {LABELS.get(system, system)} | {cells} |")
    out += ["", "## Each failure", ""]
    out += [
        f"- table {r['table']} {r['system']} {r['task']} seed {r['seed']} ({r['error']}): {r['reason'][:160]}"
        for r in failed
    ]
    return "\n".join(out) + "\n", counts


def _groups(rows: list[dict[str, Any]]) -> dict[tuple[str, str], list[dict[str, Any]]]:
    out: dict[tuple[str, str], list[dict[str, Any]]] = defaultdict(list)
    for r in rows:
        out[(r["table"], r["system"])].append(r)
    return out


# ---------------------------------------------------------------- plots
def plots(rows: list[dict[str, Any]], counts: Counter[str], out: Path) -> list[Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    made: list[Path] = []
    t1 = [r for r in rows if r["table"] == "1"]
    if t1:
        fig, axes = plt.subplots(1, 2, figsize=(13, 4.5), sharey=True)
        for ax, condition in zip(axes, ("clean", "disturbed"), strict=True):
            width = 0.8 / len(T1_SYSTEMS)
            for i, system in enumerate(T1_SYSTEMS):
                xs, ys, lo, hi = [], [], [], []
                for j, task in enumerate(TASKS):
                    rs = [
                        r
                        for r in t1
                        if r["task"] == task
                        and r["system"] == system
                        and r["condition"] == condition
                        and (condition == "clean" or r["inject"])  # disturbed: with an anomaly injected
                    ]
                    if not rs:
                        continue
                    k, n = sum(r["success"] for r in rs), len(rs)
                    a, b = wilson(k, n)
                    xs.append(j + (i - 1) * width)
                    ys.append(k / n)
                    lo.append(k / n - a)
                    hi.append(b - k / n)
                ax.bar(xs, ys, width, yerr=[lo, hi], capsize=2, label=LABELS[system])
            ax.set_xticks(range(len(TASKS)), [t.replace("_", "\n") for t in TASKS], fontsize=7)
            ax.set_title(f"Table 1, {condition}: success (95 % Wilson interval)")
            ax.set_ylim(0, 1.05)
        axes[0].set_ylabel("success rate")
        axes[1].legend(fontsize=8)
        fig.tight_layout()
        made.append(out / "table1_success.png")
        fig.savefig(made[-1], dpi=110)
        plt.close(fig)
    t2 = [r for r in rows if r["table"] == "2" and r["system"] != "clean"]
    if t2:
        kinds = [k for ks in CLASSES.values() for k in ks]
        strategies = list(T2_STRATEGIES)
        grid = [[math.nan] * len(strategies) for _ in kinds]
        for i, kind in enumerate(kinds):
            for j, s in enumerate(strategies):
                rs = [r for r in t2 if r["inject"]["type"] == kind and r["system"] == s]
                if rs:
                    grid[i][j] = sum(r["success"] for r in rs) / len(rs)
        fig, ax = plt.subplots(figsize=(6.5, 6))
        im = ax.imshow(grid, vmin=0, vmax=1, cmap="RdYlGn", aspect="auto")
        ax.set_xticks(range(len(strategies)), [LABELS[s] for s in strategies])
        ax.set_yticks(range(len(kinds)), kinds)
        for i in range(len(kinds)):
            for j in range(len(strategies)):
                ax.text(
                    j,
                    i,
                    "not run" if math.isnan(grid[i][j]) else f"{grid[i][j]:.0%}",
                    ha="center",
                    va="center",
                    fontsize=8,
                )
        fig.colorbar(im, label="success rate")
        ax.set_title("Table 2: success per anomaly type and strategy")
        fig.tight_layout()
        made.append(out / "table2_success.png")
        fig.savefig(made[-1], dpi=110)
        plt.close(fig)
    t3 = [r for r in rows if r["table"] == "3" and not r["kind"].startswith(STACKING)]  # the mixed session
    if t3:
        fig, ax = plt.subplots(figsize=(8, 4))
        for name in T3_CONFIGS:
            rs = sorted((r for r in t3 if r["system"] == name), key=lambda r: r["seed"])
            if rs:
                xs = [r["seed"] - HELD_OUT for r in rs]  # its place in the session
                ax.plot(xs, _running_mean([r["vlm_calls"] for r in rs]), label=LABELS[name])
        ax.set_xlabel("task in the session")
        ax.set_ylabel("VLM calls per task (running mean)")
        ax.set_title("Table 3: calls per task across the session")
        ax.legend(fontsize=8)
        fig.tight_layout()
        made.append(out / "table3_calls.png")
        fig.savefig(made[-1], dpi=110)
        plt.close(fig)
    if counts:
        fig, ax = plt.subplots(figsize=(7, 3.5))
        ax.barh(ERROR_CLASSES, [counts[c] for c in ERROR_CLASSES])
        ax.invert_yaxis()
        ax.set_xlabel("failed trials")
        ax.set_title("Error breakdown")
        fig.tight_layout()
        made.append(out / "errors.png")
        fig.savefig(made[-1], dpi=110)
        plt.close(fig)
    return made


def _running_mean(xs: list[int]) -> list[float]:
    total, out = 0, []
    for i, x in enumerate(xs, 1):
        total += x
        out.append(total / i)
    return out


# ---------------------------------------------------------------- main
def git_commit() -> str:
    try:
        return subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True, check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


PROGRAMS_BY = "the embedded rule planner (services/planner/offline.py)"


def programs_by(env: dict[str, str] | None = None) -> str:
    """What writes the programs of the clusters the bench starts (they take this environment): the model at
    FB_VLM_BASE_URL (`make bench VLM_URL=... VLM_MODEL=...`), else the embedded rule planner."""
    env = dict(os.environ) if env is None else env
    url = env.get("FB_VLM_BASE_URL")
    if not url:
        return PROGRAMS_BY
    return f"the model {env.get('FB_VLM_MODEL') or 'gpt-4o'} at {url} (OpenAI-compatible)"


CLOCK = "the robot's (lock-step, the brain's modelled thinking lived through in simulated time: shared/latency.py)"


def headline(rows: list[dict[str, Any]], table: str, settings: dict[str, Any]) -> str:
    """What was measured, ahead of each table: what wrote the programs, the commit, the seeds, n, the clock, the
    date."""
    rs = [r for r in rows if r["table"] == table]
    seeds = sorted({r["seed"] for r in rs})
    span = f"{seeds[0]}-{seeds[-1]}" if seeds else "none"
    held = " (held out)" if seeds and seeds[0] >= HELD_OUT else ""
    u = str(settings.get("utc", ""))  # 20261224T101500Z
    date = f"{u[:4]}-{u[4:6]}-{u[6:8]}" if len(u) >= 8 else "-"
    n = "k/n in each cell" if table == "1" else f"n per cell {len(seeds)}, one trial a seed"
    if table == "3":
        mixed = sorted({r["seed"] for r in rs if not r["kind"].startswith(STACKING)})
        stacked = sorted({r["seed"] for r in rs if r["kind"].startswith(STACKING)})
        span = f"the session's tasks on seeds {mixed[0]}-{mixed[-1]} (held out)" if mixed else "no session"
        if stacked:
            span += f", the stacking runs' seeds {stacked[0]}-{stacked[-1]} (held out)"
        held, n = "", "n per configuration: its tasks"
    return (
        f"Programs by {settings.get('programs_by', PROGRAMS_BY)}; commit {settings.get('commit', 'unknown')}; "
        f"seeds {span}{held}; {n}; "
        f"clock: {CLOCK}; {date}."
    )


def write(out: Path, rows: list[dict[str, Any]], settings: dict[str, Any], expert_note: str) -> list[Path]:
    out.mkdir(parents=True, exist_ok=True)
    with (out / "trials.jsonl").open("w") as f:
        for r in rows:
            f.write(json.dumps(r) + "\n")
    tables = {r["table"] for r in rows}
    written = []
    if "1" in tables:
        (out / "table1.md").write_text(table1(rows, headline(rows, "1", settings)))
        written.append(out / "table1.md")
    if "2" in tables:
        (out / "table2.md").write_text(table2(rows, expert_note, headline(rows, "2", settings)))
        written.append(out / "table2.md")
    if "3" in tables:
        (out / "table3.md").write_text(table3(rows, headline(rows, "3", settings)))
        written.append(out / "table3.md")
    text, counts = errors(rows)
    (out / "errors.md").write_text(text)
    written.append(out / "errors.md")
    written += plots(rows, counts, out)
    (out / "run.json").write_text(json.dumps(settings, indent=2) + "\n")
    return written


def local_llm_note(url: str | None, reached: bool) -> str:
    """What Table 2 says of its local-LLM column."""
    if reached:
        return f"Its model: the endpoint {url}."
    if url:
        return f"Not run: no model answered at {url}."
    return "Not run: no local model was reachable (give --expert-url; `make local-llm` builds one)."


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--tables", default="1,2,3")
    ap.add_argument("--out", type=Path, default=None, help="default: bench/results/<UTC date-time>")
    ap.add_argument(
        "--expert-url",
        default=os.environ.get("FB_BENCH_EXPERT_URL"),
        help="the local model's OpenAI-compatible endpoint for the local-LLM column (e.g. http://127.0.0.1:8081/v1)",
    )
    ap.add_argument("--tasks", default=None, help="Table 1's tasks, comma-separated (default: all ten)")
    ap.add_argument("--types", default=None, help="Table 2's anomaly types, comma-separated (default: all ten)")
    ap.add_argument("--session", type=int, default=None, help="Table 3's session length (default: 10 + 2 x seeds)")
    ap.add_argument(
        "--robots", type=int, default=2, help="robots per cluster for Tables 1 and 2, each trial on one (default 2)"
    )
    ap.add_argument(
        "--from-gateway",
        nargs="+",
        type=Path,
        default=None,
        help="rows from the gateways' SQLite files of a run cut short (the trials planned by the other arguments), "
        "with --recordings for the tokens",
    )
    ap.add_argument("--recordings", nargs="*", type=Path, default=[], help="with --from-gateway: the recordings")
    ap.add_argument(
        "--render", type=Path, default=None, help="write the tables and plots again from a trials(.partial).jsonl"
    )
    ap.add_argument("--latest", action="store_true", help="also copy the results to bench/results/latest")
    args = ap.parse_args(argv)
    stamp = time.strftime("%Y%m%dT%H%M%SZ", time.gmtime())
    if args.render is not None:  # the recordings' tokens are in the rows already (a partial run: none)
        rows = [json.loads(line) for line in args.render.read_text().splitlines() if line.strip()]
        for r in rows:
            r.setdefault("prompt_tokens", 0)
            r.setdefault("completion_tokens", 0)
            r.setdefault("modelled_vlm_s", modelled_latency_s(r["vlm_calls"], 0, 0))
        # The run's own settings (its commit, elapsed time, machine) stay, with when and by what it was rendered.
        beside = args.render.parent / "run.json"
        settings = json.loads(beside.read_text()) if beside.exists() else {}
        note = local_llm_note(settings.get("expert_url"), settings.get("expert_url") is not None)
        settings |= {"rendered_from": args.render.name, "rendered_by": git_commit(), "rendered_utc": stamp}
        for path in write(args.out or args.render.parent, rows, settings, note):
            print(f"wrote {path}")
        return 0
    out = args.out or RESULTS / stamp
    if args.from_gateway:
        planned = plan_trials(
            set(args.tables.split(",")),
            args.seeds,
            reachable(args.expert_url),
            tasks=args.tasks.split(",") if args.tasks else None,
            types=args.types.split(",") if args.types else None,
            session_len=args.session,
        )
        rows, every = [], list(planned)
        for db in args.from_gateway:
            rows += rows_from_gateway(db, planned)
        for rec_dir in args.recordings:
            add_tokens(rows, rec_dir)
        for r in rows:
            r.setdefault("prompt_tokens", 0)
            r.setdefault("completion_tokens", 0)
            r.setdefault("modelled_vlm_s", modelled_latency_s(r["vlm_calls"], 0, 0))
        rows += shared_rows(every, rows)
        settings = {"from_gateway": [str(p) for p in args.from_gateway], "planned": len(planned), "ended": len(rows)}
        for path in write(out, rows, settings, "Not run in this run."):
            print(f"wrote {path}")
        return 0
    expert = reachable(args.expert_url)
    note = local_llm_note(args.expert_url, expert)
    trials = plan_trials(
        set(args.tables.split(",")),
        args.seeds,
        expert,
        tasks=args.tasks.split(",") if args.tasks else None,
        types=args.types.split(",") if args.types else None,
        session_len=args.session,
    )
    print(f"{len(trials)} trials, {args.seeds} seeds, tables {args.tables}; results in {out}", flush=True)
    t0 = time.monotonic()

    out.mkdir(parents=True, exist_ok=True)
    partial = out / "trials.partial.jsonl"  # each trial as it ends: a run cut short keeps what it did

    def progress(k: int, n: int, trial: Trial, r: dict[str, Any]) -> None:
        with partial.open("a") as f:
            f.write(json.dumps(r) + "\n")
        elapsed = time.monotonic() - t0
        left = elapsed / k * (n - k)
        inj = f" +{trial.inject['type']}" if trial.inject else ""
        print(
            f"[{k}/{n}] {elapsed / 60:5.1f} min, ~{left / 60:.1f} min left | T{trial.table} {trial.system:<13} "
            f"{trial.task:<16} seed {trial.seed}{inj}: {r['status']}, {r['vlm_calls']} calls, {r['wall_s']:.1f} s",
            flush=True,
        )

    runner = Runner(out, args.expert_url if expert else None, robots=args.robots)
    try:
        rows = run_all(trials, runner, progress)
    finally:
        runner.close()
    settings = {
        "commit": git_commit(),
        "programs_by": programs_by(),
        "utc": stamp,
        "seeds": args.seeds,
        "tables": args.tables,
        "trials": len(rows),
        "elapsed_s": round(time.monotonic() - t0, 1),
        "machine": {"cpus": os.cpu_count(), "platform": platform.platform(), "python": sys.version.split()[0]},
        "load_average_end": os.getloadavg(),
        "cluster_env": CAMERA_OFF,
        "robots": args.robots,
        "expert_url": args.expert_url if expert else None,
        "modelled_vlm_latency": MODEL_LATENCY,
        "disturb_p": DISTURB_P,
    }
    for path in write(out, rows, settings, note):
        print(f"wrote {path}")
    for name in ("table1.md", "table2.md", "table3.md", "errors.md"):
        if (out / name).exists():
            print("\n" + (out / name).read_text())
    if args.latest:
        latest = RESULTS / "latest"
        shutil.rmtree(latest, ignore_errors=True)
        shutil.copytree(out, latest, ignore=shutil.ignore_patterns("recordings"))
        print(f"copied to {latest}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
