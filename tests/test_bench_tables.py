"""bench.tables without a cluster: what each trial is, how a failure is classified, what the tables say of rows
(the rows as bench.tables writes them from the gateway's records), and that the plots are drawn."""

from __future__ import annotations

import json
import threading
from dataclasses import asdict
from pathlib import Path
from typing import Any

from bench import tables


def rec(status: str = "succeeded", reason: str = "", program: str = "def main(): ...", **extra: Any) -> dict[str, Any]:
    return {"status": status, "reason": reason, "program": program, "injected": [], **extra}


def test_failures_fall_in_one_class_each() -> None:
    assert tables.classify(rec()) is None
    assert tables.classify(rec("failed", "the task took longer than 300 s")) == "time limit"
    assert tables.classify(rec("failed", "the offline planner does not understand", program="")) == "planning refused"
    assert tables.classify(rec("failed", "the program was rejected: line 2", program="")) == "program rejected"
    undetected = rec("failed", "red_block is not resting", injected=[{"status": "undetected"}])
    assert tables.classify(undetected) == "anomaly undetected"
    unresolved = rec("failed", "no replans left", injected=[{"status": "detected", "tier": 3}])
    assert tables.classify(unresolved) == "anomaly unresolved"
    assert tables.classify(rec("failed", "locate failed: red_block is not visible")) == "perception"
    assert tables.classify(rec("failed", "push stopped short")) == "skill execution"
    nothing_done = rec("failed", "push stopped short", injected=[{"status": "not_applied"}])
    assert tables.classify(nothing_done) == "skill execution"


def test_the_trials_of_a_quick_run() -> None:
    trials = tables.plan_trials({"1", "2", "3"}, seeds=1, expert=False)
    t1 = [t for t in trials if t.table == "1"]
    assert len(t1) == 10 * 2 * 3 and all(t.brain["memory"] is False for t in t1)
    disturbed = {(t.task, t.seed): t.inject for t in t1 if t.condition == "disturbed"}
    assert {t.seed for t in t1} == {tables.HELD_OUT}  # the benchmark's seeds: from 1000 up
    same = [t.inject for t in t1 if t.condition == "disturbed" and (t.task, t.seed) == ("block_picking", 1000)]
    assert len(same) == 3 and same.count(same[0]) == 3  # every system gets the same disturbance
    for (task, _), inject in disturbed.items():
        assert inject is None or (inject["type"], inject["on"]) in tables.FITS[task]
    t2 = [t for t in trials if t.table == "2"]
    assert {t.system for t in t2} == {"clean", "rollback", "replan", "mah"}  # no model: no local-LLM trials
    assert len([t for t in t2 if t.system == "clean"]) == 2  # one per task and seed, shared by the types
    t3 = [t for t in trials if t.table == "3"]
    # The rule planner does not read the prompt's memory context: that configuration is not run with it.
    configs = [n for n in tables.T3_CONFIGS if n != "no_context"]
    runs = {f"t3s-{n}-{i}" for n in configs for i in (1, 2)}
    assert {t.cluster for t in t3} == {f"t3-{n}" for n in configs} | runs  # each run on fresh memory
    stacks = [t for t in t3 if t.kind.startswith(tables.STACKING)]
    assert len(stacks) == len(configs) * 2 * 3  # a quick run: two runs of three
    full = [t for t in tables.plan_trials({"3"}, seeds=10, expert=False) if t.kind.startswith(tables.STACKING)]
    assert len(full) == len(configs) * tables.T3_RUNS * tables.T3_STACKS
    assert all(t.task == "block_stacking" and t.inject and t.seed >= tables.HELD_OUT for t in stacks)
    assert all(t.seed >= tables.HELD_OUT for t in t3)  # the mixed session's too
    assert any(t.inject for t in t3 if not t.kind.startswith(tables.STACKING))  # the mixed session: anomalies on
    with_model = tables.plan_trials({"2"}, seeds=1, expert=True)
    assert {t.cluster for t in with_model if t.system == "expert"} == {"expert"}


def row(table: str, system: str, task: str, seed: int, **extra: Any) -> dict[str, Any]:
    base = {
        "table": table,
        "system": system,
        "task": task,
        "seed": seed,
        "condition": "clean",
        "inject": None,
        "kind": "first",
        "task_id": f"{table}-{system}-{task}-{seed}-{extra.get('condition', '')}",
        "status": "succeeded",
        "success": True,
        "reason": "",
        "error": None,
        "injected": None,
        "wall_s": 5.0,
        "sim_s": 3.0,
        "robot_s": 3.5,
        "generation_s": 0.1,
        "planning_s": 0.2,
        "execution_s": 4.0,
        "vlm_calls": 1,
        "lines_of_code": 20,
        "plan_source": "vlm",
        "prompt_tokens": 2000,
        "completion_tokens": 100,
        "modelled_vlm_s": tables.modelled_latency_s(1, 2000, 100),
    }
    return {**base, **extra}


def test_the_tables_from_rows(tmp_path: Path) -> None:
    slip = {"type": "gripper_slip", "on": "lifted"}
    rows = [
        row("1", "full", "block_picking", 0),
        row("1", "open_loop", "block_picking", 0, success=False, status="failed", error="anomaly unresolved"),
        row("2", "clean", "block_picking", 0),
        row(
            "2",
            "mah",
            "block_picking",
            0,
            inject=slip,
            injected={"status": "detected", "latency_sim_s": 0.22},
            wall_s=8.0,
            sim_s=5.0,
            robot_s=6.0,
        ),
        row("2", "rollback", "block_picking", 0, inject=slip, injected={"status": "undetected"}, success=False),
        row("3", "full", "block_picking", 0),
        row("3", "no_tree", "block_picking", 0, lines_of_code=6),
    ]
    one = tables.table1(rows)
    assert "| block_picking | FrankenBot (full) | 1/1 (100 %) |" in one and "9/10, 7.2 s" in one
    # The robot's time: 3 s of skills and 0.2 of planning (not the 5 s the simulation took on the wall clock); with
    # the modelled VLM latency in place of the 0.1 s generation.
    modelled = 3.2 - 0.1 + tables.modelled_latency_s(1, 2000, 100)
    assert f"| [0.21, 1.00] | 3.2 | {modelled:.1f} |" in one
    assert "| block_picking | open loop | 0/1 (0 %) |" in one
    two = tables.table2(rows, "Not run: no local model was reachable.")
    # Δt on the robot's clock (6.0 against the clean run's 3.5) and the wall's, median [IQR] over the successes
    assert (
        "| recoverable | gripper_slip | block_picking | MAH | 1/1 (100 %) | [0.21, 1.00] | 1/1 | 0.22, 0.22 "
        "| 2.5 [2.5, 2.5] | 3.0 [3.0, 3.0] |" in two
    )
    assert "| recoverable | gripper_slip | block_picking | local LLM | not run |" in two
    # No success: no Δt (a failure's time says nothing of what handling it costs)
    assert (
        "| recoverable | gripper_slip | block_picking | naive rollback | 0/1 (0 %) | [0.00, 0.79] | 0/1 | - "
        "| N/A | N/A |" in two
    )
    # Disturbed rows count only the trials with an anomaly injected
    disturbed = [
        row("1", "full", "block_picking", 1, condition="disturbed", inject=slip, success=False),
        row("1", "full", "block_picking", 2, condition="disturbed"),  # nothing drawn for this seed
    ]
    assert (
        "| block_picking | FrankenBot (full) | 0/1 (0 %) |" in tables.table1(rows + disturbed).split("## disturbed")[1]
    )
    head = tables.headline(rows, "1", {"commit": "abc", "utc": "20261224T101500Z"})
    assert "commit abc; seeds 0-0; k/n in each cell" in head and "rule planner" in head and head.endswith("2026-12-24.")
    stack_rows = [
        row("3", "full", "block_stacking", 1000 + i, kind=f"{tables.STACKING} {run}", success=ok, vlm_calls=calls)
        for run, results in ((1, [(True, 1), (True, 2)]), (2, [(False, 3), (True, 1)]))
        for i, (ok, calls) in enumerate(results)
    ]
    stacking = tables.table3(rows + stack_rows).split("over runs")[1]
    # success per run 100 % and 50 %: 75 ± 35; calls per task 1.5 and 2.0: 1.8 ± 0.4
    assert "| FrankenBot (full) | 2 | 75 ± 35 % | 1.8 ± 0.4 |" in stacking, stacking
    assert "| w/o memory context | cannot differ with the rule planner" in tables.table3(rows)
    three = tables.table3(rows)
    assert "| w/o tree | 1/1 (100 %) |" in three and "| 6.0 |" in three
    no_tree = next(line for line in three.splitlines() if line.startswith("| w/o tree"))
    assert no_tree.split(" | ")[7] == "3.0"  # execution: the skills' simulated seconds (not the 4.0 s on the wall)
    text, counts = tables.errors(rows)
    assert counts["anomaly unresolved"] == 1 and "| anomaly unresolved | 1 | 100% |" in text
    written = tables.write(tmp_path, rows, {"seeds": 1}, "Not run.")
    names = {p.name for p in written}
    assert {"table1.md", "table2.md", "table3.md", "errors.md", "table1_success.png", "table2_success.png"} <= names
    assert all(p.stat().st_size > 0 for p in written)
    assert (tmp_path / "trials.jsonl").read_text().count("\n") == len(rows)


def test_table_2s_latency_is_p50_and_p95_over_the_paired_detections_only() -> None:
    lat = [0.1, 0.2, 0.3, 0.4, 5.0]
    rows: list[dict[str, Any]] = [{"injected": {"status": "detected", "latency_sim_s": x}} for x in lat]
    rows += [{"injected": {"status": "undetected", "unpaired": [{"latency_sim_s": 30.0}]}}, {"injected": None}]
    # p95 of five: 95 % of the way from the lowest to the highest rank, between 0.4 and 5.0
    assert tables.latency_cell(rows) == f"0.30, {0.4 + 0.8 * 4.6:.2f}"
    assert tables.percentile([2.0], 95) == 2.0 and tables.percentile([None, float("nan")], 50) is None
    assert tables.latency_cell(rows[5:]) == "-"


class FakeCluster:
    def __init__(self, name: str) -> None:
        self.record_dir = Path("/nonexistent") / name  # no recordings: no tokens to add


class FakeRunner(tables.Runner):
    """Runner's scheduling with clusters that are only names: records which clusters were up at each trial."""

    def __init__(self, out: Path) -> None:
        super().__init__(out, None, robots=2)
        self.up_at: dict[str, set[str]] = {}
        self.stopped: list[str] = []
        self.ran: list[tables.Trial] = []

    def cluster(self, name: str, beside: Any = ()) -> Any:
        if name not in self.clusters:
            for other in [c for c in self.clusters if c not in set(beside)]:
                self.stop(other)
            self.clusters[name] = FakeCluster(name)  # type: ignore[assignment]
        return self.clusters[name]

    def stop(self, name: str) -> tuple[str, str]:
        self.clusters.pop(name)
        self.stopped.append(name)
        return "/old", "/new"

    def run(self, trial: tables.Trial, robot: str) -> dict[str, Any]:
        assert trial.cluster in self.clusters, f"{trial.cluster} is not up"
        self.up_at[f"{trial.cluster}/{trial.seed}"] = set(self.clusters)
        self.ran.append(trial)
        task_id = f"{trial.cluster}-{trial.seed}-{len(self.ran)}"
        return {**asdict(trial), "robot": robot, "task_id": task_id, "vlm_calls": 1}


def test_table_3s_one_robot_sessions_run_two_at_a_time_each_in_its_order(tmp_path: Path) -> None:
    runner = FakeRunner(tmp_path)
    names = ["main", "t3-full", "t3-no_memory", "t3-no_tree", "expert"]
    assert tables.waves(names, runner) == [["main"], ["t3-full", "t3-no_memory"], ["t3-no_tree"], ["expert"]]
    trials = [tables.Trial("1", "full", "block_picking", s, "pick up the red block", cluster="main") for s in range(3)]
    for name in names[1:4]:
        trials += [tables.Trial("3", "full", "block_picking", s, "x", cluster=name) for s in range(4)]
    rows = tables.run_all(trials, runner, lambda k, n, t, r: None)
    assert len(rows) == len(trials) == len(runner.ran)
    for name in names[1:4]:  # a session keeps its order, on its one robot
        mine = [r for r in rows if r["cluster"] == name]
        assert [r["seed"] for r in mine] == [0, 1, 2, 3] and {r["robot"] for r in mine} == {"ur5e-1"}
    assert {r["robot"] for r in rows if r["cluster"] == "main"} <= {"ur5e-1", "ur5e-2"}
    assert runner.up_at["t3-full/0"] == runner.up_at["t3-no_memory/3"] == {"t3-full", "t3-no_memory"}
    assert runner.up_at["t3-no_tree/0"] == {"t3-no_tree"}
    assert all("main" not in up for key, up in runner.up_at.items() if key.startswith("t3-"))
    assert runner.clusters == {} and sorted(runner.stopped) == sorted(names[:4])


def test_trials_alike_run_once_and_share_their_row(tmp_path: Path) -> None:
    runner = FakeRunner(tmp_path)
    trials = tables.plan_trials({"1", "2"}, seeds=1, expert=False, tasks=["block_picking"], types=["gripper_slip"])
    clean = next(t for t in trials if t.table == "2" and t.system == "clean")
    assert tables.same_run(clean) == tables.same_run(
        next(t for t in trials if (t.table, t.system, t.condition) == ("1", "full", "clean"))
    )
    instruction = "pick up the red block"
    seed = tables.HELD_OUT
    nothing = tables.Trial("1", "full", "block_picking", seed, instruction, "disturbed", brain={"memory": False})
    trials.append(nothing)  # a disturbed draw that injects nothing: its seed's clean trial
    rows = tables.run_all(trials, runner, lambda k, n, t, r: None)
    assert len(runner.ran) == len(trials) - 2 and len(rows) == len(trials)
    by = {(r["table"], r["system"], r["condition"], r["task"]): r for r in rows}
    t2_clean = by[("2", "clean", "clean", "block_picking")]
    t1_clean = by[("1", "full", "clean", "block_picking")]
    assert t2_clean["task_id"] == t1_clean["task_id"] and t2_clean["same_run_as"] == "T1 full clean"
    assert "same_run_as" not in t1_clean


def test_the_clusters_of_a_wave_start_side_by_side(tmp_path: Path) -> None:
    """Table 3's two sessions of a wave: their clusters start at once (each waits here until the other starts too,
    which a start after the other's never sees), and a cluster of the wave before is stopped first."""
    both = threading.Barrier(2, timeout=30)

    class Starting(FakeRunner):
        def cluster(self, name: str, beside: Any = ()) -> Any:
            if name.startswith("t3-"):
                both.wait()
            return super().cluster(name, beside)

    runner = Starting(tmp_path)
    runner.open(["main"])
    runner.open(["t3-full", "t3-no_memory"])
    assert set(runner.clusters) == {"t3-full", "t3-no_memory"} and runner.stopped == ["main"]


def test_a_run_rendered_again_keeps_its_settings_and_says_so(tmp_path: Path) -> None:
    rows = [row("1", "full", "block_picking", 0), row("2", "clean", "block_picking", 0)]
    tables.write(tmp_path, rows, {"commit": "abc", "elapsed_s": 12.5, "expert_url": None}, "Not run.")
    assert tables.main(["--render", str(tmp_path / "trials.jsonl")]) == 0
    settings = json.loads((tmp_path / "run.json").read_text())
    assert settings["commit"] == "abc" and settings["elapsed_s"] == 12.5
    assert settings["rendered_from"] == "trials.jsonl" and settings["rendered_by"]
    assert "no local model was reachable" in (tmp_path / "table2.md").read_text()


def test_the_magnitudes_are_drawn_inside_each_types_registered_range_the_same_for_every_strategy() -> None:
    from sim.anomalies import ANOMALIES

    for kind, ranges in tables.MAGNITUDES.items():
        spec = {p.name: p for p in ANOMALIES[kind].params}
        for name, (lo, hi) in ranges.items():
            p = spec[name]
            assert p.minimum is not None and p.maximum is not None and p.minimum <= lo < hi <= p.maximum, (kind, name)
            assert lo <= p.default <= hi, (kind, name)  # around what the monitors were written against
    trials = [t for t in tables.plan_trials({"2"}, seeds=2, expert=False) if t.system != "clean"]
    by_seed: dict[tuple[str, int], list[dict[str, Any]]] = {}
    for t in trials:
        assert t.inject is not None
        by_seed.setdefault((t.inject["type"], t.seed), []).append(t.inject)
    for (kind, _), injects in by_seed.items():
        assert all(i == injects[0] for i in injects)  # every strategy of a seed meets the same anomaly
        for name, (lo, hi) in tables.MAGNITUDES.get(kind, {}).items():
            assert lo <= injects[0]["params"][name] <= hi
    noise = [v[0]["params"]["duration"] for (k, _), v in by_seed.items() if k == "sensor_noise"]
    assert len(set(noise)) == 2  # each seed its own draw
    assert tables.drawn("sensor_noise", "motion_started", "x") == tables.drawn("sensor_noise", "motion_started", "x")


def test_the_tables_say_what_wrote_the_programs() -> None:
    assert tables.programs_by({}) == tables.PROGRAMS_BY
    model = tables.programs_by({"FB_VLM_BASE_URL": "http://127.0.0.1:8081/v1", "FB_VLM_MODEL": "gemma"})
    assert model == "the model gemma at http://127.0.0.1:8081/v1 (OpenAI-compatible)"
    rows = [row("1", "full", "block_picking", 1000)]
    assert tables.headline(rows, "1", {"programs_by": model}).startswith(f"Programs by {model};")


def test_some_disturbed_trials_carry_a_second_anomaly_of_another_type() -> None:
    t1 = [t for t in tables.plan_trials({"1"}, seeds=10, expert=False) if t.inject]
    two = [t for t in t1 if t.also]
    assert 0 < len(two) < len(t1)
    for t in two:
        assert t.also is not None and t.inject is not None and t.also["type"] != t.inject["type"]
        assert (t.also["type"], t.also["on"]) in tables.FITS[t.task]
        assert [i["type"] for i in t.body()["inject"]] == [t.inject["type"], t.also["type"]]
    # Both count in the cell: two injections, the second undetected
    both = row(
        "1",
        "full",
        "block_picking",
        1000,
        condition="disturbed",
        inject={"type": "sensor_noise", "on": "motion_started"},
        also={"type": "gripper_slip", "on": "lifted"},
        injected={"status": "detected"},
        injected_also={"status": "undetected"},
    )
    assert "| 2: 2 / 1 |" in tables.table1([both])
