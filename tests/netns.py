"""Hosts on this machine: network namespaces joined by virtual links (veth pairs), as root (`ip netns`, `nft`).

A brain host and N robot hosts, each robot host joined to the brain host by a link of its own (10.213.N.0/30: the
brain host at .1, the robot host at .2), and this (the test's) namespace joined to the brain host (10.213.0.0/30:
the test at .1, the brain host at .2), so that a test speaks HTTP to the gateway there. Everything is torn down by
`close()`; the names carry this process's id, so two runs side by side do not meet.
"""

from __future__ import annotations

import asyncio
import os
import shutil
import subprocess
import sys
from dataclasses import dataclass, field
from pathlib import Path

PREFIX = "10.213"


def ip(*args: str, netns: str = "") -> None:
    cmd = ["ip", *(("-n", netns) if netns else ()), *args]
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=20)
    if done.returncode != 0:
        raise RuntimeError(f"{' '.join(cmd)}: {done.stderr.strip()}")


def why_not() -> str:
    """Why hosts cannot be built here ("" when they can): not root, or no `ip` or `tc`."""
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
        cmd = [sys.executable, "-m", "tests.netns", f"{self.address(n, 1)}:{port}", target, str(delay_s)]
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


if __name__ == "__main__":  # the relay: python -m tests.netns LISTEN TARGET DELAY_S
    asyncio.run(_relay(sys.argv[1], sys.argv[2], float(sys.argv[3])))
