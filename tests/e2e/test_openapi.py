"""Schemathesis over the gateway's served OpenAPI document, every check and every phase (the stateful one follows the
links from POST /tasks), against the real gateway, router, robot-sim and memory, with the API key set. Bounded:
a few examples per operation. It prints schemathesis's counts."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import httpx
import pytest

from services.cluster import Cluster
from tests.e2e.test_durable import until

pytestmark = [pytest.mark.e2e, pytest.mark.timeout(600)]

KEY = "fuzzing-key-0123456789abcdefghij"
EXAMPLES = 5  # per operation and phase
SEED = 1


def test_schemathesis_finds_nothing(tmp_path: Path) -> None:
    # An event stream of a task that never ends (no executor here) lasts FB_SSE_MAX_S: a fuzzer reads it whole.
    env = {"FB_API_KEY": KEY, "FB_SSE_MAX_S": "0.5"}
    cluster = Cluster(tmp_path, processes=("router", "robot-sim", "memory", "gateway"), env=env).start()
    try:
        until("robot-sim announced", lambda: _robots(cluster.url), 120)
        until("memory up", lambda: httpx.get(f"{cluster.url}/health").json()["services"]["memory"] == "up", 60)
        report = tmp_path / "schemathesis.json"
        run = subprocess.run(
            [
                str(Path(sys.executable).parent / "schemathesis"),
                "run",
                f"{cluster.url}/openapi.json",
                "--checks",
                "all",
                "--phases",
                "examples,coverage,fuzzing,stateful",
                "--max-examples",
                str(EXAMPLES),
                "--seed",
                str(SEED),
                "--header",
                f"Authorization: Bearer {KEY}",
                "--request-timeout",
                "10",
                "--report",
                "json",
                "--report-json-path",
                str(report),
            ],
            cwd=tmp_path,  # its cache folder goes there
            capture_output=True,
            text=True,
            timeout=480,
        )
    finally:
        cluster.stop()
    summary = json.loads(report.read_text())
    cases = summary["test_cases"]
    phases = ", ".join(f"{name} {phase['status']}" for name, phase in summary["phases"].items())
    print(
        f"schemathesis {summary['schemathesis_version']}: {cases['generated']} test cases, "
        f"{cases['with_failures']} with failures ({cases['unique_failures']} unique), {cases['errored']} errored; "
        f"phases: {phases}"
    )
    assert run.returncode == 0 and summary["failures"] == [] and summary["errors"] == [], run.stdout[-8000:]
    assert summary["phases"]["stateful"]["status"] == "success", summary["phases"]
    assert cases["generated"] > 0 and cases["with_failures"] == 0


def _robots(url: str) -> bool:
    try:
        return bool(httpx.get(f"{url}/robots", timeout=2).json())
    except (httpx.HTTPError, ValueError):
        return False
