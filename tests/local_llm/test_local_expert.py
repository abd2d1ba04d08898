"""A gripper slip through the whole cluster with a real local model (llama.cpp's server) as the anomaly expert.

Not in `make test`: it needs `make local-llm` (a build of several minutes) and runs with `make test-local-llm`.
The local model runs as `make up` runs it with FB_LOCAL_LLM=expert: the supervisord program local-llm, the
expert pointed at it. Whatever the small model answers, the expert's decision must be one the executor can act
on: the model's, when it checks out, else the rules', and the anomaly's record says which decided.
"""

from __future__ import annotations

from pathlib import Path

import httpx
import pytest

from deploy.local_llm import ALIAS, built
from services.cluster import Cluster

pytestmark = [pytest.mark.local_llm, pytest.mark.timeout(1800)]
# Time enough for an answer on two busy cores (here, at times, under a token per second): this checks that the
# model answers and is checked, not how fast (bench.local_llm measures that).
EXPERT_TIMEOUT_S = "600"


def test_a_slip_with_the_supervised_local_model_as_the_expert(tmp_path: Path) -> None:
    if not built():
        pytest.fail("no local model: run `make local-llm` first")
    env = {"FB_MEMORY": "off", "FB_EXPERT_TIMEOUT_S": EXPERT_TIMEOUT_S}
    cluster = Cluster(tmp_path, env=env, local_llm="expert").start()
    try:
        cluster.wait_healthy(timeout_s=180)  # the services, and the model's server answering
        assert cluster.info("local-llm")["statename"] == "RUNNING"
        body = {
            "instruction": "pick up the red block",
            "scene": {"name": "block_picking", "seed": 1},
            "inject": [{"type": "gripper_slip", "on": "lifted"}],
        }
        accepted = httpx.post(f"{cluster.url}/tasks", json=body, timeout=10)
        assert accepted.status_code == 202, accepted.text
        rec = cluster.wait_task(accepted.json()["id"], timeout_s=1500)
    finally:
        cluster.stop()
    [slip] = [a for a in rec["anomalies"] if "expert" in a]
    print(f"\nexpert: {slip['expert']} in {slip['expert_s']} s; refused: {slip.get('expert_model_refused', '')!r}")
    assert slip["expert"] == f"llm:{ALIAS}" or (slip["expert"] == "rules" and slip["expert_model_refused"])
    assert not slip.get("expert_model_refused", "").startswith("VLM endpoint"), "the model gave no answer"
    assert rec["status"] == "succeeded", rec
    assert "stopped: local-llm (exit status 0)" in cluster.supervisor_log()
