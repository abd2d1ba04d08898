"""The three anomaly tiers through the running cluster, each judged from the task record and the simulator.

Whether the task succeeded is the referee's verdict; which tier handled an injection is the gateway's pairing of
the simulator's label with the brain's detection about the same object (the brain is told nothing).

Tier 1: a block displaced before its grasp, or noisy camera frames, are caught by the program's monitors
(1 VLM call).
Tier 2: a block that slips out after the lift is picked up again by the anomaly expert (1 VLM call).
Tier 3: a structure changed under the plan is replanned by the cortex (2 VLM calls).
"""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any

import httpx
import pytest

from services.cluster import Cluster

pytestmark = [pytest.mark.e2e, pytest.mark.timeout(600)]  # the first test waits for seven tasks

STACK = "stack the red block on the blue block"
CASES = {
    "object_displacement": (STACK, "block_stacking", {"type": "object_displacement", "on": "motion_started"}),
    "gripper_slip": ("pick up the red block", "block_picking", {"type": "gripper_slip", "on": "lifted"}),
    "topology_change": (STACK, "block_stacking", {"type": "topology_change", "on": "motion_started"}),
    "sensor_noise": (STACK, "block_stacking", {"type": "sensor_noise", "on": "motion_started"}),
    "green": ("pick up the green block", "block_picking", None),  # no anomaly: judged about the green block
    "red_again": ("pick up the red block", "block_picking", None),  # gripper_slip's task again, memory off
    "clean_stack": (STACK, "block_stacking", None),
}
SEEDS = {"red_again": 2, "clean_stack": 3}  # the others: seed 1


@pytest.fixture(scope="module")
def records(tmp_path_factory: pytest.TempPathFactory) -> Iterator[dict[str, dict[str, Any]]]:
    # Memory off: each case plans afresh, so its VLM calls count what its anomaly cost (tests/e2e/test_memory.py
    # covers reuse).
    cluster = Cluster(tmp_path_factory.mktemp("anomalies"), env={"FB_MEMORY": "off"}).start()
    out: dict[str, dict[str, Any]] = {}
    try:
        cluster.wait_healthy()
        for name, (instruction, scene, inject) in CASES.items():
            body = {
                "instruction": instruction,
                "scene": {"name": scene, "seed": SEEDS.get(name, 1)},
                "inject": [inject] if inject else [],
            }
            accepted = httpx.post(f"{cluster.url}/tasks", json=body, timeout=10)
            assert accepted.status_code == 202, accepted.text
            out[name] = cluster.wait_task(accepted.json()["id"], timeout_s=150)
        yield out
    finally:
        cluster.stop()


def _handled(record: dict[str, Any], anomaly: str) -> dict[str, Any]:
    """The injection of that type, paired with the detection about it."""
    entry = _injected(record, anomaly)
    assert entry["status"] == "detected", (entry, record["anomalies"])
    return entry


def _injected(record: dict[str, Any], anomaly: str) -> dict[str, Any]:
    [label] = [i for i in record["injected"] if i["type"] == anomaly]
    return label


def _detection(record: dict[str, Any], handled: dict[str, Any]) -> dict[str, Any]:
    """The brain's own record of the detection an injection was paired with."""
    [found] = [
        d
        for d in record["anomalies"]
        if (d["detector"], d.get("name"), d["tier"]) == (handled["detector"], handled["name"], handled["tier"])
    ][:1]
    return found


def _succeeded(records: dict[str, dict[str, Any]], case: str, vlm_calls: int) -> tuple[dict[str, Any], dict[str, Any]]:
    """The case's task record, succeeded after `vlm_calls` VLM calls, and the anomaly record of its injection."""
    rec = records[case]
    assert rec["status"] == "succeeded", rec["reason"]
    assert rec["vlm_calls"] == vlm_calls
    return rec, _handled(rec, case)


def test_a_displaced_block_is_handled_by_its_monitor(records: dict[str, dict[str, Any]]) -> None:
    rec, handled = _succeeded(records, "object_displacement", vlm_calls=1)
    assert handled["class"] == "predictable" and handled["injected_sim_s"] > 0
    assert (handled["tier"], handled["resolved"], handled["detector"]) == (1, True, "monitor")
    assert handled["latency_sim_s"] >= 0 and handled["penalty_sim_s"] >= 0
    assert set(_detection(rec, handled)["objects"]) & set(handled["objects"])  # about the block that was moved
    assert "red_block" in rec["verdict"]["reason"]


def test_a_slipped_block_is_picked_up_again_by_the_expert(records: dict[str, dict[str, Any]]) -> None:
    rec, handled = _succeeded(records, "gripper_slip", vlm_calls=1)
    assert handled["class"] == "recoverable"
    assert (handled["tier"], handled["resolved"], handled["detector"]) == (2, True, "postcondition")
    assert "no longer held" in _detection(rec, handled)["reason"]  # the fingers closed on nothing: what tier 2 saw
    assert rec["verdict"]["details"]["held"] is True


def test_a_changed_structure_is_replanned_by_the_cortex(records: dict[str, dict[str, Any]]) -> None:
    rec, handled = _succeeded(records, "topology_change", vlm_calls=2)
    assert handled["class"] == "complex"
    assert (handled["tier"], handled["resolved"]) == (3, True)
    programs = [e for e in rec["events"] if e["kind"] == "program"]
    assert [p["data"]["attempt"] for p in programs] == [1, 2]
    assert 'grasp("blue_block")' in programs[1]["data"]["text"]  # the replan takes the block off first


def test_noisy_frames_are_waited_out_by_the_noise_monitor(records: dict[str, dict[str, Any]]) -> None:
    _, handled = _succeeded(records, "sensor_noise", vlm_calls=1)
    assert (handled["tier"], handled["resolved"], handled["detector"]) == (1, True, "monitor")
    assert handled["name"] == "sensor_noisy"
    # The handler waits for clean frames: the penalty is about the rest of the noise window.
    assert handled["penalty_sim_s"] >= 0.5 * (handled["details"]["until"] - handled["injected_sim_s"])


def test_the_block_an_instruction_names_is_the_one_judged(records: dict[str, dict[str, Any]]) -> None:
    rec = records["green"]
    assert rec["status"] == "succeeded", rec["reason"]
    assert "green_block" in rec["verdict"]["reason"]


def test_every_anomaly_record_names_its_tier(records: dict[str, dict[str, Any]]) -> None:
    for rec in records.values():
        for a in rec["anomalies"]:
            assert a["tier"] in (1, 2, 3) and isinstance(a["resolved"], bool) and a["detector"]
        for i in rec["injected"]:
            assert i["status"] in ("detected", "undetected", "not_applied")


def test_a_clean_task_has_no_anomalies(records: dict[str, dict[str, Any]]) -> None:
    """The monitors of the stacking program do not fire on a run without injections."""
    rec = records["clean_stack"]
    assert rec["status"] == "succeeded", rec["reason"]
    assert (rec["vlm_calls"], rec["anomalies"], rec["injected"]) == (1, [], [])


def test_with_memory_off_every_task_costs_its_call(records: dict[str, dict[str, Any]]) -> None:
    """FB_MEMORY=off: a task done before (gripper_slip's, clean_stack's) is planned again (test_memory: reuse)."""
    for case in ("gripper_slip", "red_again", "object_displacement", "clean_stack"):
        rec = records[case]
        assert rec["vlm_calls"] >= 1 and rec["plan_source"]["kind"] == "vlm", (case, rec["plan_source"])
    assert records["red_again"]["status"] == "succeeded" and records["red_again"]["vlm_calls"] == 1
