"""Perception benchmark: `python -m bench.perception [--seeds N] [--scenes a,b]`.

For each registered scene and seed, both pipelines (the RGB-D one, the default, and the segmentation oracle) perceive
the scene's first frame on clean frames, under `sensor_noise` (its default parameters, five noisy frames per seed),
under the same noise after one clean frame (noise_after_clean: what the camera saw before carries names over)
under `temporary_occlusion` (the scene's focus object hidden by the plate) and with an `obstacle` (expected_collision:
an obstacle, no known object, set down beside the focus object), and under four of the benchmark's perturbations
(scene.perturb, docs/benchmarks.md): a lamp at 0.3 and at 1.5 times its light, a darker table than the known-objects
file says, and every object's colour moved by up to 0.1. Against the simulator's ground truth (this is the
referee's tool, so it may read it):
  error   the distance (mm) of each correctly reported object from its true reference point (p50, p95);
  missed  objects that are visible (at least MIN_VISIBLE pixels of them in the segmentation) but not reported;
  false   names reported for something that is not that object (more than FALSE_DISTANCE from it: another object,
          a look-alike's place) or for an object that is not in view at all;
  unknown what is visible and in no known object's model (an obstacle, the occluding plate), found as an unknown_<n>
          within FALSE_DISTANCE of it, over how many there were;
  false unknown  an unknown_<n> reported where no such thing is;
  cpu ms  the pipeline's CPU time per frame (render and perception), this process.
The reference point follows each object's `locate` mode, as perceive() reports it: a free object's centre, a
container's rim centre, a button's or port's top-face centre, a drawer handle's centre.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from shared import known_objects
from shared.messages import Perturb
from sim.brainstem import SimBrainstem  # sim/__init__ sets MUJOCO_GL=egl unless it is set
from sim.errors import InjectionRefused
from sim.fixtures import Button, Container, Drawer, Port
from sim.robot_model import OCCLUDER, TABLE_Z
from sim.world import World

MIN_VISIBLE = 20  # pixels of an object in the segmentation for it to count as visible
FALSE_DISTANCE = 0.05  # m: a reported position this far from the named object is not that object
NOISY_FRAMES = 5
# "noise_after_clean": one clean frame first (not scored), as when the noise starts after the objects were seen.
PERTURBED = {
    "light_x0.3": Perturb(lighting=0.3),
    "light_x1.5": Perturb(lighting=1.5),
    "dark_table": Perturb(table_rgb=(0.35, 0.3, 0.28)),
    "colour_jitter_0.1": Perturb(colour_jitter=0.1),
}
CONDITIONS = ("clean", "sensor_noise", "noise_after_clean", "temporary_occlusion", "obstacle", *PERTURBED)
KNOWN = set(known_objects.load().names())


def reference_point(w: World, name: str) -> np.ndarray:
    """Where perceive() should put the object, from ground truth."""
    spec, p = w.objects[name], w.object_pos(name)
    if isinstance(spec, Drawer):
        return w.data.geom_xpos[w.model.geom(spec.anchor_geom).id].copy()
    if isinstance(spec, Container | Port):
        return p + w.object_xmat(name) @ np.array([0.0, 0.0, spec.height])
    if isinstance(spec, Button):
        g = w.model.geom(f"{name}_geom").id
        return w.data.geom_xpos[g] + np.array([0.0, 0.0, spec.CAP_HALF])
    return p


def visible(bs: SimBrainstem) -> set[str]:
    index = bs.camera.object_index_image()
    names = bs.camera.obj_names
    counts = np.bincount(index[index >= 0], minlength=len(names))
    return {n for i, n in enumerate(names) if counts[i] >= MIN_VISIBLE and n in bs.world.objects}


def score(bs: SimBrainstem, seen: list[dict], tally: dict) -> None:
    w = bs.world
    truth_visible = visible(bs)
    index = bs.camera.object_index_image()
    reported = {o["name"]: o for o in seen}
    strangers = {n for n in truth_visible if n not in KNOWN}  # what no known object's model describes
    truth_visible -= strangers
    tally["objects"] += len(truth_visible)
    tally["missed"] += len(truth_visible - set(reported))
    unknowns = [np.array(o["position"]) for n, o in reported.items() if n.startswith("unknown_")]
    places = [w.object_pos(n)[:2] for n in strangers]
    plate = w.data.xpos[w.model.body(OCCLUDER).id]
    if plate[2] > TABLE_Z:  # the occluding plate is in view: something no known object's model describes
        places.append(plate[:2])
    tally["strangers"] += len(places)
    for xy in places:
        near = [i for i, u in enumerate(unknowns) if np.linalg.norm(u[:2] - xy) < FALSE_DISTANCE]
        if near:
            tally["found"] += 1
            unknowns.pop(near[0])
    tally["false_unknown"] += len(unknowns)
    for name, o in reported.items():
        if name.startswith("unknown_"):
            continue
        if name not in w.objects:
            tally["false"] += 1
            continue
        err = float(np.linalg.norm(np.array(o["position"]) - reference_point(w, name)))
        in_view = name in truth_visible or bool((index == bs.camera.obj_names.index(name)).any())
        if err > FALSE_DISTANCE or not in_view:
            tally["false"] += 1
        else:
            tally["errors"].append(1000 * err)


def run(scenes: list[str], seeds: int) -> dict:
    results: dict = {}
    for mode in ("rgbd", "oracle"):
        bs = SimBrainstem(perception=mode)
        for scene in scenes:
            for cond in CONDITIONS:
                tally = results.setdefault((scene, mode, cond), _tally())
                t0 = time.process_time()
                frames = 0
                for seed in range(seeds):
                    bs.reset(scene, seed, perturbation=PERTURBED.get(cond))
                    if cond == "noise_after_clean":
                        bs.perceive()
                    if cond != "clean" and cond not in PERTURBED:
                        kind = {"noise_after_clean": "sensor_noise", "obstacle": "expected_collision"}.get(cond, cond)
                        try:
                            bs.inject_now(kind)
                        except InjectionRefused:
                            continue  # it does not fit the scene (nowhere beside its objects to set one down)
                        for _ in range(25 if cond == "obstacle" else 0):
                            bs.tick()  # the obstacle settles
                    for _ in range(NOISY_FRAMES if "noise" in cond else 1):
                        score(bs, bs.perceive(), tally)
                        frames += 1
                tally["ms"] = 1000 * (time.process_time() - t0) / max(frames, 1)
        bs.close()
    return results


def _tally() -> dict:
    return {"objects": 0, "missed": 0, "false": 0, "errors": [], "strangers": 0, "found": 0, "false_unknown": 0}


def _fmt(xs: list[float], q: float) -> str:
    return f"{np.percentile(xs, q):.1f}" if xs else "-"


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seeds", type=int, default=5)
    ap.add_argument("--scenes", default="", help="comma-separated scene names (default: all)")
    a = ap.parse_args(argv)
    bs = SimBrainstem()
    scenes = [s for s in a.scenes.split(",") if s] or bs.scenes
    bs.close()
    results = run(scenes, a.seeds)
    print(f"seeds 0-{a.seeds - 1}; error: mm from the true reference point; missed / false: counts over all frames")
    head = (
        "scene",
        "condition",
        "pipeline",
        "visible",
        "p50 mm",
        "p95 mm",
        "missed",
        "false",
        "unknown",
        "f.unk",
        "cpu ms",
    )
    row = "{:<16} {:<20} {:<7} {:>7} {:>7} {:>7} {:>6} {:>6} {:>7} {:>5} {:>6}"
    print(row.format(*head))
    totals: dict = {}
    for scene in scenes:
        for cond in CONDITIONS:
            for mode in ("rgbd", "oracle"):
                t = results[(scene, mode, cond)]
                tot = totals.setdefault((cond, mode), _tally() | {"ms": []})
                for k in ("objects", "missed", "false", "strangers", "found", "false_unknown"):
                    tot[k] += t[k]
                tot["errors"] += t["errors"]
                tot["ms"].append(t["ms"])
                print(_row(row, scene, cond, mode, t, t["ms"]))
    print()
    for (cond, mode), t in totals.items():
        print(_row(row, "ALL", cond, mode, t, float(np.median(t["ms"]))))


def _row(row: str, scene: str, cond: str, mode: str, t: dict, ms: float) -> str:
    e = t["errors"]
    unknown = f"{t['found']}/{t['strangers']}"
    return row.format(
        scene,
        cond,
        mode,
        t["objects"],
        _fmt(e, 50),
        _fmt(e, 95),
        t["missed"],
        t["false"],
        unknown,
        t["false_unknown"],
        f"{ms:.0f}",
    )


if __name__ == "__main__":
    main()
