"""SCRIPTS[scene]: each task's reference program (shared.tasks) for the scene's objects, then the referee."""

from shared.tasks import reference_program
from sim.scenes import get_scene, scene_names
from tests.sim.util import JUDGE


def script(scene: str) -> list[tuple[str, dict]]:
    objects = [o.name for o in get_scene(scene).objects]
    return [*reference_program(scene, objects), (JUDGE, {})]


SCRIPTS = {name: script(name) for name in scene_names()}

__all__ = ["SCRIPTS", "script"]
