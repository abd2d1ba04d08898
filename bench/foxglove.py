"""What the 3-D (Foxglove) messages cost robot-sim: CPU time on the simulation thread and bytes, per simulated second.

For each scene, a SimEngine loads it and its reference program runs through the engine's own loop (skills,
physics, perception, the streams), its messages serialized as the bus would. The arm's frames, the perceived scene
and the truth as 3-D scenes are then timed alone (CPU time, their builders and serialization), and set against the
whole loop's CPU time per simulated second. Usage: python -m bench.foxglove [--scenes a,b] [--seed N]
"""

from __future__ import annotations

import argparse
import time
from collections import Counter

from services.robot_sim.engine import TRUTH_HZ, VIZ_HZ, RobotSimConfig, SimEngine
from shared import convert
from shared.messages import FoxgloveTime, Message, SceneSpec, SetupRequest
from shared.tasks import reference_program
from sim.scenes import get_scene, scene_names

REPEAT = 200
VIZ_KEYS = ("tf", "scene_3d", "truth_3d")


def _cpu_ms(fn: object, n: int = REPEAT) -> float:
    t = time.process_time()
    for _ in range(n):
        fn()  # type: ignore[operator]
    return (time.process_time() - t) / n * 1000


def run(scene: str, seed: int) -> dict[str, float]:
    sent: Counter[str] = Counter()

    def emit(key: str, msg: Message) -> None:
        sent[key.rsplit("/", 1)[-1]] += len(msg.to_bytes())

    config = RobotSimConfig(
        robot="ur5e-1", width=320, height=240, realtime=False, state_hz=50.0, camera_hz=5.0, scene_hz=20.0
    )
    engine = SimEngine(config, emit)
    try:
        engine.load("bench", SetupRequest(task_id="bench", scene=SceneSpec(name=scene, seed=seed)))
        engine.bs.camera  # the renderer is made outside the timing  # noqa: B018
        sim0, cpu0 = engine.bs.world.time, time.process_time()
        for skill, params in reference_program(scene, [o.name for o in get_scene(scene).objects]):
            # The brain's skill run in the same process, on the engine's controller: the engine publishes as it ticks.
            engine.bs.start_skill(skill, params)
            while engine.bs.active_skill is not None:
                engine.tick()
        sim_s = engine.bs.world.time - sim0
        loop_ms = (time.process_time() - cpu0) * 1000 / sim_s
        total = sum(sent.values())  # before the timings below, which send too
        viz_bytes = sum(sent[k] for k in VIZ_KEYS)
        objects = convert.perceived(engine.bs.perceive())

        def stamp() -> FoxgloveTime:
            return FoxgloveTime.from_seconds(time.time())

        frames_ms = _cpu_ms(engine._publish_frames)
        truth_ms = _cpu_ms(lambda: convert.truth_scene(engine.bs.world.shapes(), stamp()).to_bytes())
        scene_ms = _cpu_ms(lambda: convert.perceived_scene(objects, stamp()).to_bytes())
        viz_ms = (frames_ms + scene_ms) * VIZ_HZ + truth_ms * TRUTH_HZ
        return {
            "sim_s": sim_s,
            "loop_ms": loop_ms,
            "frames_ms": frames_ms,
            "scene_ms": scene_ms,
            "truth_ms": truth_ms,
            "viz_ms": viz_ms,
            "viz_kib": viz_bytes / sim_s / 1024,
            "viz_share": viz_bytes / total,
        }
    finally:
        engine.close()


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scenes", default="block_picking,trash_sorting,tea_pouring", help="comma-separated scenes")
    ap.add_argument("--seed", type=int, default=1)
    a = ap.parse_args(argv)
    scenes = [s for s in a.scenes.split(",") if s] or scene_names()
    print(f"3-D messages at {VIZ_HZ:g} Hz (frames, perceived scene) and {TRUTH_HZ:g} Hz (truth), per simulated second")
    head = (
        "scene",
        "sim s",
        "loop CPU ms",
        "tf ms",
        "scene_3d ms",
        "truth_3d ms",
        "3-D CPU ms",
        "share",
        "KiB",
        "bytes",
    )
    print("{:<15} {:>6} {:>12} {:>6} {:>12} {:>12} {:>11} {:>6} {:>6} {:>6}".format(*head))
    for scene in scenes:
        r = run(scene, a.seed)
        print(
            f"{scene:<15} {r['sim_s']:>6.1f} {r['loop_ms']:>12.0f} {r['frames_ms']:>6.2f} {r['scene_ms']:>12.2f} "
            f"{r['truth_ms']:>12.2f} {r['viz_ms']:>11.1f} {r['viz_ms'] / r['loop_ms']:>6.1%} {r['viz_kib']:>6.0f} "
            f"{r['viz_share']:>6.1%}"
        )
    print("(3-D CPU ms: per simulated second, out of the loop's; KiB and bytes: the 3-D messages' of all it sent)")


if __name__ == "__main__":
    main()
