"""bench.perturb's plan and table, without a cluster: held-out seeds only, every axis at its levels and all of
them at once, and a table that counts each cell's trials with its interval."""

from __future__ import annotations

from bench import perturb
from shared.messages import Perturb


def test_the_plan_runs_held_out_seeds_every_axis_and_all_at_once_for_both_systems() -> None:
    trials = perturb.plan(["block_picking"], seeds=2, quick=False)
    assert {t.seed for t in trials} == {1000, 1001}
    assert {t.system for t in trials} == set(perturb.SYSTEMS)
    for axis, levels in perturb.AXES.items():
        assert {t.kind for t in trials if t.condition == axis} == {str(n) for n in range(1, len(levels) + 1)}
    [everything] = {str(t.perturb) for t in trials if t.condition == perturb.ALL}
    assert all(axis in everything for axis in perturb.AXES)
    for t in trials:  # each perturbation is one the task API takes
        Perturb.model_validate(t.perturb or {})
        assert t.body()["scene"].get("perturb") == t.perturb
    quick = perturb.plan(["block_picking"], seeds=1, quick=True)
    assert {t.kind for t in quick if t.condition == "lighting"} == {"1", str(len(perturb.AXES["lighting"]))}


def test_the_table_counts_each_cell_with_its_wilson_interval() -> None:
    rows = [
        {"condition": "as modelled", "kind": "0", "system": "FrankenBot", "success": True},
        {"condition": "as modelled", "kind": "0", "system": "open loop", "success": False},
        {"condition": "lighting", "kind": "3", "system": "FrankenBot", "success": False},
        {"condition": "lighting", "kind": "3", "system": "FrankenBot", "success": True},
        {"condition": "lighting", "kind": "3", "system": "open loop", "success": False},
    ]
    text = perturb.table(rows)
    assert "| as modelled | - | 1/1 (21-100 %) | 0/1 (0-79 %) |" in text
    assert "| lighting | 0.3 | 1/2 (9-91 %) | 0/1 (0-79 %) |" in text


def test_the_plan_runs_the_axes_asked_for_alone() -> None:
    trials = perturb.plan(["block_picking"], seeds=1, quick=True, axes=["distractors", "size_scale"])
    assert {t.condition for t in trials} == {"as modelled", "distractors", "size_scale"}
