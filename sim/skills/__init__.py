"""The brainstem's skills: each validates synchronously, then runs as a generator over control ticks.

- `registry`: the `Skill` type (the bus's SkillSpec and its start function), the table `SKILLS`, the `@skill`
  decorator, parameter validation, ok/fail.
- `primitives`: the building blocks (IK goals, joint trajectories, guarded straight lines, turns, the fingers)
  and the checks many skills share.
- Families, imported here in this order, which is the order the skills are offered in: `basic` (locate, move,
  grasp, lift, release, the gripper, home, wait, rotate), `placing` (place_on, place_in, approach),
  `contact` (push, press, insert, pull), `pouring` (tilt, pour), `upright` (place_upright), `composite` (pick).
"""

# Importing a family registers its skills; the order here is the order they are listed in.
# isort: off
from sim.skills import basic, placing, contact, pouring, upright, composite  # noqa: F401

# isort: on
from sim.skills.registry import SKILLS, Done, Skill, SkillGen, skill, skill_specs, validate_params

__all__ = ["SKILLS", "Done", "Skill", "SkillGen", "skill", "skill_specs", "validate_params"]
