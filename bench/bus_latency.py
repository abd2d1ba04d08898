"""Bus latency robot-sim -> executor: RobotState samples from one process to another through the router.

Prints p50 / p99 / max of (receive time - the attachment's source timestamp) at 50 Hz (the state rate)
and at 1 kHz, each through a real Zenoh router on loopback and the project's asyncio bridge.
Usage: python -m bench.bus_latency [--seconds 5]
"""

from __future__ import annotations

import argparse
import asyncio
import os
import statistics
import sys
import time

from services.cluster import REPO, router
from shared.bus import Envelope, ZenohBus, keys
from shared.messages import RobotState


def sample_state(i: int) -> RobotState:
    return RobotState(
        robot="bench",
        sim_time=i * 0.02,
        joints=[0.1 * j for j in range(6)],
        gripper=0.08,
        tcp=(0.1, 0.5, 0.3),
    )


async def publisher(endpoint: str, rate_hz: float, seconds: float) -> None:
    bus = await ZenohBus.connect("robot-sim", [endpoint], 20)
    await asyncio.sleep(1.0)  # the subscriber's interest reaches the router first
    key, period = keys.robot_state("bench"), 1.0 / rate_hz
    t0 = time.perf_counter()
    for i in range(int(rate_hz * seconds)):
        await bus.publish(key, sample_state(i))
        await asyncio.sleep(max(0.0, t0 + (i + 1) * period - time.perf_counter()))
    await asyncio.sleep(0.5)
    await bus.close()


async def measure(endpoint: str, rate_hz: float, seconds: float) -> tuple[list[float], list[float]]:
    bus = await ZenohBus.connect("executor", [endpoint], 20)
    lat: list[float] = []
    lat_callback: list[float] = []

    def on_state(env: Envelope) -> None:
        env.decode(RobotState)  # what the executor does with it
        assert env.meta is not None
        lat.append((time.time_ns() - env.meta.ts_ns) / 1e6)
        lat_callback.append((env.received_ns - env.meta.ts_ns) / 1e6)

    bus.subscribe(keys.robot_state("bench"), on_state)
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    proc = await asyncio.create_subprocess_exec(
        sys.executable,
        "-m",
        "bench.bus_latency",
        "--publish",
        endpoint,
        "--rate",
        str(rate_hz),
        "--seconds",
        str(seconds),
        env=env,
        cwd=REPO,
    )
    await proc.wait()
    await bus.close()
    return lat, lat_callback


def report(name: str, lat: list[float], expected: int) -> None:
    lat.sort()
    p = lambda q: lat[min(len(lat) - 1, int(q * len(lat)))]  # noqa: E731
    print(
        f"{name:>36}: {len(lat)}/{expected} received, p50 {statistics.median(lat):.3f} ms, "
        f"p99 {p(0.99):.3f} ms, max {lat[-1]:.3f} ms"
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--seconds", type=float, default=5.0)
    ap.add_argument("--publish", help=argparse.SUPPRESS)
    ap.add_argument("--rate", type=float, default=50.0, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.publish:
        asyncio.run(publisher(args.publish, args.rate, args.seconds))
        return
    with router() as endpoint:
        print(f"bus latency robot-sim -> executor, RobotState through a router on loopback ({args.seconds:.0f} s each)")
        for rate in (50.0, 1000.0):
            lat, lat_callback = asyncio.run(measure(endpoint, rate, args.seconds))
            report(f"{rate:.0f} Hz, in the executor's handler", lat, int(rate * args.seconds))
            report(f"{rate:.0f} Hz, in Zenoh's callback", lat_callback, int(rate * args.seconds))


if __name__ == "__main__":
    main()
