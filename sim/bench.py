"""Benchmark: `python -m sim.bench [--scenes a,b] [--seed N]`.

For each registered scene it runs that task's reference program (shared.tasks) twice from the same seed:
  1. without the camera: physics steps per second (time spent in mj_step only) and the control
     loop's real-time factor (skills + IK + physics);
  2. the whole loop a robot service runs: physics + control, perception at 20 Hz and an RGB-D
     frame at --rgbd-hz (default 10; the perception tick that coincides with a frame reuses it;
     0: none, as bench.tables runs the cluster, FB_SIM_CAMERA_HZ=0).
Real-time factor = simulated seconds / wall-clock seconds (above 1: faster than real time). CPU per simulated
second: the process's CPU time (every thread's, the software renderer's included) over the simulated time, which
a busy machine stretches less than the wall clock.
"""

from __future__ import annotations

import argparse
import time

from shared.tasks import reference_program
from sim.brainstem import SimBrainstem  # sim/__init__ sets MUJOCO_GL=egl unless it is set
from sim.scenes import get_scene

PERCEIVE_HZ = 20.0


def _run(bs: SimBrainstem, scene: str, seed: int, camera: bool, rgbd_hz: float) -> dict:
    bs.reset(scene, seed)
    w = bs.world
    step0 = w.step
    physics = [0.0, 0]

    def timed_step(n: int) -> None:
        t = time.perf_counter()
        step0(n)
        physics[0] += time.perf_counter() - t
        physics[1] += n

    w.step = timed_step  # type: ignore[method-assign]
    next_perceive = next_render = 0.0
    n_perceive = n_render = 0
    t_perceive = t_render = 0.0
    ok = True
    t0, c0 = time.perf_counter(), time.process_time()
    try:
        for name, params in reference_program(scene, [o.name for o in get_scene(scene).objects]):
            bs.start_skill(name, params)
            out = None
            while out is None:
                out = bs.tick()
                if not camera:
                    continue
                frames = None
                if rgbd_hz > 0 and w.time >= next_render - 1e-9:
                    t = time.perf_counter()
                    frames = bs.render()
                    t_render += time.perf_counter() - t
                    n_render += 1
                    next_render += 1.0 / rgbd_hz
                if w.time >= next_perceive - 1e-9:
                    t = time.perf_counter()
                    bs.perceive(frames)
                    t_perceive += time.perf_counter() - t
                    n_perceive += 1
                    next_perceive += 1.0 / PERCEIVE_HZ
            if out.status != "succeeded":
                ok = False
                break
        ok = ok and bs.judge().success  # the referee, as after a task: the predicate held for its duration
    finally:
        del w.step  # back to the method
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    return {
        "cpu_per_sim_s": cpu / w.time,
        "sim_s": w.time,
        "wall_s": wall,
        "rtf": w.time / wall,
        "steps_per_s": physics[1] / physics[0] if physics[0] else 0.0,
        "perceive_ms": 1000 * t_perceive / max(n_perceive, 1),
        "render_ms": 1000 * t_render / max(n_render, 1),
        "ok": ok,
    }


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scenes", default="", help="comma-separated scene names (default: all)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--width", type=int, default=320)
    ap.add_argument("--height", type=int, default=240)
    ap.add_argument("--rgbd-hz", type=float, default=10.0, help="RGB-D frames per simulated second; 0: none")
    a = ap.parse_args(argv)
    bs = SimBrainstem(a.width, a.height)
    scenes = [s for s in a.scenes.split(",") if s] or bs.scenes
    print(f"{a.width}x{a.height}, perception {PERCEIVE_HZ:g} Hz, RGB-D {a.rgbd_hz:g} Hz, seed {a.seed}")
    head = (
        "scene", "sim s", "physics steps/s", "RTF no camera", "RTF full loop", "CPU s/sim s", "perceive ms", "RGB-D ms",
        "ok",
    )  # fmt: skip
    print("{:<16} {:>6} {:>16} {:>14} {:>14} {:>12} {:>12} {:>9} {:>4}".format(*head))
    for scene in scenes:
        bs.reset(scene, a.seed)
        bs.render()  # the renderer is created once per scene, outside the timing
        bare = _run(bs, scene, a.seed, camera=False, rgbd_hz=a.rgbd_hz)
        full = _run(bs, scene, a.seed, camera=True, rgbd_hz=a.rgbd_hz)
        print(
            f"{scene:<16} {bare['sim_s']:>6.1f} {bare['steps_per_s']:>16,.0f} {bare['rtf']:>14.1f} "
            f"{full['rtf']:>14.1f} {full['cpu_per_sim_s']:>12.2f} {full['perceive_ms']:>12.1f} "
            f"{full['render_ms']:>9.1f} "
            f"{'yes' if bare['ok'] and full['ok'] else 'NO':>4}"
        )
    bs.close()


if __name__ == "__main__":
    main()
