"""Starts FrankenBot on this machine for tests and benchmarks: a lone Zenoh router, or the whole cluster.

`Cluster` runs deploy/Procfile under honcho, as `make up` does, on free ports and in a folder of its own;
`router` runs `python -m services.router` alone. Nothing here is a service: it launches them.
"""

from __future__ import annotations

import contextlib
import os
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import httpx

REPO = Path(__file__).resolve().parent.parent
SERVICES = ("gateway", "planner", "executor", "anomaly-expert", "memory", "robot-sim", "recorder")


def free_port() -> int:
    """A TCP port on 127.0.0.1 that nothing listens on right now."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def wait_for_port(port: int, proc: subprocess.Popen[bytes], timeout_s: float) -> None:
    """Until something listens on `port` of 127.0.0.1; RuntimeError if `proc` exits first or time runs out."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if proc.poll() is not None:
            raise RuntimeError(f"the router exited with code {proc.returncode} before listening")
        with contextlib.suppress(OSError), socket.create_connection(("127.0.0.1", port), timeout=0.2):
            return
        time.sleep(0.05)
    raise RuntimeError(f"the router did not listen on port {port} within {timeout_s} s")


@contextlib.contextmanager
def router(timeout_s: float = 20.0) -> Iterator[str]:
    """A `python -m services.router` process on a free loopback port, listening; yields its endpoint."""
    port = free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    env = {**os.environ, "FB_ZENOH_LISTEN": endpoint, "FB_LOG_LEVEL": "WARNING"}
    env["PYTHONPATH"] = os.pathsep.join(p for p in (str(REPO), env.get("PYTHONPATH", "")) if p)
    proc = subprocess.Popen([sys.executable, "-m", "services.router"], cwd=REPO, env=env)
    try:
        wait_for_port(port, proc, timeout_s=timeout_s)
        yield endpoint
    finally:
        if proc.poll() is None:
            proc.send_signal(signal.SIGTERM)
            try:
                proc.wait(timeout=5)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait(timeout=5)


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
