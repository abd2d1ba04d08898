"""FrankenBot simulation core: MuJoCo world, scenes, skills and the SimBrainstem API."""

import os

# Headless offscreen rendering (design §5); must be set before mujoco is first imported.
os.environ.setdefault("MUJOCO_GL", "egl")

from sim.anomalies import anomaly_names, register_anomaly
from sim.brainstem import SimBrainstem, SkillOutcome
from sim.errors import InjectionRefused, SimError, SkillRefused, UnknownScene
from sim.scenes import Scene, register_scene, scene_names
from sim.skills import SKILLS, skill_specs

__all__ = [
    "SKILLS",
    "InjectionRefused",
    "Scene",
    "SimBrainstem",
    "SimError",
    "SkillOutcome",
    "SkillRefused",
    "UnknownScene",
    "anomaly_names",
    "register_anomaly",
    "register_scene",
    "scene_names",
    "skill_specs",
]
