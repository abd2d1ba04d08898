"""Which of the brain's detections can see each anomaly the simulator injects, and how late they may come.

A detection record's kind is its `detector` (services/executor/report.py): `monitor` (a monitor fired; its
record's tier says how it was handled: 1 its handler, 2 or 3 when it had none or its handler handed it on),
`postcondition` (a skill's hold check, holding(obj), failed), `skill_failure` (a skill failed), `escalation`
(the program's own check reached escalate()) and `program` (a bound of the tree, about no object). The tiers
above 1 are not kinds of their own: the anomaly expert (tier 2) diagnoses what a detector reported and a replan
(tier 3) follows one, on the same record, so a tier-2 diagnosis or a tier-3 replan counts by what saw it.

Each window is in simulated seconds after the injection's effect (`Sight.effect_time`): the label's time, or a
later one the label carries (partial_drop's `drops_at`: the object hangs askew first, then drops). A detection
counts from the injection itself on (it may see a first stage) to the end of its kind's window; for an anomaly
that lasts a while and then is gone (`until`), no later than one scene after it ended.

The windows, and why (skill durations: shared.tasks' reference programs in the simulator, seeds 0 and 1):

- SCENE_S = 1 s: a monitor tests every scene perception publishes while the tree runs (FB_SIM_SCENE_HZ, 20/s by
  default, 1/s at the least the settings allow), at its `every` (0.05 s by default): what it tests is seen on
  the next scene, within 1 s at the slowest allowed rate. A monitor slower than that is not watching at scene
  rate, and the paper's predictable anomalies are the ones monitors catch as they happen.
- CONTACT_S = 6.5 s: a change to an object on the table that no monitor caught shows when a skill meets it: the
  approach (move_above, up to 1.04 s) and the skill that touches the object (push 5.30 s, press 5.24 s, grasp
  3.66 s at the longest), and the hold check or the program's check right after it.
- CHECK_S = 7 s: an occupied goal shows when the held object is put there: the longest placing skill (place_in
  5.78 s; place_on 3.96 s) and the move home (0.90 s) after which the program's check looks at the scene.
- CARRY_S = 10.5 s: an object lost from the hand shows when the skill carrying it ends and the hold is checked,
  or when that skill fails: the longest skill with an object in hand is pour (10.36 s; place_upright 7.56 s).

Anything later is the brain running into the consequences several steps on (a grasp of the intruder 12-21 s
after a cross-task conflict, on its way to the next item), not seeing the anomaly.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from types import MappingProxyType

from shared.messages import AnomalyLabel

SCENE_S = 1.0
CONTACT_S = 6.5
CHECK_S = 7.0
CARRY_S = 10.5
EPS_S = 1e-6  # a detection on the same tick as its injection counts as after it


@dataclass(frozen=True)
class Sight:
    """How an anomaly type can be seen: by which detector kinds, each within how many seconds of its effect."""

    cls: str  # the simulator's class of the type (sim/anomalies): predictable, recoverable, complex
    kinds: Mapping[str, float]
    effect_key: str | None = None  # a detail of the label holding a later effect time
    lasts: bool = False  # the label's details say `until` when the effect is gone

    def effect_time(self, label: AnomalyLabel) -> float:
        """When the injection's effect happens: the label's time, or the later time it carries."""
        later = label.details.get(self.effect_key) if self.effect_key else None
        return float(later) if isinstance(later, int | float) and later > label.sim_time else label.sim_time

    def closes(self, label: AnomalyLabel, kind: str) -> float | None:
        """The last simulated time a detection of `kind` counts for this label; None: that kind cannot see it."""
        window = self.kinds.get(kind)
        if window is None:
            return None
        end = self.effect_time(label) + window
        until = label.details.get("until") if self.lasts else None
        if isinstance(until, int | float):
            end = min(end, float(until) + SCENE_S)
        return end


def _kinds(**windows: float) -> Mapping[str, float]:
    return MappingProxyType(windows)


# An object on the table moved, turned, was hidden, or got a neighbour: a monitor sees it at once; without one,
# the skill that meets it fails (or its hold check, or the program's check after it).
_ON_TABLE = _kinds(monitor=SCENE_S, skill_failure=CONTACT_S, postcondition=CONTACT_S, escalation=CONTACT_S)
# The held object left the hand: the running skill's hold check, the skill itself, a monitor, the program.
_FROM_HAND = _kinds(monitor=SCENE_S, postcondition=CARRY_S, skill_failure=CARRY_S, escalation=CARRY_S)
# Something occupies the goal: a monitor of the goal, the place onto it, or the program's check after it.
_ON_GOAL = _kinds(monitor=SCENE_S, skill_failure=CHECK_S, escalation=CHECK_S)

SIGHTS: Mapping[str, Sight] = MappingProxyType(
    {
        "object_displacement": Sight("predictable", _ON_TABLE),
        "pose_deviation": Sight("predictable", _ON_TABLE),
        "expected_collision": Sight("predictable", _ON_TABLE),
        # Only the whole view changes (ground truth does not): a frame-quality monitor sees it; a skill that
        # fails under it is about an object, and is no sighting of noise.
        "sensor_noise": Sight("predictable", _kinds(monitor=SCENE_S), lasts=True),
        # Hidden while the plate is there: a locate (a skill) or a check that needs it fails only meanwhile.
        "temporary_occlusion": Sight("predictable", _ON_TABLE, lasts=True),
        "gripper_slip": Sight("recoverable", _FROM_HAND),
        "partial_drop": Sight("recoverable", _FROM_HAND, effect_key="drops_at"),
        "mid_task_obstruction": Sight("recoverable", _ON_GOAL),
        "cross_task_conflict": Sight("complex", _ON_GOAL),
        # The structure changed (a block on the target, the containers swapped): the program's check after the
        # locates, a monitor, or the grasp of what is now buried.
        "topology_change": Sight("complex", _ON_TABLE),
    }
)


def sight(label: AnomalyLabel) -> Sight | None:
    """How the label's type can be seen; None for a type this table does not know (nothing can pair with it)."""
    return SIGHTS.get(label.type)
