"""Success under perturbations (SceneSpec.perturb): `python -m bench.perturb [--quick] [--seeds N] [--tasks a,b]`.

Each axis at its levels, one at a time, and all axes at their middle level at once, for FrankenBot (the full brain)
and open loop (its first program without monitors or tiers), each trial a task sent to the gateway of a cluster as
`make up` starts it (fast mode, lock-step, the modelled model latency), judged by the simulator's referee from its
state. The seeds are the benchmark's, from HELD_OUT up (tests and tuning use seeds below it): nothing the brain was
written against. Success with its 95 % Wilson interval, as a table (perturb.md) and a plot of success against level,
one line per system (perturb.png), in bench/results/perturb-<UTC date-time>/ with the rows (trials.jsonl) and what
was run (run.json: commit, seeds, levels, date).

--quick: two levels per axis (the mildest and the hardest), two tasks, one seed: what `make bench` runs.
"""

from __future__ import annotations

import argparse
import datetime
import json
import platform
import sys
from pathlib import Path
from typing import Any

from bench.tables import CAMERA_OFF, Runner, Trial, git_commit, programs_by, run_all
from bench.task_suite import EXAMPLES, HELD_OUT, wilson

SYSTEMS: dict[str, dict[str, Any]] = {"FrankenBot": {}, "open loop": {"handling": "open_loop"}}
# Each axis's levels, mildest first; the middle one is used in the "all at once" row. As modelled is level 0 of
# every axis: the clean row.
AXES: dict[str, list[Any]] = {
    "lighting": [0.6, 0.4, 0.3],
    "light_azimuth_deg": [45.0, 90.0, 180.0],
    "colour_jitter": [0.03, 0.06, 0.1],
    "table_rgb": [(0.66, 0.58, 0.5), (0.55, 0.55, 0.55), (0.35, 0.3, 0.28)],
    "camera_error_cm": [0.5, 1.0, 2.0],
    "camera_error_deg": [0.5, 1.0, 2.0],
    "friction_scale": [0.8, 0.6, 0.4],
    "mass_scale": [1.5, 2.5, 4.0],
    "distractors": [1, 2, 4],
    "size_scale": [0.9, 1.2, 0.8],
}
TASKS = ["block_picking", "block_stacking", "drawer_closing", "button_pressing"]
QUICK_TASKS = ["block_picking", "block_stacking"]
ALL = "all at once"
# The two lines often coincide: open loop is drawn dashed, over FrankenBot's, so both show.
STYLES: dict[str, dict[str, object]] = {
    "FrankenBot": {"marker": "o", "linewidth": 3.0, "markersize": 8},
    "open loop": {"marker": "s", "linestyle": "--", "linewidth": 1.5, "markersize": 5},
}


def middle() -> dict[str, Any]:
    return {axis: levels[len(levels) // 2] for axis, levels in AXES.items()}


def plan(tasks: list[str], seeds: int, quick: bool, axes: list[str] | None = None) -> list[Trial]:
    """Every trial: the condition is the axis, the kind its level's number (1: mildest; 0: as modelled). With
    `axes`, those alone, and no "all at once" row."""
    conditions: list[tuple[str, int, dict[str, Any] | None]] = [("as modelled", 0, None)]
    for axis, levels in AXES.items():
        if axes and axis not in axes:
            continue
        chosen = [1, len(levels)] if quick else list(range(1, len(levels) + 1))
        conditions += [(axis, n, {axis: levels[n - 1]}) for n in chosen]
    if not axes:
        conditions.append((ALL, 2, middle()))
    trials = []
    for axis, n, perturb in conditions:
        for task in tasks:
            for seed in range(HELD_OUT, HELD_OUT + seeds):
                for system, brain in SYSTEMS.items():
                    t = Trial("P", system, task, seed, EXAMPLES[task], axis, brain={**brain, "memory": False})
                    t.perturb, t.kind = perturb, str(n)
                    trials.append(t)
    return trials


def level(axis: str, n: int) -> str:
    if axis == "as modelled":
        return "-"
    if axis == ALL:
        return "middle of each"
    value = AXES[axis][n - 1]
    return " ".join(f"{v:g}" for v in value) if isinstance(value, tuple | list) else f"{value:g}"


def success(rows: list[dict[str, Any]], axis: str, n: int, system: str) -> list[bool]:
    return [bool(r["success"]) for r in rows if (r["condition"], int(r["kind"]), r["system"]) == (axis, n, system)]


def table(rows: list[dict[str, Any]]) -> str:
    order = list(dict.fromkeys((r["condition"], int(r["kind"])) for r in rows))
    lines = [
        "| perturbation | level | " + " | ".join(f"{s} success (95 % CI)" for s in SYSTEMS) + " |",
        "|---|---|" + "---|" * len(SYSTEMS),
    ]
    for axis, n in order:
        out = []
        for system in SYSTEMS:
            ok = success(rows, axis, n, system)
            lo, hi = wilson(sum(ok), len(ok))
            out.append(f"{sum(ok)}/{len(ok)} ({100 * lo:.0f}-{100 * hi:.0f} %)")
        lines.append(f"| {axis} | {level(axis, n)} | " + " | ".join(out) + " |")
    return "\n".join(lines) + "\n"


def plot(rows: list[dict[str, Any]], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    shown = [axis for axis in AXES if any(r["condition"] == axis for r in rows)]
    fig, grid = plt.subplots(2, max(1, (len(shown) + 1) // 2), figsize=(16, 6.5), sharey=True, squeeze=False)
    for ax, axis in zip(grid.flat, shown, strict=False):
        levels = sorted({int(r["kind"]) for r in rows if r["condition"] == axis})
        for system in SYSTEMS:
            xs, ys = [], []
            for n in [0, *levels]:
                ok = success(rows, "as modelled" if n == 0 else axis, n, system)
                if ok:
                    xs.append(n)
                    ys.append(100 * sum(ok) / len(ok))
            style = STYLES.get(system, {})
            ax.plot(xs, ys, label=system, **style)  # type: ignore[arg-type]
        ax.set_xticks([0, *levels], ["as modelled", *(level(axis, n) for n in levels)], fontsize=7)
        ax.set_title(axis, fontsize=9)
        ax.set_ylim(-5, 105)
    grid.flat[0].set_ylabel("success %")
    grid.flat[0].legend(fontsize=8)
    fig.suptitle("Success under perturbations, held-out seeds (programs by the embedded rule planner)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--seeds", type=int, default=None, help="seeds from 1000 up (default: 1 quick, 3 full)")
    ap.add_argument("--tasks", default="", help="comma-separated scenes (default: four; two with --quick)")
    ap.add_argument("--out", type=Path, default=None)
    ap.add_argument("--axes", default="", help=f"comma-separated axes alone (of: {', '.join(AXES)}); default: all")
    args = ap.parse_args(argv)
    axes = [a for a in args.axes.split(",") if a]
    if unknown := sorted(set(axes) - set(AXES)):
        ap.error(f"unknown axes: {', '.join(unknown)} (axes: {', '.join(AXES)})")
    tasks = [t for t in args.tasks.split(",") if t] or (QUICK_TASKS if args.quick else TASKS)
    seeds = args.seeds or (1 if args.quick else 3)
    stamp = datetime.datetime.now(datetime.UTC).strftime("%Y%m%d-%H%M%S")
    out = args.out or Path("bench/results") / f"perturb-{stamp}"
    out.mkdir(parents=True, exist_ok=True)
    trials = plan(tasks, seeds, args.quick, axes)
    runner = Runner(out, None, robots=2)

    def progress(i: int, n: int, trial: Trial, r: dict[str, Any]) -> None:
        print(
            f"[{i}/{n}] {trial.system:10s} {trial.task:16s} {trial.seed} {trial.condition} {trial.kind}: "
            f"{r['status']}" + (f" ({r['reason'][:90]})" if not r["success"] else ""),
            flush=True,
        )

    try:
        rows = run_all(trials, runner, progress)
    finally:
        runner.close()
    with (out / "trials.jsonl").open("w") as f:
        for r in rows:
            f.write(json.dumps(r) + "\n")
    head = (
        f"Programs by {programs_by()}; commit {git_commit()}; seeds {HELD_OUT}-{HELD_OUT + seeds - 1} "
        f"(held out); tasks {', '.join(tasks)}; n per cell {len(tasks) * seeds}; the robot's clock (lock-step, "
        f"modelled model latency); {datetime.date.today().isoformat()}.\n\n"
    )
    text = head + table(rows)
    (out / "perturb.md").write_text(text)
    plot(rows, out / "perturb.png")
    run = {
        "commit": git_commit(),
        "seeds": [HELD_OUT, HELD_OUT + seeds - 1],
        "tasks": tasks,
        "quick": args.quick,
        "axes": {a: v for a, v in AXES.items() if not axes or a in axes},
        "machine": platform.platform(),
        "python": sys.version.split()[0],
        "camera": CAMERA_OFF,
    }
    (out / "run.json").write_text(json.dumps(run, indent=1, default=list))
    print("\n" + text + f"\n{out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
