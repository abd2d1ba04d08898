"""Hosts on one machine, to try a fleet on: network namespaces joined by virtual links (veth pairs), as root
(`ip netns`, `nft`).

A brain host and N robot hosts, each robot host joined to the brain host by a link of its own (10.213.N.0/30: the
brain host at .1, the robot host at .2), and this (the test's) namespace joined to the brain host (10.213.0.0/30:
the test at .1, the brain host at .2), so that a test speaks HTTP to the gateway there. Everything is torn down by
`close()`; the names carry this process's id, so two runs side by side do not meet. `OnHosts` runs a fleet on them
(tests/chaos/test_netns_hosts.py, `python -m bench.fleet --netns`).
"""

from __future__ import annotations

import asyncio
import os
import secrets
import shutil
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

from deploy.hosts import ROLES
from services.cluster import OPTIONAL, Cluster, free_port

PREFIX = "10.213"


def ip(*args: str, netns: str = "") -> None:
    cmd = ["ip", *(("-n", netns) if netns else ()), *args]
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=20)
    if done.returncode != 0:
        raise RuntimeError(f"{' '.join(cmd)}: {done.stderr.strip()}")


def why_not() -> str:
    """Why hosts cannot be built here ("" when they can): not root, or no `ip` or `nft`."""
    if os.geteuid() != 0:
        return "network namespaces need root"
    missing = [tool for tool in ("ip", "nft") if shutil.which(tool) is None]
    return f"{' and '.join(missing)} not installed (iproute2, nftables: `make netns-tools`)" if missing else ""


@dataclass
class Hosts:
    robots: int
    tag: str = field(default_factory=lambda: f"{os.getpid() % 100000}")
    made: list[str] = field(default_factory=list)
    links: list[str] = field(default_factory=list)  # the root namespace's ends

    @property
    def brain(self) -> str:
        return f"fb{self.tag}b"

    def robot(self, n: int) -> str:
        return f"fb{self.tag}r{n}"

    def brain_end(self, n: int) -> str:
        """The brain host's end of robot host n's link."""
        return f"fb{self.tag}b{n}"

    def robot_end(self, n: int) -> str:
        return f"fb{self.tag}r{n}"

    @staticmethod
    def address(n: int, end: int) -> str:
        return f"{PREFIX}.{n}.{end}"

    def build(self) -> Hosts:
        try:
            for ns in [self.brain, *(self.robot(n) for n in range(1, self.robots + 1))]:
                ip("netns", "add", ns)
                self.made.append(ns)
                ip("link", "set", "lo", "up", netns=ns)
            here, there = f"fb{self.tag}t", f"fb{self.tag}g"
            ip("link", "add", here, "type", "veth", "peer", "name", there)
            self.links.append(here)
            self._end(there, self.brain, self.address(0, 2))
            ip("addr", "add", f"{self.address(0, 1)}/30", "dev", here)
            ip("link", "set", here, "up")
            for n in range(1, self.robots + 1):
                a, b = self.brain_end(n), self.robot_end(n)
                ip("link", "add", a, "type", "veth", "peer", "name", b)
                self._end(a, self.brain, self.address(n, 1))
                self._end(b, self.robot(n), self.address(n, 2))
        except Exception:
            self.close()
            raise
        return self

    def _end(self, dev: str, ns: str, address: str) -> None:
        ip("link", "set", dev, "netns", ns)
        ip("addr", "add", f"{address}/30", "dev", dev, netns=ns)
        ip("link", "set", dev, "up", netns=ns)

    def cut(self, n: int) -> None:
        """Robot host n's link goes down (its cable pulled), at the brain host's end."""
        ip("link", "set", self.brain_end(n), "down", netns=self.brain)

    def restore(self, n: int) -> None:
        ip("link", "set", self.brain_end(n), "up", netns=self.brain)

    def lose(self, n: int, percent: int) -> None:
        """Drop `percent` % of the packets either way on robot host n's end of its link (nftables: this kernel has
        no netem), so TCP's retransmissions carry its traffic."""
        ns, dev = self.robot(n), self.robot_end(n)
        rules = f"""table inet fbloss {{
            chain in {{ type filter hook input priority 0; iifname "{dev}" numgen random mod 100 < {percent} drop; }}
            chain out {{ type filter hook output priority 0; oifname "{dev}" numgen random mod 100 < {percent} drop; }}
        }}"""
        subprocess.run(
            ["ip", "netns", "exec", ns, "nft", "-f", "-"],
            input=rules,
            text=True,
            check=True,
            capture_output=True,
            timeout=20,
        )

    def delay(self, n: int, port: int, target: str, delay_s: float) -> subprocess.Popen[bytes]:
        """A TCP relay on the brain host's end of robot host n's link, at `port`, to `target` (host:port), that holds
        every chunk `delay_s` before passing it on, either way (this kernel has no netem): robot host n's router
        joins the hub through it. The caller stops it."""
        cmd = [sys.executable, "-m", "deploy.netns", f"{self.address(n, 1)}:{port}", target, str(delay_s)]
        return subprocess.Popen(["ip", "netns", "exec", self.brain, *cmd], cwd=Path(__file__).resolve().parent.parent)

    def close(self) -> None:
        for dev in self.links:
            subprocess.run(["ip", "link", "del", dev], capture_output=True, timeout=20)
        for ns in reversed(self.made):
            subprocess.run(["ip", "netns", "del", ns], capture_output=True, timeout=20)
        self.made.clear()
        self.links.clear()


async def _relay(listen: str, target: str, delay_s: float) -> None:
    host, port = listen.rsplit(":", 1)
    to_host, to_port = target.rsplit(":", 1)

    async def pipe(reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        loop = asyncio.get_running_loop()
        held: asyncio.Queue[tuple[float, bytes]] = asyncio.Queue()

        async def send() -> None:
            while True:
                due, chunk = await held.get()
                await asyncio.sleep(max(0.0, due - loop.time()))
                if not chunk:
                    writer.close()
                    return
                writer.write(chunk)
                await writer.drain()

        sender = asyncio.create_task(send())
        try:
            while chunk := await reader.read(65536):
                held.put_nowait((loop.time() + delay_s, chunk))
        finally:
            held.put_nowait((loop.time() + delay_s, b""))
            await sender

    async def serve(reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        try:
            up_reader, up_writer = await asyncio.open_connection(to_host, int(to_port))
        except OSError:
            writer.close()
            return
        await asyncio.gather(pipe(reader, up_writer), pipe(up_reader, writer), return_exceptions=True)

    server = await asyncio.start_server(serve, host, int(port))
    async with server:
        await server.serve_forever()


class OnHosts:
    """A fleet on hosts of this machine: a brain host and `robots` robot hosts (Hosts), each running its role's
    processes (deploy/hosts.py) under its own supervisord in its namespace, as `make up` runs them there; each robot
    host given a copy of the hub's credentials and the referee's key; robot host n's robot is ur5e-n. `slow`: the
    robot host whose link is slow (100 ms each way, through a relay) and lossy (5 % of its packets dropped)."""

    def __init__(self, folder: Path, robots: int, api_key: str, slow: int | None = None) -> None:
        self.folder, self.robots, self.api_key, self.slow = folder, robots, api_key, slow
        self.net = Hosts(robots)
        self.clusters: list[Cluster] = []
        self.relay: subprocess.Popen[bytes] | None = None
        self.brain: Cluster | None = None
        self.robot_hosts: dict[str, Cluster] = {}

    def start(self, timeout_s: float = 240.0) -> OnHosts:
        self.net.build()
        try:
            self._start(timeout_s)
        except BaseException:
            self.stop()
            raise
        return self

    def _start(self, timeout_s: float) -> None:
        net = self.net
        env = {"FB_REFEREE_KEY": secrets.token_hex(32), "FB_API_KEY": self.api_key}
        brain_processes = tuple(p for p in ROLES["brain"] if p not in OPTIONAL)
        (self.folder / "brain").mkdir(parents=True, exist_ok=True)
        brain = Cluster(self.folder / "brain", brain_processes, env=env, netns=net.brain, address=net.address(0, 2))
        self.brain = brain.start()
        self.clusters.append(brain)
        deadline = time.monotonic() + 60
        while not brain.credentials.exists():
            if time.monotonic() > deadline:
                raise RuntimeError(f"no credentials from the hub's router:\n{brain.log()}")
            time.sleep(0.1)
        hub = f"{net.address(0, 2)}:{brain.router_port}"
        relay_port = free_port()
        if self.slow is not None:
            self.relay = net.delay(self.slow, relay_port, hub, 0.1)
            net.lose(self.slow, 5)
        for n in range(1, self.robots + 1):
            folder = self.folder / f"robot{n}"
            folder.mkdir(parents=True, exist_ok=True)
            copy = folder / "credentials"  # the copy of the hub's credentials a robot host is given
            copy.write_bytes(brain.credentials.read_bytes())
            copy.chmod(0o600)
            port = relay_port if n == self.slow else brain.router_port
            robot_env = {
                **env,
                "FB_ZENOH_UPLINK": f"tcp/{net.address(n, 1)}:{port}",
                "FB_ZENOH_CREDENTIALS": str(copy),
                "FB_ROBOT_ID": f"ur5e-{n}",
                "FB_INSTANCE": f"ur5e-{n}",
            }
            host = Cluster(folder, ROLES["robot"], env=robot_env, netns=net.robot(n)).start()
            self.robot_hosts[f"ur5e-{n}"] = host
            self.clusters.append(host)
        brain.wait_healthy(timeout_s=timeout_s)

    def stop(self) -> None:
        if self.relay is not None:
            self.relay.kill()
            self.relay.wait()
            self.relay = None
        for cluster in reversed(self.clusters):
            try:
                cluster.stop()
            except AssertionError as exc:  # tear everything down all the same
                print(exc)
        self.clusters.clear()
        self.net.close()


if __name__ == "__main__":  # the relay: python -m deploy.netns LISTEN TARGET DELAY_S
    asyncio.run(_relay(sys.argv[1], sys.argv[2], float(sys.argv[3])))
