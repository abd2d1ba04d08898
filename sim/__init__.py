"""FrankenBot simulation core: MuJoCo world, scenes, skills and the SimBrainstem API."""

from sim.brainstem import SimBrainstem, SkillOutcome
from sim.errors import SimError, SkillRefused, UnknownScene
from sim.scenes import Scene, register_scene, scene_names
from sim.skills import SKILLS, skill_specs

__all__ = [
    "SKILLS",
    "Scene",
    "SimBrainstem",
    "SimError",
    "SkillOutcome",
    "SkillRefused",
    "UnknownScene",
    "register_scene",
    "scene_names",
    "skill_specs",
]
