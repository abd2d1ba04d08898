"""Scene perturbations (SceneSpec.perturb, sim.perturb) on the real MuJoCo model: each changes what it says and
nothing else, draws from the seed's own stream (the poses are those of the seed unperturbed), repeats exactly, and
the next episode without it is as modelled again."""

from __future__ import annotations

import math

import numpy as np
import pytest
from pydantic import ValidationError
from scipy.spatial.transform import Rotation

from shared.messages import Perturb
from sim import SimBrainstem
from sim import robot_model as rm
from sim.anomalies.placement import footprint

SCENE, SEED = "block_picking", 3


def frame(bs: SimBrainstem) -> np.ndarray:
    rgb, _ = bs.render()
    return rgb.astype(np.float64)


def poses(bs: SimBrainstem) -> dict[str, np.ndarray]:
    w = bs.world
    return {n: w.object_pos(n).copy() for n in w.objects}


def test_a_perturbation_out_of_range_or_unknown_is_refused_by_name() -> None:
    with pytest.raises(ValidationError, match="lighting"):
        Perturb(lighting=5.0)
    with pytest.raises(ValidationError, match="gravity"):
        Perturb.model_validate({"gravity": 2.0})
    with pytest.raises(ValidationError, match="table_rgb"):
        Perturb.model_validate({"table_rgb": [0.5, 1.5, 0.5]})


def test_lighting_dims_the_frame_and_the_next_episode_is_as_modelled(bs: SimBrainstem) -> None:
    bs.reset(SCENE, SEED)
    clean, where = frame(bs), poses(bs)
    bs.reset(SCENE, SEED, perturbation=Perturb(lighting=0.3))
    dim = frame(bs)
    assert dim.mean() < 0.6 * clean.mean()
    assert all(np.allclose(where[n], p) for n, p in poses(bs).items())  # the seed's poses, unperturbed
    bs.reset(SCENE, SEED)
    np.testing.assert_array_equal(frame(bs), clean)


def test_the_side_light_turns_about_the_vertical(bs: SimBrainstem) -> None:
    bs.reset(SCENE, SEED)
    m = bs.world.model
    pos, direction = m.light_pos[1].copy(), m.light_dir[1].copy()
    bs.reset(SCENE, SEED, perturbation=Perturb(light_azimuth_deg=90.0))
    turn = Rotation.from_euler("z", 90.0, degrees=True).as_matrix()
    np.testing.assert_allclose(m.light_dir[1], turn @ direction, atol=1e-9)
    assert m.light_pos[1][2] == pytest.approx(pos[2]) and not np.allclose(m.light_pos[1], pos)


def test_colours_move_within_the_jitter_from_the_seed_and_repeat(bs: SimBrainstem) -> None:
    bs.reset(SCENE, SEED)
    m, w = bs.world.model, bs.world
    g = w.obj_geom["red_block"]
    modelled, table = m.geom_rgba[g, :3].copy(), m.geom_rgba[w.table_geom, :3].copy()
    bs.reset(SCENE, SEED, perturbation=Perturb(colour_jitter=0.1, table_rgb=(0.3, 0.3, 0.35)))
    first = m.geom_rgba[g, :3].copy()
    assert 0 < np.abs(first - modelled).max() <= 0.1 + 1e-9
    np.testing.assert_allclose(m.geom_rgba[w.table_geom, :3], (0.3, 0.3, 0.35))
    assert set(bs.perturbed["colour_shift"]) == set(w.objects)  # type: ignore[arg-type]
    bs.reset(SCENE, SEED, perturbation=Perturb(colour_jitter=0.1))
    np.testing.assert_array_equal(m.geom_rgba[g, :3], first)  # the same draw
    np.testing.assert_array_equal(m.geom_rgba[w.table_geom, :3], table)  # the table as modelled again
    bs.reset(SCENE, SEED + 1, perturbation=Perturb(colour_jitter=0.1))
    assert not np.array_equal(m.geom_rgba[g, :3], first)  # another seed, another batch of paint


def test_friction_and_mass_scale_the_objects_only(bs: SimBrainstem) -> None:
    bs.reset(SCENE, SEED)
    m, w = bs.world.model, bs.world
    g, b = w.obj_geom["red_block"], w.obj_body["red_block"]
    friction, mass, table = m.geom_friction[g, 0], m.body_mass[b], m.geom_friction[w.table_geom, 0]
    weight0, inertia = m.body_invweight0[b].copy(), m.stat.meaninertia
    bs.reset(SCENE, SEED, perturbation=Perturb(friction_scale=0.5, mass_scale=2.0))
    assert m.geom_friction[g, 0] == pytest.approx(0.5 * friction)
    assert m.body_mass[b] == pytest.approx(2.0 * mass)
    assert m.body_subtreemass[b] == pytest.approx(2.0 * mass)  # what is derived from the masses follows them
    assert m.body_invweight0[b][0] == pytest.approx(weight0[0] / 2.0)
    assert m.geom_friction[w.table_geom, 0] == pytest.approx(table)
    bs.reset(SCENE, SEED)
    assert (m.geom_friction[g, 0], m.body_mass[b], m.body_subtreemass[b]) == (friction, mass, mass)
    np.testing.assert_array_equal(m.body_invweight0[b], weight0)  # as compiled, not computed anew
    assert m.stat.meaninertia == inertia


def test_the_reported_calibration_is_off_by_the_error_and_the_camera_is_not(bs: SimBrainstem) -> None:
    bs.reset(SCENE, SEED)
    true = bs.camera.calib
    clean = frame(bs)
    bs.reset(SCENE, SEED, perturbation=Perturb(camera_error_cm=2.0, camera_error_deg=1.5))
    _, pose = bs.camera.calibration()
    t = pose["translation"]
    assert math.dist((t["x"], t["y"], t["z"]), true.t) == pytest.approx(0.02)
    reported = bs.camera.reported
    angle = Rotation.from_matrix(reported.R @ true.R.T).magnitude()
    assert math.degrees(angle) == pytest.approx(1.5)
    np.testing.assert_array_equal(frame(bs), clean)  # the camera itself did not move
    bs.reset(SCENE, SEED)
    assert bs.camera.reported is bs.camera.calib


def test_distractors_stand_clear_among_the_scene_and_perception_sees_them_as_what_they_look_like(
    bs: SimBrainstem,
) -> None:
    bs.reset(SCENE, SEED)
    where, clean = poses(bs), sorted(o["name"] for o in bs.perceive())
    bs.reset(SCENE, SEED, perturbation=Perturb(distractors=4))
    placed = bs.perturbed["distractors"]
    assert isinstance(placed, dict) and sorted(placed) == [f"distractor_{i}" for i in range(1, 5)]
    w = bs.world
    for name in placed:
        bottom = w.object_bottom_z(name) - rm.TABLE_Z
        assert 0.0 <= bottom < 0.005 and name in w.objects, (name, bottom)  # on the table, a scene object now
        xy = w.object_pos(name)[:2]
        for other in where:
            gap = float(np.linalg.norm(xy - where[other][:2]))
            assert gap > footprint(w.objects[name]) + footprint(w.objects[other]), (name, other, gap)
    assert all(np.allclose(where[n], w.object_pos(n)) for n in where)  # the seed's poses, unperturbed
    seen = sorted(o["name"] for o in bs.perceive())
    assert seen == sorted([*clean, "toy", "can_1", "unknown_1", "unknown_2"]), seen  # twins named, others unknown
    again = dict(placed)
    bs.reset(SCENE, SEED, perturbation=Perturb(distractors=4))
    assert bs.perturbed["distractors"] == again  # repeats exactly
    bs.reset(SCENE, SEED)
    assert sorted(bs.world.objects) == sorted(where) and sorted(o["name"] for o in bs.perceive()) == clean


def test_a_scene_with_a_distractors_twin_is_given_none_of_it(bs: SimBrainstem) -> None:
    bs.reset("toy_storing", SEED, perturbation=Perturb(distractors=4))
    placed = bs.perturbed["distractors"]
    assert isinstance(placed, dict) and "distractor_1" not in placed and len(placed) == 3, placed  # its toy's twin
    with pytest.raises(ValidationError, match="distractors"):
        Perturb(distractors=5)


def test_size_scale_scales_the_objects_where_they_stood_and_the_referee_reads_the_scaled_sizes(
    bs: SimBrainstem,
) -> None:
    bs.reset("block_stacking", SEED)
    w = bs.world
    where = poses(bs)
    mass = {n: float(w.model.body_mass[w.obj_body[n]]) for n in w.free}
    bs.reset("block_stacking", SEED, perturbation=Perturb(size_scale=1.25))
    assert bs.perturbed["sized"] == sorted(w.free)
    for n in w.free:
        np.testing.assert_allclose(w.object_half(n), 1.25 * np.array(w.scene_objects[n].half_size))
        assert w.object_bottom_z(n) == pytest.approx(rm.TABLE_Z, abs=1e-6)  # its bottom where it stood
        np.testing.assert_allclose(w.object_pos(n)[:2], where[n][:2])
        assert w.model.body_mass[w.obj_body[n]] == pytest.approx(mass[n] * 1.25**3)
    w.step(500)  # one simulated second: standing still, not jumping out of the table
    for n in w.free:
        assert np.linalg.norm(w.object_pos(n)[:2] - where[n][:2]) < 1e-3 and w.object_speed(n) < 0.01
    # A scaled red block set on the scaled blue one is stacked to the referee.
    blue = w.object_pos("blue_block")
    w.set_free_pose("red_block", blue + np.array([0.0, 0.0, 2 * w.object_half("blue_block")[2] + 0.0005]))
    assert bs.scene.check(w).ok, bs.scene.check(w).reason
    bs.reset("block_stacking", SEED)
    np.testing.assert_allclose(w.object_half("red_block"), w.scene_objects["red_block"].half_size)


def test_size_scale_leaves_what_must_fit_as_it_is(bs: SimBrainstem) -> None:
    bs.reset("usb_plugging", SEED, perturbation=Perturb(size_scale=0.8))
    assert "usb_plug" not in bs.perturbed.get("sized", [])
    with pytest.raises(ValidationError, match="size_scale"):
        Perturb(size_scale=2.0)


def test_a_larger_red_block_is_still_the_red_block_not_a_button_without_its_housing(bs: SimBrainstem) -> None:
    """A 4.8 cm red cube's top is nearer the button cap's height than the red block's: the housing decides."""
    bs.reset("block_stacking", SEED, perturbation=Perturb(size_scale=1.2))
    assert sorted(o["name"] for o in bs.perceive()) == ["blue_block", "green_block", "red_block"]
    bs.reset("button_pressing", SEED)
    assert [o["name"] for o in bs.perceive()] == ["button"]
