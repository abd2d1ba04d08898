"""Perturbations of a scene (SceneSpec.perturb): what the benchmark varies to find where the brain breaks.

Applied at each reset, after the seed's poses are drawn, to the model the scene's world compiled once: the lights,
the objects' colours, friction and masses, the table's colour, and the calibration the camera reports (the camera
itself stays where it is). Every field left out is as modelled, and the next reset restores what this one changed.
Random parts come from a stream of the seed's own (PERTURB_STREAM), so a perturbed episode has the poses of the same
seed unperturbed, and repeats exactly.
"""

from __future__ import annotations

import dataclasses
import math
from typing import TYPE_CHECKING

import mujoco
import numpy as np
from scipy.spatial.transform import Rotation

from sim import robot_model as rm
from sim.anomalies.placement import centre, find_spot, footprint
from sim.scenes.base import yaw_quat

if TYPE_CHECKING:
    from services.perception.calibration import Calibration
    from shared.messages import Perturb
    from sim.world import World

# The model's arrays a perturbation changes, those mj_setConst derives from the masses among them: World keeps them
# as compiled and restores them at each reset (World.model_defaults). The statistics mj_setConst recomputes too.
MODEL_FIELDS = (
    "light_diffuse",
    "light_specular",
    "light_pos",
    "light_dir",
    "geom_rgba",
    "geom_friction",
    "geom_pos",
    "geom_rbound",
    "geom_aabb",
    "body_mass",
    "body_inertia",
    "body_ipos",
    "body_subtreemass",
    "body_invweight0",
    "dof_invweight0",
    "tendon_invweight0",
    "actuator_acc0",
)
STAT = ("meaninertia", "meanmass", "meansize", "extent", "center")
PERTURB_STREAM = 0x9E7  # the seed's second stream: [seed, PERTURB_STREAM]
FIXED_SIZE = ("usb_plug", "teapot")  # kinds of object size_scale leaves as they are: a fixture or a load must fit
SIDE_LIGHT = 1  # the model's second light (robot_model.build_mjcf): the one that comes from a side


class Defaults:
    """What a perturbation changes outside the model's arrays (World.model_defaults restores those, MODEL_FIELDS):
    the headlight and the model's statistics, as compiled, restored before each episode."""

    def __init__(self, m: mujoco.MjModel) -> None:
        self.head_diffuse = m.vis.headlight.diffuse.copy()
        self.head_ambient = m.vis.headlight.ambient.copy()
        self.stat = {f: np.copy(getattr(m.stat, f)) for f in STAT}

    def restore(self, m: mujoco.MjModel) -> None:
        m.vis.headlight.diffuse[:] = self.head_diffuse
        m.vis.headlight.ambient[:] = self.head_ambient
        for f, v in self.stat.items():
            if v.ndim:
                getattr(m.stat, f)[:] = v
            else:
                setattr(m.stat, f, float(v))


def set_constants(m: mujoco.MjModel) -> None:
    """The model's constants derived from its masses (subtree masses, the inverse weights the constraint solver
    scales its softness by) computed anew, on a scratch MjData (mj_setConst poses it at qpos0). Without it a heavier
    object held by the weld went unstable (NaN accelerations) and sank into the table."""
    mujoco.mj_setConst(m, mujoco.MjData(m))


def apply(world: World, p: Perturb | None, seed: int) -> dict[str, object]:
    """Perturb the world's model for this episode (after Defaults.restore); what was drawn, for the record."""
    if p is None:
        return {}
    m = world.model
    rng = np.random.default_rng([int(seed), PERTURB_STREAM])
    drawn: dict[str, object] = {}
    if p.lighting is not None:
        m.light_diffuse[:] *= p.lighting
        m.light_specular[:] *= p.lighting
        m.vis.headlight.diffuse[:] *= p.lighting
        m.vis.headlight.ambient[:] *= p.lighting
    if p.light_azimuth_deg is not None and m.nlight > SIDE_LIGHT:
        turn = Rotation.from_euler("z", p.light_azimuth_deg, degrees=True).as_matrix()
        centre = m.geom_pos[world.table_geom] * np.array([1.0, 1.0, 0.0])  # about the vertical through the table
        m.light_pos[SIDE_LIGHT] = centre + turn @ (m.light_pos[SIDE_LIGHT] - centre)
        m.light_dir[SIDE_LIGHT] = turn @ m.light_dir[SIDE_LIGHT]
    objects = sorted(world.objects)  # the scene's entities, in a fixed order: the draws repeat
    if p.colour_jitter:
        shifts = {}
        for name in objects:
            shift = rng.uniform(-p.colour_jitter, p.colour_jitter, 3)
            for g in sorted(world.obj_geoms[name]):
                m.geom_rgba[g, :3] = np.clip(m.geom_rgba[g, :3] + shift, 0.0, 1.0)
            shifts[name] = [round(float(v), 4) for v in shift]
        drawn["colour_shift"] = shifts
    if p.table_rgb is not None:
        m.geom_rgba[world.table_geom, :3] = p.table_rgb
    if p.size_scale is not None and p.size_scale != 1.0:
        drawn["sized"] = scale_sizes(world, p.size_scale)
    if p.friction_scale is not None:
        for name in objects:
            for g in world.obj_geoms[name]:
                m.geom_friction[g, 0] *= p.friction_scale
    if p.lighting is not None or p.light_azimuth_deg is not None:
        mujoco.mj_forward(m, world.data)  # the lights' world positions, for a frame before the first step
    if p.mass_scale is not None:
        for name in world.free:
            b = world.obj_body[name]
            m.body_mass[b] *= p.mass_scale
            m.body_inertia[b] *= p.mass_scale
    if p.mass_scale is not None or "sized" in drawn:
        set_constants(m)
    if p.distractors:  # last, from a stream of their own: the other axes' draws do not move with them
        drawn["distractors"] = place_distractors(
            world, p.distractors, np.random.default_rng([int(seed), PERTURB_STREAM, 2])
        )
    return drawn


def scale_sizes(world: World, s: float) -> list[str]:
    """Each free object of the scene `s` times its size, in every dimension, at the same density (its mass s³
    times, its inertia s⁵), its bottom where it stood. The objects a fixture or a load must fit keep theirs
    (FIXED_SIZE: the USB plug and its port, the teapot and its beads). The world's spec of each (World.objects) is
    the scaled one for the episode: the referee and the simulator's geometry read it. Which were scaled."""
    m, d = world.model, world.data
    scaled = []
    for name in sorted(world.free):
        spec = world.objects[name]
        if not isinstance(spec, rm.ObjectSpec) or spec.kind in FIXED_SIZE:
            continue
        for g in world.obj_geoms[name]:
            m.geom_size[g] *= s
            m.geom_pos[g] *= s
            m.geom_rbound[g] *= s
            m.geom_aabb[g] *= s
        b = world.obj_body[name]
        m.body_mass[b] *= s**3
        m.body_inertia[b] *= s**5
        m.body_ipos[b] *= s
        parts = tuple((t, tuple(v * s for v in size), _times(pos, s)) for t, size, pos in spec.parts)
        world.objects[name] = dataclasses.replace(
            spec, half_size=_times(spec.half_size, s), mass=spec.mass * s**3, parts=parts
        )
        d.qpos[world.obj_qadr[name] + 2] += (s - 1.0) * spec.half_size[2]  # resting: its bottom stays
        scaled.append(name)
    mujoco.mj_forward(m, d)
    return scaled


def _times(v: tuple[float, float, float], s: float) -> tuple[float, float, float]:
    return (v[0] * s, v[1] * s, v[2] * s)


def place_distractors(world: World, n: int, rng: np.random.Generator) -> dict[str, list[float]]:
    """Put `n` of the distractors (robot_model.DISTRACTORS) on the table, each clear of everything there and
    2-15 cm beside one of the scene's entities (so among them, in the camera's view); a distractor whose twin is in
    the scene is left out. Where each went (x, y), for the record; fewer than `n` where the table has no room."""
    twins = rm.DISTRACTOR_TWINS
    allowed = [d for d in rm.DISTRACTORS if twins.get(d.name) not in world.scene_objects]
    chosen = [allowed[i] for i in sorted(rng.choice(len(allowed), size=min(n, len(allowed)), replace=False))]
    anchors = sorted(world.scene_objects)
    placed: dict[str, list[float]] = {}
    for spec in chosen:
        for _ in range(20):
            anchor = anchors[int(rng.integers(len(anchors)))]
            r = footprint(spec)
            dist = footprint(world.objects[anchor]) + r + float(rng.uniform(0.02, 0.15))  # beside it, up to 15 cm off
            xy = find_spot(world, rng, centre(world, anchor), dist, r)
            if xy is not None:
                quat = yaw_quat(float(rng.uniform(0.0, math.pi / 2)))
                world.add_prop(spec.name, np.array([xy[0], xy[1], rm.TABLE_Z + spec.half_size[2] + 0.001]), quat)
                placed[spec.name] = [round(float(xy[0]), 4), round(float(xy[1]), 4)]
                break
    return placed


def reported_calibration(true: Calibration, p: Perturb | None, seed: int) -> tuple[Calibration, dict[str, object]]:
    """The calibration the camera reports: the true one, off by camera_error_cm and camera_error_deg in directions
    drawn from the seed (a stream after apply()'s: the colours drawn do not move with it)."""
    if p is None or not (p.camera_error_cm or p.camera_error_deg):
        return true, {}
    rng = np.random.default_rng([int(seed), PERTURB_STREAM, 1])
    shift, axis = _unit(rng), _unit(rng)
    dt = shift * (p.camera_error_cm or 0.0) / 100.0
    turn = Rotation.from_rotvec(axis * math.radians(p.camera_error_deg or 0.0)).as_matrix()
    off = dataclasses.replace(true, R=turn @ true.R, t=true.t + dt)
    drawn: dict[str, object] = {
        "camera_shift_m": [round(float(v), 4) for v in dt],
        "camera_axis": [round(float(v), 4) for v in axis],
    }
    return off, drawn


def _unit(rng: np.random.Generator) -> np.ndarray:
    v = rng.normal(size=3)
    return v / float(np.linalg.norm(v))
