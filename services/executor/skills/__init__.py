"""The skill library of the cerebellum: each skill validates synchronously, then runs as a generator of requests
to the robot (the controller's primitives, shared.messages.arm) and to perception, deciding from what they
report: the robot's state, the gripper's status, what the camera's frames show.

- `arm`: what a skill knows of the robot (its state, its kinematic model, what was located and grasped), and LOOK.
- `registry`: the `Skill` type (the bus's SkillSpec and its start function), the table `SKILLS`, the `@skill`
  decorator, parameter validation, ok/fail.
- `motions`: the primitives as steps of a skill, and the checks many skills share.
- `runner`: drives a skill: over the bus (the executor) or against a simulator in the same process.
- Families, imported here in this order, which is the order the skills are offered in: `basic` (locate, move,
  grasp, lift, release, the gripper, home, wait, rotate), `placing` (place_on, place_in, approach),
  `contact` (push, press, insert, pull), `pouring` (tilt, pour), `upright` (place_upright), `composite` (pick).
"""

# Importing a family registers its skills; the order here is the order they are listed in.
# isort: off
from services.executor.skills import basic, placing, contact, pouring, upright, composite  # noqa: F401

# isort: on
from services.executor.skills.arm import LOOK, Arm, Look
from services.executor.skills.registry import SKILLS, Done, Skill, SkillGen, skill, skill_specs, validate_params

__all__ = ["LOOK", "SKILLS", "Arm", "Done", "Look", "Skill", "SkillGen", "skill", "skill_specs", "validate_params"]
