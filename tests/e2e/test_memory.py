"""The hippocampus through the whole cluster: a task done before is done again with no VLM call, also in other words
and after the whole cluster restarted (tests/e2e/test_anomalies.py: with FB_MEMORY=off every task costs its call)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import httpx
import pytest

from services.cluster import Cluster

pytestmark = pytest.mark.e2e


def run(cluster: Cluster, instruction: str, seed: int) -> dict[str, Any]:
    body = {"instruction": instruction, "scene": {"name": "block_picking", "seed": seed}}
    resp = httpx.post(f"{cluster.url}/tasks", json=body, timeout=10)
    assert resp.status_code == 202, resp.text
    return cluster.wait_task(resp.json()["id"], timeout_s=180)


def test_a_repeat_costs_no_vlm_call_also_after_a_restart(tmp_path: Path) -> None:
    cluster = Cluster(tmp_path).start()
    try:
        cluster.wait_healthy()
        first = run(cluster, "pick up the red block", 1)
        assert first["status"] == "succeeded", first["result"]
        assert first["vlm_calls"] == 1 and first["plan_source"]["kind"] == "vlm"
        again = run(cluster, "grab the red cube", 2)  # another phrasing, another seed
        assert again["status"] == "succeeded", again["result"]
        assert again["vlm_calls"] == 0
        source = again["plan_source"]
        assert source["kind"] == "memory" and source["source_task"] == first["id"]
        assert source["signature"] == "pick(object=red_block)"
        other = run(cluster, "pick up the green block", 1)  # the same template, another object in its slot
        assert other["status"] == "succeeded" and other["vlm_calls"] == 0, other["result"]
        assert "locate(object='green_block')" in other["program"] and "red_block" not in other["program"]
    finally:
        cluster.stop()
    cluster = Cluster(tmp_path).start()  # the same data directory: the memory's SQLite file
    try:
        cluster.wait_healthy()
        after = run(cluster, "pick up the red block", 3)
        assert after["status"] == "succeeded" and after["vlm_calls"] == 0, after["result"]
        assert after["plan_source"]["kind"] == "memory"
    finally:
        cluster.stop()
