"""Anomalies of what the camera sees: sensor noise and temporary occlusion. Ground truth is unchanged."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from shared.params import entity, number
from sim import robot_model as rm
from sim.anomalies.placement import focus_object
from sim.anomalies.registry import Effect, Injected, register_anomaly, rounded
from sim.perception import SensorNoise

if TYPE_CHECKING:
    from sim.brainstem import SimBrainstem

_DURATION = number("duration", 2.0, "window length (s)", 0.05, 60.0)
OCCLUDER_ABOVE = 0.12  # m the plate hovers over the object's top
OCCLUDER_MARGIN = 0.015  # m the plate overhangs the object's silhouette


# A registration like every type's (cf. pose_deviation): what differs is its own parameters and ranges.
@register_anomaly(
    "sensor_noise",
    cls="predictable",
    params=(
        _DURATION,
        number("depth_std", 0.004, "per-pixel depth noise (m)", 0.0, 0.05),
        number("rgb_std", 20.0, "per-channel colour noise (0-255)", 0.0, 100.0),
        number("jitter", 0.01, "per-frame point-cloud offset, std per axis (m)", 0.0, 0.05),
    ),
)
def sensor_noise(
    bs: SimBrainstem, rng: np.random.Generator, duration: float, depth_std: float, rgb_std: float, jitter: float
) -> Injected:
    """For `duration`, every frame is noisy: depth and colour noise per pixel, and a per-frame
    offset of the point cloud, so perceive() reports positions off by about `jitter`."""
    cam = bs.camera
    cam.noise = SensorNoise(depth_std, rgb_std, jitter, np.random.default_rng(rng.integers(2**32)))
    t_end = bs.world.time + duration

    def end() -> None:
        cam.noise = None

    details = {"depth_std": depth_std, "rgb_std": rgb_std, "jitter": jitter, "duration": duration, "until": t_end}
    return Injected(None, details, Effect(t_end, end))


def _silhouette(bs: SimBrainstem, name: str, z_plate: float) -> tuple[np.ndarray, np.ndarray]:
    """x-y bounds, at height z_plate, of the camera rays through the object's geoms' bounding spheres."""
    w = bs.world
    cam = w.data.cam_xpos[w.model.camera(rm.CAMERA).id]
    lo, hi = np.full(2, np.inf), np.full(2, -np.inf)
    for g in w.obj_geoms[name]:
        c, r = w.data.geom_xpos[g], float(w.model.geom_rbound[g])
        t = (cam[2] - z_plate) / max(cam[2] - c[2], 1e-6)  # similar triangles along the ray
        p = cam[:2] + (c[:2] - cam[:2]) * t
        lo, hi = np.minimum(lo, p - r * t), np.maximum(hi, p + r * t)
    return lo, hi


@register_anomaly(
    "temporary_occlusion",
    cls="predictable",
    params=(entity("object", "what is hidden (default: the focus object)", required=False), _DURATION),
)
def temporary_occlusion(bs: SimBrainstem, rng: np.random.Generator, object: str | None, duration: float) -> Injected:
    """For `duration`, a grey plate (the "occluder", which collides with nothing) hovers between the
    camera and the object, so no pixel of it is seen: locate fails, perceive() omits it. Whatever
    else lies behind the plate is hidden too. The plate goes back under the floor afterwards."""
    w = bs.world
    name = object or focus_object(bs)
    if name is None:
        return Injected(None, {"reason": "no object to hide"}, applied=False)
    top = max(w.data.geom_xpos[g][2] + w.model.geom_rbound[g] for g in w.obj_geoms[name])
    z = float(top + OCCLUDER_ABOVE)
    lo, hi = _silhouette(bs, name, z)
    lo, hi = lo - OCCLUDER_MARGIN, hi + OCCLUDER_MARGIN
    w.model.geom_size[w.occluder_geom][:2] = (hi - lo) / 2
    w.data.mocap_pos[w.occluder_mocap] = [*(lo + hi) / 2, z]
    w.forward()
    t_end = w.time + duration

    def end() -> None:
        w.data.mocap_pos[w.occluder_mocap] = rm.OCCLUDER_PARK
        w.model.geom_size[w.occluder_geom] = w.model_defaults["geom_size"][w.occluder_geom]
        w.forward()

    details = {"plate_centre": rounded([*(lo + hi) / 2, z]), "plate_size": rounded(hi - lo), "duration": duration}
    return Injected(name, details | {"until": t_end}, Effect(t_end, end))
