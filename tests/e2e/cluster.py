"""Starts the real cluster for end-to-end tests: deploy/Procfile under honcho, as `make up` does."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import httpx

from tests.conftest import REPO, free_port

SERVICES = ("gateway", "planner", "executor", "anomaly-expert", "memory", "robot-sim", "recorder")


class Cluster:
    """The Procfile's processes (all, or the ones named) on free ports, with their own data and record dirs."""

    def __init__(
        self, tmp: Path, processes: tuple[str, ...] = (), realtime: bool = False, env: dict[str, str] | None = None
    ) -> None:
        self.tmp = tmp
        self.processes = processes
        self.router_port = free_port()
        self.http_port = free_port()
        self.endpoint = f"tcp/127.0.0.1:{self.router_port}"
        self.url = f"http://127.0.0.1:{self.http_port}"
        self.record_dir = tmp / "recordings"
        self.data_dir = tmp / "data"
        self.log_path = tmp / "cluster.log"
        self.env = {
            **os.environ,
            "FB_ZENOH_CONNECT": self.endpoint,
            "FB_ZENOH_LISTEN": self.endpoint,
            "FB_HTTP_PORT": str(self.http_port),
            "FB_RECORD_DIR": str(self.record_dir),
            "FB_DATA_DIR": str(self.data_dir),
            "FB_SIM_REALTIME": "1" if realtime else "0",
            "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl"),
            "PYTHONUNBUFFERED": "1",
            **(env or {}),
        }
        self.proc: subprocess.Popen[bytes] | None = None

    def start(self) -> Cluster:
        honcho = Path(sys.executable).parent / "honcho"
        self._log = self.log_path.open("wb")
        self.proc = subprocess.Popen(
            [str(honcho), "-f", "deploy/Procfile", "-d", str(REPO), "start", *self.processes],
            cwd=REPO,
            env=self.env,
            stdout=self._log,
            stderr=subprocess.STDOUT,
            start_new_session=True,  # our SIGINT goes to honcho alone, as Ctrl-C would to `make up`
        )
        return self

    def log(self) -> str:
        return self.log_path.read_text(errors="replace")[-6000:]

    def wait_healthy(self, timeout_s: float = 90.0) -> dict[str, Any]:
        deadline = time.monotonic() + timeout_s
        last: Any = None
        while time.monotonic() < deadline:
            assert self.proc is not None and self.proc.poll() is None, f"cluster exited early:\n{self.log()}"
            try:
                last = httpx.get(f"{self.url}/health", timeout=3).json()
                if all(v == "up" for v in last["services"].values()):
                    return last  # type: ignore[no-any-return]
            except (httpx.HTTPError, ValueError, KeyError):
                pass
            time.sleep(0.3)
        raise AssertionError(f"cluster not healthy within {timeout_s} s (last /health: {last}):\n{self.log()}")

    def wait_task(self, task_id: str, timeout_s: float = 120.0) -> dict[str, Any]:
        deadline = time.monotonic() + timeout_s
        rec: dict[str, Any] = {}
        while time.monotonic() < deadline:
            rec = httpx.get(f"{self.url}/tasks/{task_id}", timeout=5).json()
            if rec["status"] in ("succeeded", "failed", "cancelled") and rec.get("result") is not None:
                return rec
            time.sleep(0.2)
        raise AssertionError(f"task {task_id} not finished within {timeout_s} s: {rec}\n{self.log()}")

    def stop(self, timeout_s: float = 30.0) -> int:
        """SIGINT to honcho, as Ctrl-C to `make up`; returns its exit code once every process is gone."""
        assert self.proc is not None
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)
            try:
                self.proc.wait(timeout=timeout_s)
            except subprocess.TimeoutExpired:
                os.killpg(self.proc.pid, signal.SIGKILL)
                self.proc.wait(timeout=5)
                raise AssertionError(f"cluster did not stop within {timeout_s} s:\n{self.log()}") from None
        self._log.close()
        return self.proc.returncode

    def recordings(self) -> list[Path]:
        return sorted(self.record_dir.glob("*.mcap"))
