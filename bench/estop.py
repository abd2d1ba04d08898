"""E-stop latency: an EStop published mid-motion until the arm is stopped, in control ticks and wall milliseconds.

Starts a router and robot-sim (`python -m services.robot_sim`, real time unless --fast, camera and perception on)
and drives it from this process over the bus, as an operator's e-stop reaches it. Each try sends the arm across
the workspace (a joint move to the far side), waits until some joint is faster than --moving rad/s, lets a random
0 to --spread further states pass (so the stop lands anywhere from the acceleration to the cruise), publishes
the e-stop, and releases it once the arm is still. The arm is judged from the RobotState stream robot-sim
publishes (every control tick at the default 50 Hz): "engaged" is the first state that reports the e-stop,
"stopped" the first that reports it with every joint slower than --still rad/s.

Figures (p50 / p99 / max over the tries):
- ticks to engage: from the last state received before the publish to the first engaged one (the bus both ways
  and the hand-over to the simulation thread, counted in the simulation's control ticks of 20 ms);
- ticks to stop: from the last state before the publish to the first stopped one (the brake included);
- wall ms to engage, to stop: from the publish to the arrival of that state here.
Usage: python -m bench.estop [--tries 100] [--fast]
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import os
import random
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass

import numpy as np

from services.cluster import REPO, router
from shared.arm.kinematics import IKSolver
from shared.arm.poses import down_rotation
from shared.bus import Envelope, ZenohBus, keys
from shared.messages import ArmGoal, ArmResult, EStop, MoveJ, RobotState
from sim.brainstem import CONTROL_DT

ROBOT = "ur5e-1"
FAR = ((0.45, 0.3, 0.35), (-0.4, 0.3, 0.35))  # the two ends of a long move (tcp, m): ~2.4 s of motion
WAIT_S = 60.0  # anything a try waits for: generous, the machine may be loaded


@dataclass
class Try:
    speed_at_stop: float  # rad/s, the fastest joint in the last state before the publish
    ticks_engaged: float
    ticks_stopped: float
    ms_engaged: float
    ms_stopped: float


class Watch:
    """The robot's states and results as they arrive; waits are on their arrival, never on a sleep."""

    def __init__(self, bus: ZenohBus) -> None:
        self.states: list[tuple[int, RobotState]] = []  # (received ns, state)
        self.results: dict[str, ArmResult] = {}
        self._arrived = asyncio.Event()
        bus.subscribe(keys.robot_state(ROBOT), self._state)
        bus.subscribe(keys.arm_result(ROBOT), self._result)

    def _state(self, env: Envelope) -> None:
        self.states.append((env.received_ns, env.decode(RobotState)))
        self._arrived.set()

    def _result(self, env: Envelope) -> None:
        r = env.decode(ArmResult)
        self.results[r.goal_id] = r
        self._arrived.set()

    async def until(self, cond: Callable[[], object], what: str) -> None:
        deadline = time.monotonic() + WAIT_S
        while not cond():
            self._arrived.clear()
            left = deadline - time.monotonic()
            if left <= 0:
                raise RuntimeError(f"{what}: not within {WAIT_S:.0f} s")
            with contextlib.suppress(TimeoutError):
                await asyncio.wait_for(self._arrived.wait(), left)

    def first(self, since: int, cond: Callable[[RobotState], bool]) -> tuple[int, RobotState] | None:
        return next(((ns, s) for ns, s in self.states[since:] if cond(s)), None)


def speed(s: RobotState) -> float:
    return max((abs(v) for v in s.velocities or [0.0]), default=0.0)


def far_end(s: RobotState) -> tuple[float, float, float]:
    """The end of the long move farther from where the tool is now."""
    return max(FAR, key=lambda p: sum((a - b) ** 2 for a, b in zip(p, s.tcp, strict=True)))


async def one_try(bus: ZenohBus, watch: Watch, i: int, args: argparse.Namespace, rng: random.Random) -> Try:
    goal = f"bench-{i}"
    now = watch.states[-1][1]
    ik = IKSolver().solve(np.array(now.joints), np.array(far_end(now)), down_rotation(0.0))
    if not ik.ok:
        raise RuntimeError(f"the far end {far_end(now)} is out of reach")
    move = MoveJ(q=tuple(float(v) for v in ik.q))
    await bus.publish(keys.arm_goal(ROBOT), ArmGoal(goal_id=goal, primitive=move))
    mark = len(watch.states)
    await watch.until(
        lambda: watch.first(mark, lambda s: s.skill == "moveJ" and speed(s) > args.moving) or goal in watch.results,
        "the arm in mid-motion",
    )
    if goal in watch.results:
        raise RuntimeError(f"the move ended before it was fast: {watch.results[goal]}")
    extra = len(watch.states) + rng.randint(0, args.spread)
    await watch.until(lambda: len(watch.states) >= extra or goal in watch.results, "a few more states")
    before = watch.states[-1][1]
    mark = len(watch.states)
    t0 = time.time_ns()
    await bus.publish(keys.robot_estop(ROBOT), EStop(engaged=True, reason=goal))
    stopped = lambda s: s.estop == goal and speed(s) < args.still  # noqa: E731
    await watch.until(lambda: watch.first(mark, stopped), "the arm stopped")
    engaged = watch.first(mark, lambda s: s.estop == goal)
    still = watch.first(mark, stopped)
    assert engaged is not None and still is not None
    await watch.until(lambda: goal in watch.results, "the halted move's result")
    await bus.publish(keys.robot_estop(ROBOT), EStop(engaged=False))
    mark = len(watch.states)
    await watch.until(lambda: watch.first(mark, lambda s: s.estop is None), "the release")
    return Try(
        speed_at_stop=speed(before),
        ticks_engaged=(engaged[1].sim_time - before.sim_time) / CONTROL_DT,
        ticks_stopped=(still[1].sim_time - before.sim_time) / CONTROL_DT,
        ms_engaged=(engaged[0] - t0) / 1e6,
        ms_stopped=(still[0] - t0) / 1e6,
    )


@contextlib.contextmanager
def robot_sim(endpoint: str, realtime: bool) -> Iterator[subprocess.Popen[bytes]]:
    env = {
        **os.environ,
        "PYTHONPATH": str(REPO),
        "FB_ZENOH_CONNECT": endpoint,
        "FB_ROBOT_ID": ROBOT,
        "FB_SIM_REALTIME": "1" if realtime else "0",
        "FB_LOG_LEVEL": "ERROR",  # every e-stop is a warning
        "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl"),
    }
    proc = subprocess.Popen([sys.executable, "-m", "services.robot_sim"], cwd=REPO, env=env)
    try:
        yield proc
    finally:
        proc.terminate()
        try:
            proc.wait(timeout=20)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(timeout=5)


async def measure(endpoint: str, args: argparse.Namespace) -> list[Try]:
    bus = await ZenohBus.connect("gateway", [endpoint], 20)  # the operator's e-stop comes from the gateway
    try:
        watch = Watch(bus)
        await watch.until(lambda: watch.states, "robot-sim's first state")
        rng = random.Random(args.seed)
        tries = []
        for i in range(args.tries):
            tries.append(await one_try(bus, watch, i, args, rng))
        return tries
    finally:
        await bus.close()


def report(name: str, values: list[float], unit: str) -> None:
    v = sorted(values)
    p = lambda q: v[min(len(v) - 1, int(q * len(v)))]  # noqa: E731
    print(f"{name:>18}: p50 {p(0.5):6.1f} {unit}, p99 {p(0.99):6.1f} {unit}, max {v[-1]:6.1f} {unit}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--tries", type=int, default=100)
    ap.add_argument("--fast", action="store_true", help="FB_SIM_REALTIME=0: physics as fast as possible")
    ap.add_argument("--moving", type=float, default=0.3, help="rad/s: some joint this fast is mid-motion")
    ap.add_argument("--still", type=float, default=0.05, help="rad/s: every joint slower is stopped")
    ap.add_argument("--spread", type=int, default=30, help="up to this many states more before the e-stop")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    load0 = os.getloadavg()
    with router() as endpoint, robot_sim(endpoint, not args.fast):
        tries = asyncio.run(measure(endpoint, args))
    load1 = os.getloadavg()
    mode = "as fast as possible" if args.fast else "real time"
    print(
        f"e-stop -> arm stopped, {len(tries)} tries, robot-sim in {mode}; control tick {CONTROL_DT * 1000:.0f} ms "
        f"(simulated); stopped: every joint under {args.still} rad/s in the RobotState robot-sim publishes"
    )
    print(
        f"  e-stop published at joint speeds {min(t.speed_at_stop for t in tries):.2f} to "
        f"{max(t.speed_at_stop for t in tries):.2f} rad/s"
    )
    report("ticks to engage", [t.ticks_engaged for t in tries], "ticks")
    report("ticks to stop", [t.ticks_stopped for t in tries], "ticks")
    report("wall to engage", [t.ms_engaged for t in tries], "ms")
    report("wall to stop", [t.ms_stopped for t in tries], "ms")
    print(
        f"  load average (1, 5, 15 min): before {load0[0]:.2f} {load0[1]:.2f} {load0[2]:.2f}, "
        f"after {load1[0]:.2f} {load1[1]:.2f} {load1[2]:.2f}; {os.cpu_count()} CPUs"
    )


if __name__ == "__main__":
    main()
