"""The hippocampus over a session: a seeded sequence of tasks through the real cluster, with memory on and off.

The sequence (50 tasks by default) covers all ten tasks: a task's first appearance, exact repeats, paraphrases
(other words for the same task), variants (another colour, another pair of blocks) and so on. Each trial's scene
seed is its place in the sequence. The bench knows what each instruction asks for (its own table below, written
apart from shared.intent), so a reused program whose signature is not the instruction's counts as a wrong reuse.

Prints per kind of task: VLM calls (mean), reuse hits, wrong reuses and success (the referee's verdict), with memory
on and with FB_MEMORY=off; templates kept and demoted; the prompt tokens the VLM requests carried (estimated from
the recorded requests); and, in-process, retrieval latency (context and reuse) at 10,000 stored tasks.
Usage: python -m bench.memory_session [--tasks 50] [--seed 0] [--stored 10000]
"""

from __future__ import annotations

import argparse
import random
import sqlite3
import statistics
import tempfile
import time
from collections import Counter, defaultdict
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import httpx

from services.cluster import Cluster
from services.memory.core import TaskMemory
from services.memory.pool import main_body
from services.planner.prompt import tokens
from shared.messages import TaskResult
from shared.recording import read_recording

TRASH = (
    "sort_trash(can1=can_1, can2=can_2, paper1=paper_1, paper2=paper_2, paper_bin=paper_bin, "
    "recycling_bin=recycling_bin)"
)
# Per task: its scene, and phrasings with what each asks for (the signature key it must be served by).
PHRASINGS: dict[str, tuple[str, list[tuple[str, str]]]] = {
    "pick": (
        "block_picking",
        [
            ("pick up the red block", "pick(object=red_block)"),
            ("grab the red cube", "pick(object=red_block)"),
            ("could you lift the red block up, please?", "pick(object=red_block)"),
            ("pick up the green block", "pick(object=green_block)"),
            ("take the blue brick", "pick(object=blue_block)"),
        ],
    ),
    "stack": (
        "block_stacking",
        [
            ("stack the red block on the blue block", "stack(top=red_block, base=blue_block)"),
            ("place the red cube onto the blue one", "stack(top=red_block, base=blue_block)"),
            ("put the red block on top of the blue block", "stack(top=red_block, base=blue_block)"),
            ("stack the blue block on the red block", "stack(top=blue_block, base=red_block)"),
            ("put the green cube on the blue cube", "stack(top=green_block, base=blue_block)"),
        ],
    ),
    "drawer": (
        "drawer_closing",
        [
            (w, "close_drawer(drawer=drawer)")
            for w in ("close the drawer", "push the drawer shut", "shut the drawer", "Please close the drawer.")
        ],
    ),
    "button": (
        "button_pressing",
        [
            (w, "press_button(button=button)")
            for w in ("press the button", "hit the button!", "push the button", "click the switch")
        ],
    ),
    "toy": (
        "toy_storing",
        [
            (w, "store(object=toy, container=storage_box)")
            for w in (
                "put the toy in the box",
                "store the toy",
                "place the toy into the storage bin",
                "put the toy away",
            )
        ],
    ),
    "shoes": (
        "shoes_packing",
        [
            (w, "pack(left=left_shoe, right=right_shoe, container=shoebox)")
            for w in (
                "pack the shoes",
                "put the shoes in the box",
                "pack both shoes into the shoebox",
                "pack up the shoes",
            )
        ],
    ),
    "trash": (
        "trash_sorting",
        [
            (w, TRASH)
            for w in (
                "sort the trash",
                "put the rubbish in the right bins",
                "sort out the garbage",
                "sort the recycling",
            )
        ],
    ),
    "usb": (
        "usb_plugging",
        [
            (w, "plug(plug=usb_plug, port=usb_port)")
            for w in ("plug in the usb", "insert the usb plug into the port", "connect the usb", "push the usb plug in")
        ],
    ),
    "pen": (
        "pen_reorienting",
        [
            (w, "stand_upright(object=pen, holder=pen_holder)")
            for w in (
                "put the pen in the pen holder",
                "stand the pen up in the holder",
                "put the pen in the holder",
                "stand the pen upright",
            )
        ],
    ),
    "tea": (
        "tea_pouring",
        [
            (w, "pour(vessel=teapot, target=cup)")
            for w in (
                "pour the tea into the cup",
                "fill the cup with tea",
                "pour the tea",
                "pour tea from the teapot into the cup",
            )
        ],
    ),
}


@dataclass(frozen=True)
class Trial:
    index: int
    task: str
    scene: str
    instruction: str
    expected: str  # the signature key the instruction asks for
    kind: str  # first (the task's first appearance), repeat, paraphrase, variant


def session(n: int, seed: int) -> list[Trial]:
    """The seeded sequence: every task first appears once; after that repeats, paraphrases and variants."""
    rng = random.Random(seed)
    order = list(PHRASINGS)
    rng.shuffle(order)
    seen: dict[str, list[tuple[str, str]]] = {}  # per task: the (instruction, key) pairs asked so far
    trials: list[Trial] = []
    for i in range(n):
        remaining = [t for t in order if t not in seen]
        if remaining and (not seen or rng.random() < 0.35 or n - i <= len(remaining)):
            task = remaining[0]
            instruction, key = PHRASINGS[task][1][0]
            kind = "first"
        else:
            task = rng.choice(list(seen))
            asked = seen[task]
            roll = rng.random()
            if roll < 0.3:
                instruction, key = rng.choice(asked)
                kind = "repeat"
            else:
                keys_seen = {k for _, k in asked}
                words_seen = {w for w, _ in asked}
                fresh = [(w, k) for w, k in PHRASINGS[task][1] if w not in words_seen]
                same = [(w, k) for w, k in fresh if k in keys_seen]
                other = [(w, k) for w, k in fresh if k not in keys_seen]
                if roll < 0.75 and same:
                    (instruction, key), kind = rng.choice(same), "paraphrase"
                elif other:
                    (instruction, key), kind = rng.choice(other), "variant"
                else:
                    instruction, key = rng.choice(asked)
                    kind = "repeat"
        seen.setdefault(task, []).append((instruction, key))
        trials.append(Trial(i, task, PHRASINGS[task][0], instruction, key, kind))
    return trials


def run_session(trials: list[Trial], memory: str) -> tuple[list[dict[str, Any]], dict[str, Any]]:
    """Each trial through a fresh cluster; the records, and what memory and the recording hold afterwards."""
    out: list[dict[str, Any]] = []
    with tempfile.TemporaryDirectory() as tmp:
        cluster = Cluster(Path(tmp), env={"FB_MEMORY": memory}).start()
        try:
            cluster.wait_healthy()
            for t in trials:
                body = {"instruction": t.instruction, "scene": {"name": t.scene, "seed": t.index}}
                resp = httpx.post(f"{cluster.url}/tasks", json=body, timeout=10)
                resp.raise_for_status()
                rec = cluster.wait_task(resp.json()["id"], timeout_s=300)
                out.append(rec)
                src = rec.get("plan_source") or {}
                print(
                    f"  [{memory}] {t.index:>2} {t.kind:<10} {t.instruction[:44]:<44} {rec['status']:<9} "
                    f"calls {rec['vlm_calls']}  {src.get('kind', '?')}",
                    flush=True,
                )
        finally:
            cluster.stop()
        extra: dict[str, Any] = {"templates": Counter[str](), "skills": Counter[str](), "prompt_tokens": []}
        db = cluster.data_dir / "memory.sqlite3"
        if db.is_file():
            con = sqlite3.connect(db)
            extra["templates"] = Counter(r[0] for r in con.execute("SELECT status FROM templates"))
            extra["skills"] = Counter(r[0] for r in con.execute("SELECT status FROM skills"))
            con.close()
        for f in cluster.recordings():
            for m in read_recording(f):
                if m.topic.startswith("fb/vlm/") and m.topic.endswith("/request"):
                    text = "\n".join(
                        part["text"] if isinstance(part, dict) else str(part)
                        for msg in m.json()["messages"]
                        for part in (msg["content"] if isinstance(msg["content"], list) else [msg["content"]])
                        if not isinstance(part, dict) or part.get("type") == "text"
                    )
                    extra["prompt_tokens"].append(tokens(text))
    return out, extra


def retrieval_latency(stored: int, distinct: bool = False) -> dict[str, tuple[float, float]]:
    """Context and reuse queries (p50, p95 in ms) against a file memory of `stored` tasks: the session's phrasings
    repeated, or (distinct) each task's instruction made unique by a word of its own."""
    rng = random.Random(1)
    instructions = [w for _, pairs in PHRASINGS.values() for w, _ in pairs]
    with tempfile.TemporaryDirectory() as tmp:
        m = TaskMemory(Path(tmp) / "memory.sqlite3")
        for i in range(stored):
            w = rng.choice(instructions) + (f" spot{i}" if distinct else "")
            m.record(
                TaskResult(
                    task_id=f"t{i}",
                    robot="ur5e-1",
                    instruction=w,
                    outcome="completed" if rng.random() < 0.9 else "failed",
                    program=f'def main():\n    locate("red_block")\n    # {i}\n',
                    first_program='def main():\n    locate("red_block")\n    pick("red_block")\n',
                    objects=["red_block", "green_block", "blue_block"],
                    finished_at=float(i),
                )
            )
        times: dict[str, list[float]] = defaultdict(list)
        for _ in range(200):
            w = rng.choice(instructions)
            t0 = time.perf_counter()
            m.context(w, 5, "ur5e-1")
            times["context"].append((time.perf_counter() - t0) * 1000)
            t0 = time.perf_counter()
            m.reuse(w, ["red_block", "green_block", "blue_block"])
            times["reuse"].append((time.perf_counter() - t0) * 1000)
        fts = m.fts
        m.close()
    out = {k: (statistics.median(v), statistics.quantiles(v, n=20)[-1]) for k, v in times.items()}
    what = "each instruction distinct" if distinct else f"{len(instructions)} phrasings repeated"
    print(f"retrieval at {stored} stored tasks, {what} (full-text index: {'FTS5' if fts else 'none'}):")
    for k, (p50, p95) in out.items():
        print(f"  {k:<8} p50 {p50:.2f} ms  p95 {p95:.2f} ms")
    return out


def main_lines(program: str) -> int:
    """The lines of a program's main (its monitors and handlers, and the definitions it calls, left out)."""
    return sum(1 for line in main_body(program) if line.strip())


def report(trials: list[Trial], records: list[dict[str, Any]], extra: dict[str, Any], memory: str) -> None:
    by_kind: dict[str, list[tuple[Trial, dict[str, Any]]]] = defaultdict(list)
    for t, r in zip(trials, records, strict=True):
        by_kind[t.kind].append((t, r))
    print(f"memory {memory}:")
    print(f"  {'kind':<11}{'n':>4}{'calls':>7}{'0-call':>8}{'reused':>8}{'wrong':>7}{'ok':>7}")
    for kind in ("first", "repeat", "paraphrase", "variant"):
        rows = by_kind.get(kind, [])
        if not rows:
            continue
        calls = [r["vlm_calls"] for _, r in rows]
        reused = [(t, r) for t, r in rows if (r.get("plan_source") or {}).get("kind") == "memory"]
        wrong = sum(1 for t, r in reused if r["plan_source"].get("signature") != t.expected)
        ok = sum(r["status"] == "succeeded" for _, r in rows)
        zero = sum(c == 0 for c in calls)
        print(
            f"  {kind:<11}{len(rows):>4}{statistics.mean(calls):>7.2f}{zero:>5}/{len(rows):<2}"
            f"{len(reused):>6}{wrong:>7}{ok:>4}/{len(rows):<2}"
        )
    calls = [r["vlm_calls"] for r in records]
    ok = sum(r["status"] == "succeeded" for r in records)
    written = [r for r in records if (r.get("plan_source") or {}).get("kind") == "vlm" and r.get("program")]
    calling = [r for r in written if "learned_" in r["program"]]
    if written:
        print(
            f"  programs the cortex wrote: {len(written)}, {len(calling)} calling a learned skill "
            f"({sum(r['status'] == 'succeeded' for r in calling)} succeeded); main's lines per program: median "
            f"{statistics.median(main_lines(r['program']) for r in written):.0f}"
        )
    toks = extra["prompt_tokens"]
    print(
        f"  all: {statistics.mean(calls):.2f} VLM calls per task, success {ok}/{len(records)}, "
        f"templates {dict(extra['templates']) or '{}'}, skills {dict(extra['skills']) or '{}'}, "
        "prompt tokens per request: "
        + (
            f"median {statistics.median(toks):.0f}, max {max(toks)} over {len(toks)} requests"
            if toks
            else "no requests"
        )
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--tasks", type=int, default=50)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--stored", type=int, default=10_000)
    args = ap.parse_args()
    trials = session(args.tasks, args.seed)
    print("session:", dict(Counter(t.kind for t in trials)), "over", len({t.task for t in trials}), "tasks")
    results = {mode: run_session(trials, mode) for mode in ("on", "off")}
    for mode, (records, extra) in results.items():
        report(trials, records, extra, mode)
    retrieval_latency(args.stored)
    retrieval_latency(args.stored, distinct=True)


if __name__ == "__main__":
    main()
