"""Restart time of each process under supervisord: kill -9, then how long until it is back and the cluster is whole.

Starts the whole cluster (deploy/supervisord.conf, as `make up` runs it) in a temporary folder and kills each process
`--kills` times with SIGKILL, one at a time. Before each kill the cluster is whole again (/health all up) and the
victim has run past supervisord's startsecs, so each kill is a crash of a running service, not a failed start.
For a service, "back" is its liveliness token seen again, from a new process, by a Zenoh session of this script's
own; for the router, it is listening again. "All up" is the gateway's /health with every service `up`: after the
router's death, every service has reconnected. Prints p50 and max per process, in seconds.
Usage: python -m bench.restarts [--kills 5]
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import socket
import statistics
import tempfile
import time
from pathlib import Path

import httpx

from services.cluster import SERVICES, Cluster
from shared.bus import ZenohBus, keys

POLL_S = 0.02
DEADLINE_S = 120.0


async def instances(bus: ZenohBus, service: str) -> set[str]:
    """The instances of `service` whose liveliness tokens are alive now (the process id, unless named)."""
    tokens = await bus.alive(keys.ALL_SERVICE_TOKENS, timeout=1.0)
    return {t.rsplit("/", 1)[1] for t in tokens if keys.service_name_from_token(t) == service}


def listening(port: int) -> bool:
    with contextlib.suppress(OSError), socket.create_connection(("127.0.0.1", port), timeout=0.2):
        return True
    return False


def all_up(cluster: Cluster) -> bool:
    with contextlib.suppress(httpx.HTTPError, ValueError, KeyError):
        return all(v == "up" for v in cluster.health()["services"].values())
    return False


def wait_running(cluster: Cluster, process: str) -> None:
    """Until supervisord has it RUNNING (past startsecs) and the cluster is whole."""
    deadline = time.monotonic() + DEADLINE_S
    while not (cluster.info(process)["statename"] == "RUNNING" and all_up(cluster)):
        if time.monotonic() > deadline:
            raise SystemExit(f"{process} not running within {DEADLINE_S} s:\n{cluster.log()}")
        time.sleep(0.2)


async def kill_once(cluster: Cluster, bus: ZenohBus, process: str) -> tuple[float, float]:
    """Kill `process`; seconds until it is back, and until /health is all up again."""
    wait_running(cluster, process)
    old = cluster.kill(process)
    t0 = time.perf_counter()
    back = up = None
    while back is None or up is None:
        now = time.perf_counter() - t0
        if now > DEADLINE_S:
            raise SystemExit(f"{process} not back within {DEADLINE_S} s:\n{cluster.log()}")
        if back is None:
            if process == "router":  # a new process listening: the dying one may still accept for a moment
                back = now if cluster.info("router")["pid"] not in (0, old) and listening(cluster.router_port) else None
            else:
                with contextlib.suppress(Exception):  # this session is reconnecting, or the answer is partial
                    back = now if await instances(bus, process) - {str(old)} else None
        if up is None and back is not None:  # not before: /health may not have seen the kill yet
            up = time.perf_counter() - t0 if all_up(cluster) else None
        await asyncio.sleep(POLL_S)
    return back, up


async def run(kills: int) -> None:
    with tempfile.TemporaryDirectory() as tmp:
        cluster = Cluster(Path(tmp)).start()
        rows: dict[str, list[tuple[float, float]]] = {}
        try:
            cluster.wait_healthy(timeout_s=180)
            bus = await ZenohBus.connect("bench", [cluster.endpoint], 30, credentials=cluster.credentials)
            try:
                for process in ("router", *SERVICES):
                    rows[process] = [await kill_once(cluster, bus, process) for _ in range(kills)]
            finally:
                await bus.close()
        finally:
            cluster.stop()
    print(f"kill -9 -> back (its token from a new process; the router: listening) and -> /health all up, {kills} kills")
    print(f"{'process':<16}{'back p50':>10}{'back max':>10}{'all up p50':>12}{'all up max':>12}")
    for process, times in rows.items():
        back, up = [t[0] for t in times], [t[1] for t in times]
        print(
            f"{process:<16}{statistics.median(back):>9.2f}s{max(back):>9.2f}s"
            f"{statistics.median(up):>11.2f}s{max(up):>11.2f}s"
        )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--kills", type=int, default=5, help="kills of each process")
    args = ap.parse_args()
    asyncio.run(run(args.kills))


if __name__ == "__main__":
    main()
