"""Every registered scene: conformance (dm_control suite_test style), its SCRIPTS program over ten
seeds checked against ground truth, and determinism."""

from __future__ import annotations

import json
import re

import numpy as np
import pytest

from shared.tasks import REFERENCE
from sim import SimBrainstem, scene_names
from sim.fixtures import Container
from tests.sim.scripts import SCRIPTS
from tests.sim.util import run_program

SEEDS = range(10)


# ----- conformance: every registered scene ------------------------------------------------------
@pytest.mark.parametrize("scene", scene_names())
def test_scene_conformance(bs, scene: str) -> None:
    for seed in (0, 1, 7):
        info = bs.reset(scene, seed)
        json.dumps(info)
        assert info["name"] == scene and info["time_limit"] > 0
        names = [o["name"] for o in info["objects"]]
        assert len(names) == len(set(names)) and all(re.fullmatch(r"[a-z][a-z0-9_]*", n) for n in names)
        assert all(o.get("kind") and o.get("colour") for o in info["objects"])
        assert bs.success()["success"] is False, f"{scene} seed {seed} succeeds before anything happened"
        w = bs.world
        # Nothing overlaps at the start: no contact between two different scene entities.
        owner = {g: n for n, gs in w.obj_geoms.items() for g in gs}
        for g1, g2 in w.data.contact.geom[: w.data.ncon]:
            a, b = owner.get(int(g1)), owner.get(int(g2))
            assert a is None or b is None or a == b, f"{scene} seed {seed}: {a} overlaps {b}"
        # Settles: nothing moves much in 0.5 s of idle ticks, and every entity is perceivable.
        before = {n: np.array(o["position"]) for n, o in bs.state()["objects"].items()}
        for _ in range(25):
            bs.tick()
        for n, o in bs.state()["objects"].items():
            assert np.linalg.norm(np.array(o["position"]) - before[n]) < 0.003, f"{n} moved at rest"
        seen = {o["name"] for o in bs.perceive()}
        assert seen == set(names), f"not perceivable at the start: {set(names) - seen}"


def test_every_scene_has_a_script() -> None:
    assert set(REFERENCE) == set(scene_names())  # every scene has its task's reference program, and only they


# ----- ground truth, computed here from the simulator state (not from the scene's predicate) -----
def _inside(bs: SimBrainstem, item: str, box: str) -> bool:
    spec = bs.world.objects[box]
    assert isinstance(spec, Container)
    c = bs.world.object_pos(box)
    p = np.array(bs.state()["objects"][item]["position"])
    hx, hy = spec.inner_half
    return abs(p[0] - c[0]) < hx and abs(p[1] - c[1]) < hy and c[2] < p[2] < c[2] + spec.height


def _truth(bs: SimBrainstem, scene: str) -> bool:
    s = bs.state()
    pos = {n: np.array(o["position"]) for n, o in s["objects"].items()}
    if scene == "block_picking":
        return pos["red_block"][2] > 0.02 + 0.04 and s["holding"] == "red_block"
    if scene == "block_stacking":
        d = pos["red_block"] - pos["blue_block"]
        return np.linalg.norm(d[:2]) < 0.02 and abs(d[2] - 0.04) < 0.005 and s["holding"] is None
    if scene == "drawer_closing":
        return bs.world.joint_pos("drawer_joint") <= 0.05 * 0.15 and not bs.world.touching("drawer")
    if scene == "button_pressing":
        return bs.scene.max_depth >= 0.01 and -bs.world.joint_pos("button_joint") < 0.003
    if scene == "toy_storing":
        return _inside(bs, "toy", "storage_box") and s["holding"] is None
    if scene == "shoes_packing":
        return all(_inside(bs, n, "shoebox") for n in ("left_shoe", "right_shoe")) and s["holding"] is None
    if scene == "trash_sorting":
        return (
            all(_inside(bs, n, "recycling_bin") for n in ("can_1", "can_2"))
            and all(_inside(bs, n, "paper_bin") for n in ("paper_1", "paper_2"))
            and s["holding"] is None
        )
    if scene == "usb_plugging":
        # The plug's centre on the socket's axis, its bottom 8 mm below the housing top.
        port, plug = bs.world.objects["usb_port"], bs.world.objects["usb_plug"]
        local = bs.world.object_xmat("usb_port").T @ (pos["usb_plug"] - bs.world.object_pos("usb_port"))
        bottom = local[2] - plug.half_size[2]
        return np.hypot(local[0], local[1]) < 0.002 and bottom < port.height - 0.008 and s["holding"] is None
    if scene == "tea_pouring":
        # 16 of the 20 beads' centres inside the cup's inner box, the teapot's centre above its rim.
        cup, c = bs.world.objects["cup"], bs.world.object_pos("cup")
        d = bs.world.particle_positions("tea") - c
        inside = (np.abs(d[:, :2]) < cup.inner_half).all(axis=1) & (d[:, 2] > 0) & (d[:, 2] < cup.height)
        return int(inside.sum()) >= 16 and pos["teapot"][2] > c[2] + cup.height
    if scene == "pen_reorienting":
        # The pen's long axis (body x, from its quaternion) within 32° of vertical, its lower end inside the cup.
        w0, x, y, z = s["objects"]["pen"]["quat"]
        axis = np.array([1 - 2 * (y * y + z * z), 2 * (x * y + w0 * z), 2 * (x * z - w0 * y)])
        end = pos["pen"] - 0.07 * axis * np.sign(axis[2])
        cup = bs.world.objects["pen_holder"]
        local = bs.world.object_xmat("pen_holder").T @ (end - pos["pen_holder"])
        inside = bool(np.all(np.abs(local[:2]) < cup.inner_half)) and 0 < local[2] < cup.height
        return abs(axis[2]) > np.cos(np.radians(32)) and inside and s["holding"] is None
    raise AssertionError(f"no ground-truth check for {scene}")


def _start_truth(bs: SimBrainstem, scene: str) -> None:
    """The task is really undone at the start (the script has work to do)."""
    if scene == "drawer_closing":
        assert bs.world.joint_pos("drawer_joint") >= 0.06
    if scene == "button_pressing":
        assert abs(bs.world.joint_pos("button_joint")) < 1e-3
    assert not _truth(bs, scene)


@pytest.mark.parametrize("scene", sorted(SCRIPTS))
def test_script_succeeds_on_ten_seeds(bs, scene: str) -> None:
    wins, failures = 0, []
    for seed in SEEDS:
        bs.reset(scene, seed)
        _start_truth(bs, scene)
        outs = run_program(bs, SCRIPTS[scene])
        done = len(outs) == len(SCRIPTS[scene]) and outs[-1].status == "succeeded"
        truth = _truth(bs, scene)
        if done:
            # The predicate's verdict matches the ground truth read here.
            assert truth, f"{scene} seed {seed}: the referee says succeeded but the state says otherwise"
            assert outs[-1].data["success"] is True
            assert bs.world.time <= bs.scene.time_limit
            wins += 1
        else:
            failures.append((seed, outs[-1].name, outs[-1].reason))
    assert wins >= 8, f"{scene}: {wins}/10 ({failures})"
    assert wins == 10, f"{scene}: {wins}/10 ({failures})"


@pytest.mark.parametrize("scene", sorted(SCRIPTS))
def test_script_is_deterministic(bs, scene: str) -> None:
    finals = []
    for _ in range(2):
        bs.reset(scene, 3)
        run_program(bs, SCRIPTS[scene])
        finals.append((bs.world.data.qpos.copy(), bs.world.time))
    assert finals[0][1] == finals[1][1]
    assert np.array_equal(finals[0][0], finals[1][0])
