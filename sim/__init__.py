"""FrankenBot simulation core: the MuJoCo brainstem (a UR5e arm with a gripper and an RGB-D camera).

- `brainstem`: SimBrainstem, the API the robot service drives (scenes, ticks, one preemptible skill at a time,
  state, camera, e-stop, anomaly injection).
- `world` (the MuJoCo model and data of one scene), `robot_model` (the arm's MJCF), `fixtures` (containers, a
  drawer, a button, a socket, loose beads), `motion` (IK, joint trajectories, the workspace), `safety` (limits
  on every arm command), `perception` (the camera: its frames, calibration and what it sees of each object),
  `vision/` (the RGB-D pipeline perception runs by default; see its docstring).
- `controller`: the arm and gripper primitives a UR controller and a 2F-85 offer (shared.messages.arm), run on the
  simulation; the brain's skills (services.executor.skills) are made of them.
- `scenes/`: the ten tasks, registered with `@register_scene`.
- `anomalies/`: the anomaly types, their table and the injection schedule (see its docstring).
- `errors`; `bench` (physics and whole-loop speed per scene, running each task's reference program
  from shared.tasks).
"""

import os

# Headless offscreen rendering (design §5); must be set before mujoco is first imported.
os.environ.setdefault("MUJOCO_GL", "egl")
# Mesa's software rasterizer (llvmpipe, what EGL gives without a GPU) renders on the calling thread rather than on
# helper threads: as fast for one frame, and about a third less CPU per frame (no hand-over), which the other
# processes on a busy machine get. Read by Mesa only; a GPU's driver ignores it.
os.environ.setdefault("LP_NUM_THREADS", "0")

from services.executor.skills import SKILLS, skill_specs
from sim.anomalies import anomaly_names, register_anomaly
from sim.brainstem import SimBrainstem, SkillOutcome
from sim.errors import InjectionRefused, SimError, SkillRefused, UnknownScene
from sim.scenes import Scene, register_scene, scene_names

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
