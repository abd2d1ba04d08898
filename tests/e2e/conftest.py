"""The recorded episode the end-to-end tests share: one block task through the whole cluster, submitted and followed
to its end by `frankenbot run`, as a person would."""

from __future__ import annotations

import re
import subprocess
import sys
from typing import Any

import httpx
import pytest

from services.cluster import REPO, Cluster
from shared.recording import read_recording

TASK = {"instruction": "pick up the red block", "scene": {"name": "block_picking", "seed": 1}}


@pytest.fixture(scope="session")  # test_cluster and test_replay look at the same one
def episode(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    """One block task through the whole cluster, then a clean stop; what the tests below look at."""
    cluster = Cluster(tmp_path_factory.mktemp("cluster")).start()
    try:
        health = cluster.wait_healthy()
        bad = httpx.post(f"{cluster.url}/tasks", json={"instruction": ""}, timeout=5)
        scene = TASK["scene"]
        assert isinstance(scene, dict)
        run = [sys.executable, "-m", "services.cli", "run", str(TASK["instruction"]), "--url", cluster.url]
        run += ["--scene", scene["name"], "--seed", str(scene["seed"])]
        cli = subprocess.run(run, cwd=REPO, env=cluster.env, capture_output=True, text=True, timeout=240)
        submitted = re.match(r"task (\w+) queued", cli.stdout)
        assert submitted, (cli.returncode, cli.stdout, cli.stderr, cluster.log())
        task_id = submitted.group(1)
        record = cluster.wait_task(task_id)  # already ended: `run` returns once the task has
        with httpx.stream("GET", f"{cluster.url}/tasks/{task_id}/events", timeout=10) as sse:
            sse_text = "".join(sse.iter_text())
    finally:
        code = cluster.stop()
    files = cluster.recordings()
    assert len(files) == 1, files
    return {
        "health": health,
        "bad": bad,
        "task_id": task_id,
        "cli": cli,
        "record": record,
        "sse": sse_text,
        "exit_code": code,
        "mcap": files[0],
        "messages": list(read_recording(files[0])),
        "data_dir": cluster.data_dir,
        "log": cluster.log(),
        "supervisor_log": cluster.supervisor_log(),
    }
