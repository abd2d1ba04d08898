"""Starts FrankenBot on this machine for tests and benchmarks: a lone Zenoh router, or the whole cluster.

`Cluster` runs deploy/supervisord.conf under supervisord, as `make up` does, on free ports and in a folder of its
own (a subset of the processes from a copy of the config without the others), with the local model as the expert,
the cortex or both when asked (`local_llm`, as FB_LOCAL_LLM for `make up`); `router` runs `python -m
services.router` alone. Nothing here is a service: it launches them.
"""

from __future__ import annotations

import contextlib
import itertools
import os
import re
import signal
import socket
import subprocess
import sys
import time
import xmlrpc.client
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import httpx
from supervisor.xmlrpc import SupervisorTransport

from deploy.local_llm import base_url, role_env
from services.console import parse_sse
from shared.bus.access import CREDENTIALS_FILE

REPO = Path(__file__).resolve().parent.parent
SERVICES = ("gateway", "planner", "executor", "anomaly-expert", "memory", "perception", "robot-sim", "recorder")
PROCESSES = ("router", *SERVICES)
OPTIONAL = ("local-llm",)  # started only when asked for: the local model (FB_LOCAL_LLM)
CONFIG = REPO / "deploy" / "supervisord.conf"
_SECTION = re.compile(r"^\[([^\]]+)\][ \t]*$", re.MULTILINE)
_SOCKET_MAX = 100  # a unix socket's path must fit sockaddr_un (108 bytes on Linux)


def programs(text: str) -> list[str]:
    """The names of the programs a supervisord config defines."""
    return [m.group(1).removeprefix("program:") for m in _SECTION.finditer(text) if m.group(1).startswith("program:")]


def _sections(text: str) -> tuple[str, list[tuple[str, str]]]:
    """A supervisord config's text before its first section, and each section: its header's name, its whole text."""
    found = list(_SECTION.finditer(text))
    ends = [m.start() for m in found[1:]] + [len(text)]
    head = text[: found[0].start()] if found else text
    return head, [(m.group(1), text[m.start() : end]) for m, end in zip(found, ends, strict=True)]


def priorities(text: str) -> dict[str, int]:
    """Each program's priority in a supervisord config (999, supervisord's default, where it states none)."""
    out = {}
    for name, body in _sections(text)[1]:
        if name.startswith("program:"):
            found = re.search(r"^priority[ \t]*=[ \t]*(\d+)", body, re.MULTILINE)
            out[name.removeprefix("program:")] = int(found.group(1)) if found else 999
    return out


def config_subset(text: str, keep: tuple[str, ...]) -> str:
    """The supervisord config `text` with only the programs named in `keep`; ValueError names an unknown one."""
    unknown = sorted(set(keep) - set(programs(text)))
    if unknown:
        raise ValueError(f"no program {', '.join(unknown)} in {CONFIG.name}: its programs are {programs(text)}")
    head, sections = _sections(text)
    kept = [body for name, body in sections if not name.startswith("program:") or name.removeprefix("program:") in keep]
    return head + "".join(kept)


ROBOT_PROGRAMS = ("robot-sim", "perception", "executor")  # each robot of a fleet runs these; the others serve all


def with_robots(text: str, robots: tuple[str, ...]) -> str:
    """The config `text` with a robot-sim, a perception and an executor more for each robot id in `robots` (a fleet:
    the other services serve every robot); program names robot-sim-<id>, perception-<id> and executor-<id>, each
    instance named after its robot (FB_INSTANCE), so /health counts them as members side by side, not restarts."""
    body = dict(_sections(text)[1])
    extra = []
    for robot in robots:
        for name in ROBOT_PROGRAMS:
            section = body[f"program:{name}"].replace(f"[program:{name}]", f"[program:{name}-{robot}]", 1)
            extra.append(section.rstrip("\n") + f'\nenvironment=FB_ROBOT_ID="{robot}",FB_INSTANCE="{robot}"\n\n')
    return text.rstrip("\n") + "\n\n" + "".join(extra)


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
def router(timeout_s: float = 20.0, env: dict[str, str] | None = None) -> Iterator[str]:
    """A `python -m services.router` process on a free loopback port, listening; yields its endpoint. It has this
    process's environment (and `env`), so its credentials file is the one this process's buses read: the file
    FB_ZENOH_CREDENTIALS names, or FB_DATA_DIR's (shared.bus.access)."""
    port = free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    env = {**os.environ, "FB_ZENOH_LISTEN": endpoint, "FB_LOG_LEVEL": "WARNING", **(env or {})}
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
    """The supervised processes (all, or the ones named) on free ports, with their own data and record dirs."""

    def __init__(
        self,
        tmp: Path,
        processes: tuple[str, ...] = (),
        realtime: bool = False,
        env: dict[str, str] | None = None,
        robots: tuple[str, ...] = (),
        local_llm: str = "",
        netns: str = "",
        address: str = "127.0.0.1",
    ) -> None:
        """robots: ids of more robots beside the configured one, each with a robot-sim and an executor of its own.
        local_llm: "expert", "cortex" or "both" run the local model (on a free port) for those parts; ValueError
        when it is not built. The caller's own FB_LOCAL_LLM is not read: a test or bench says what it wants.
        netns: run it inside that network namespace (`ip netns exec`: a host of its own, as root), where its router
        listens on every address and its gateway (if any) on `address`, the host's address others reach it at."""
        self.tmp = tmp
        self.processes = (*processes, *OPTIONAL) if processes and local_llm else processes
        self.robots = robots
        self.router_port = free_port()
        self.http_port = free_port()
        self.netns = netns
        self.endpoint = f"tcp/127.0.0.1:{self.router_port}"  # where the host's own services reach its router
        self.address = address
        self.reach = f"tcp/{address}:{self.router_port}"  # where other hosts reach it
        self.url = f"http://{address}:{self.http_port}"
        self.record_dir = tmp / "recordings"
        self.data_dir = tmp / "data"
        self.log_path = tmp / "cluster.log"
        self.socket = self.data_dir / "supervisord.sock"  # where the config puts it: in FB_DATA_DIR
        self.config = tmp / "supervisord.conf" if processes or robots else CONFIG
        # The bus's credentials: in the data folder, where its router writes them at its first start, as under
        # `make up` (the caller's FB_ZENOH_CREDENTIALS is another router's); `env` may name another file.
        self.env = {
            **{k: v for k, v in os.environ.items() if k != "FB_ZENOH_CREDENTIALS"},
            "FB_ZENOH_CONNECT": self.endpoint,
            "FB_ZENOH_LISTEN": f"tcp/0.0.0.0:{self.router_port}" if netns else self.endpoint,
            "FB_HTTP_PORT": str(self.http_port),
            **({"FB_HTTP_HOST": address} if netns else {}),
            "FB_RECORD_DIR": str(self.record_dir),
            "FB_DATA_DIR": str(self.data_dir),
            "FB_SIM_REALTIME": "1" if realtime else "0",
            "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl"),
            "PYTHONUNBUFFERED": "1",
            **(env or {}),
        }
        self.local_llm_url = ""
        if local_llm:
            self.env["FB_LOCAL_LLM_PORT"] = str(free_port())
            self.local_llm_url = base_url(self.env["FB_LOCAL_LLM_PORT"])
        self.env.update(role_env({**self.env, "FB_LOCAL_LLM": local_llm}))
        self.credentials = Path(self.env.get("FB_ZENOH_CREDENTIALS") or self.data_dir / CREDENTIALS_FILE)
        self.proc: subprocess.Popen[bytes] | None = None

    def start(self) -> Cluster:
        """supervisord in the foreground, as `make up` runs it, its output (and every process's) in cluster.log."""
        if len(str(self.socket)) > _SOCKET_MAX:
            raise ValueError(f"{self.socket} is too long a path for a unix socket: give the cluster a shorter folder")
        self.data_dir.mkdir(parents=True, exist_ok=True)
        if self.processes or self.robots:
            text = config_subset(CONFIG.read_text(), self.processes) if self.processes else CONFIG.read_text()
            self.config.write_text(with_robots(text, self.robots))
        supervisord = Path(sys.executable).parent / "supervisord"
        self._log = self.log_path.open("ab")  # appended to: the processes write to the same file (/dev/stdout)
        inside = ["ip", "netns", "exec", self.netns] if self.netns else []
        self.proc = subprocess.Popen(
            [*inside, str(supervisord), "-c", str(self.config)],
            cwd=REPO,
            env=self.env,
            stdout=self._log,
            stderr=subprocess.STDOUT,
            start_new_session=True,  # our SIGINT goes to supervisord alone, as Ctrl-C would to `make up`
        )
        return self

    def log(self) -> str:
        """The end of what supervisord and every process printed."""
        return self.log_path.read_text(errors="replace")[-6000:]

    def supervisor_log(self) -> str:
        """supervisord's own log, whole: each process spawned, exited (and how), restarted, stopped."""
        return (self.data_dir / "supervisord.log").read_text(errors="replace")

    def supervisor(self) -> Any:
        """supervisord's XML-RPC interface over its unix socket, as supervisorctl speaks to it."""
        transport = SupervisorTransport(None, None, f"unix://{self.socket}")
        return xmlrpc.client.ServerProxy("http://127.0.0.1", transport=transport).supervisor

    def info(self, process: str) -> dict[str, Any]:
        """supervisord's record of one process: statename (RUNNING, STARTING, BACKOFF, ...), pid (0: none), ..."""
        return self.supervisor().getProcessInfo(process)  # type: ignore[no-any-return]

    def kill(self, process: str) -> int:
        """SIGKILL to the process (its pid from supervisord), as a crash would; returns the pid it had."""
        pid = int(self.info(process)["pid"])
        if pid <= 0:
            raise RuntimeError(f"{process} has no process to kill: {self.info(process)['statename']}")
        os.kill(pid, signal.SIGKILL)
        return pid

    def wait_up(self, process: str, not_pid: int = 0, timeout_s: float = 60.0) -> int:
        """Until `process` runs with a pid other than `not_pid` and is there for the others: the router listening,
        a service `up` in the gateway's /health (when the cluster has a gateway). Returns its pid."""
        deadline = time.monotonic() + timeout_s
        last: Any = None
        while time.monotonic() < deadline:
            assert self.proc is not None and self.proc.poll() is None, f"cluster exited early:\n{self.log()}"
            with contextlib.suppress(OSError, xmlrpc.client.Error):
                last = self.info(process)
                pid = int(last["pid"])
                if pid > 0 and pid != not_pid and last["statename"] in ("STARTING", "RUNNING") and self._there(process):
                    return pid
            time.sleep(0.1)
        raise AssertionError(f"{process} not back within {timeout_s} s (last: {last}):\n{self.log()}")

    def _there(self, process: str) -> bool:
        if process == "local-llm":
            return self.local_llm_ready()
        if process == "router":
            with contextlib.suppress(OSError), socket.create_connection((self.address, self.router_port), timeout=0.2):
                return True
            return False
        if self.processes and "gateway" not in self.processes:
            return True  # nobody to ask: supervisord's word is all there is
        with contextlib.suppress(httpx.HTTPError, ValueError, KeyError):
            return bool(httpx.get(f"{self.url}/health", timeout=3).json()["services"][process] == "up")
        return False

    def health(self) -> dict[str, Any]:
        return httpx.get(f"{self.url}/health", timeout=3).json()  # type: ignore[no-any-return]

    def local_llm_ready(self) -> bool:
        """The local model's server answers its /health with 200 (the model loaded); True when there is none."""
        if not self.local_llm_url:
            return True
        with contextlib.suppress(httpx.HTTPError):
            return httpx.get(f"{self.local_llm_url.removesuffix('/v1')}/health", timeout=3).status_code == 200
        return False

    def wait_healthy(self, timeout_s: float = 90.0) -> dict[str, Any]:
        """Until every service is up in /health, and the local model (when it runs) answers."""
        deadline = time.monotonic() + timeout_s
        last: Any = None
        while time.monotonic() < deadline:
            assert self.proc is not None and self.proc.poll() is None, f"cluster exited early:\n{self.log()}"
            try:
                last = self.health()
                if all(v == "up" for v in last["services"].values()) and self.local_llm_ready():
                    return last  # type: ignore[no-any-return]
            except (httpx.HTTPError, ValueError, KeyError):
                pass
            time.sleep(0.3)
        local = f"; local model at {self.local_llm_url} ready: {self.local_llm_ready()}" if self.local_llm_url else ""
        raise AssertionError(f"cluster not healthy within {timeout_s} s (last /health: {last}{local}):\n{self.log()}")

    def wait_task(self, task_id: str, timeout_s: float = 120.0) -> dict[str, Any]:
        """The task's record once it has ended with its result. It follows the task's event stream (which ends with
        the result) rather than asking again and again: a record is large, and a busy machine has better uses for
        the time; a stream cut short (the gateway restarted, FB_SSE_MAX_S) is opened again."""
        deadline = time.monotonic() + timeout_s
        rec: dict[str, Any] = {}
        while time.monotonic() < deadline:
            rec = httpx.get(f"{self.url}/tasks/{task_id}", timeout=5).json()
            if rec["status"] in ("succeeded", "failed", "cancelled") and rec.get("result") is not None:
                return rec
            left = deadline - time.monotonic()
            read = httpx.Timeout(5.0, read=max(min(left, 15.0), 0.1))  # the gateway sends a keep-alive every 10 s
            events = f"{self.url}/tasks/{task_id}/events"
            with contextlib.suppress(httpx.HTTPError), httpx.stream("GET", events, timeout=read) as reply:
                lines = itertools.takewhile(lambda _: time.monotonic() < deadline, reply.iter_lines())
                next((ev for ev in parse_sse(lines) if ev.event == "result"), None)
            time.sleep(0.05)  # a stream that ended at once (the gateway going down): not again at once
        raise AssertionError(f"task {task_id} not finished within {timeout_s} s: {rec}\n{self.log()}")

    def stop(self, timeout_s: float = 60.0) -> int:
        """SIGINT to supervisord, as Ctrl-C to `make up`; returns its exit code once every process is gone.

        Before it, the processes of each priority are stopped together through supervisord's XML-RPC, highest
        first, in supervisord's order (the gateway, the services, the recorder, which hears them stop, the router).
        supervisord alone stops one program at a time and moves on at its one-second ticks, so a cluster took 7 s
        to stop; with nothing left running, the SIGINT ends supervisord at once."""
        assert self.proc is not None
        pids: list[int] = []
        with contextlib.suppress(OSError, xmlrpc.client.Error):
            pids = [int(p["pid"]) for p in self.supervisor().getAllProcessInfo() if int(p["pid"]) > 0]
        if self.proc.poll() is None:
            with contextlib.suppress(OSError, xmlrpc.client.Error):
                self._stop_in_waves(time.monotonic() + timeout_s / 2)
            self.proc.send_signal(signal.SIGINT)
            try:
                self.proc.wait(timeout=timeout_s)
            except subprocess.TimeoutExpired:
                os.killpg(self.proc.pid, signal.SIGKILL)
                self.proc.wait(timeout=5)
                left = self._kill_ours(pids)
                raise AssertionError(
                    f"cluster did not stop within {timeout_s} s (left: {left}):\n{self.log()}"
                ) from None
        self._log.close()
        left = self._kill_ours(pids)  # supervisord waits for its processes: none should be left
        assert not left, f"processes {left} outlived supervisord:\n{self.log()}"
        return self.proc.returncode

    def _stop_in_waves(self, deadline: float) -> None:
        """Stop the processes of each priority together, highest priority first, each wave once all of the one
        before have stopped (or the deadline passed: supervisord's SIGINT then deals with the rest)."""
        rank = priorities(self.config.read_text())
        rpc = self.supervisor()
        busy = {"RUNNING", "STARTING", "BACKOFF", "STOPPING"}
        for level in sorted(set(rank.values()), reverse=True):
            wave = [p["name"] for p in rpc.getAllProcessInfo() if rank.get(p["name"]) == level]
            for name in wave:
                with contextlib.suppress(xmlrpc.client.Fault):  # not running (any more): nothing to stop
                    rpc.stopProcess(name, False)
            while time.monotonic() < deadline:
                states = {p["name"]: p["statename"] for p in rpc.getAllProcessInfo() if p["name"] in wave}
                if not busy & set(states.values()):
                    break
                time.sleep(0.05)

    def _kill_ours(self, pids: list[int]) -> list[int]:
        """SIGKILL to each of `pids` that is still one of this cluster's processes; returns those that were."""
        mark = f"FB_DATA_DIR={self.data_dir}".encode()
        left = []
        for pid in pids:
            try:
                ours = mark in Path(f"/proc/{pid}/environ").read_bytes().split(b"\0")
            except OSError:
                continue  # gone
            if ours:  # not another process that got the pid since
                with contextlib.suppress(ProcessLookupError):
                    os.kill(pid, signal.SIGKILL)
                    left.append(pid)
        return left

    def recordings(self) -> list[Path]:
        return sorted(self.record_dir.glob("*.mcap"))
