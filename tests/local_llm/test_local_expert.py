"""A gripper slip through the whole cluster with a real local model (llama.cpp's server) as the anomaly expert.

Not in `make test`: it needs `make local-llm` (a build of several minutes) and runs with `make test-local-llm`.
Whatever the small model answers, the expert's decision must be one the executor can act on: the model's, when
it checks out, else the rules', and the anomaly's record says which decided.
"""

from __future__ import annotations

import os
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import httpx
import pytest

from services.cluster import REPO, Cluster, free_port

pytestmark = [pytest.mark.local_llm, pytest.mark.timeout(900)]

BUILT = (REPO / ".local-llm" / "bin" / "llama-server").is_file() and any(
    (REPO / ".local-llm" / "models").glob("*.gguf")
)


@pytest.fixture(scope="module")
def local_llm() -> Iterator[str]:
    if not BUILT:
        pytest.fail("no local model: run `make local-llm` first")
    port = free_port()
    env = {**os.environ, "FB_LOCAL_LLM_PORT": str(port)}
    proc = subprocess.Popen([sys.executable, "deploy/local_llm.py", "serve"], cwd=REPO, env=env)
    url = f"http://127.0.0.1:{port}"
    try:
        deadline = time.monotonic() + 120
        while True:
            assert proc.poll() is None, "llama-server exited"
            try:
                if httpx.get(f"{url}/health", timeout=2).status_code == 200:
                    break
            except httpx.HTTPError:
                pass
            assert time.monotonic() < deadline, "llama-server did not come up within 120 s"
            time.sleep(0.5)
        yield f"{url}/v1"
    finally:
        proc.terminate()
        proc.wait(timeout=20)


def test_a_slip_with_the_local_model_as_the_expert(local_llm: str, tmp_path: Path) -> None:
    env = {"FB_EXPERT_BASE_URL": local_llm, "FB_EXPERT_MODEL": "gemma3-270m", "FB_MEMORY": "off"}
    cluster = Cluster(tmp_path, env=env).start()
    try:
        cluster.wait_healthy()
        body = {
            "instruction": "pick up the red block",
            "scene": {"name": "block_picking", "seed": 1},
            "inject": [{"type": "gripper_slip", "after": "lift"}],
        }
        accepted = httpx.post(f"{cluster.url}/tasks", json=body, timeout=10)
        assert accepted.status_code == 202, accepted.text
        rec = cluster.wait_task(accepted.json()["id"], timeout_s=600)
    finally:
        cluster.stop()
    [slip] = [a for a in rec["anomalies"] if a.get("tier") == 2 or "expert" in a]
    print(f"\nexpert: {slip.get('expert')}; refused: {slip.get('expert_model_refused', '')!r}; status {rec['status']}")
    assert slip["expert"] == "llm:gemma3-270m" or (slip["expert"] == "rules" and slip["expert_model_refused"])
    assert rec["status"] == "succeeded", rec
