"""Anomaly injection schedule: validated specs, triggers fired inside tick(), ground-truth labels.

A spec is {"type": str, "after": "<skill name>"} (fires right after that skill's first successful
completion once scheduled; a failed or cancelled run does not count) or {"type": str, "at_s":
float} (fires at the first tick at or after that sim time since reset), plus optional "params".
Everything is checked when scheduled; a bad spec raises InjectionRefused and nothing of the batch
is scheduled. Each firing draws its random choices from a generator seeded by (episode seed,
firing index), so an episode repeats exactly.
"""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from sim.anomalies.registry import AnomalyType, Effect, get_anomaly, validate_args
from sim.errors import InjectionRefused
from sim.jsonable import jsonable_dict
from sim.skills import SKILLS

if TYPE_CHECKING:
    from sim.brainstem import SimBrainstem, SkillOutcome

SPEC_KEYS = {"type", "after", "at_s", "params"}


@dataclass
class _Pending:
    at: AnomalyType
    args: dict
    after: str | None
    at_s: float | None

    def trigger(self) -> dict:
        return {"after": self.after} if self.after is not None else {"at_s": self.at_s}


class Injector:
    """The episode's pending injections, running effects and labels (reset with the episode)."""

    def __init__(self, bs: SimBrainstem) -> None:
        self.bs = bs
        self.reset(0)

    def reset(self, seed: int) -> None:
        self.seed = int(seed)
        self.pending: list[_Pending] = []
        self.effects: list[Effect] = []
        self.injected: list[dict] = []  # every label this episode
        self._unread: list[dict] = []
        self._fired = 0

    # ----- scheduling ------------------------------------------------------------------------
    def validate(self, spec: object, i: int = 0) -> _Pending:
        where = f"injection {i}"
        if not isinstance(spec, dict):
            raise InjectionRefused(f"{where}: a spec must be a mapping, got {type(spec).__name__}")
        extra = sorted(set(spec) - SPEC_KEYS)
        if extra:
            raise InjectionRefused(f"{where}: unknown key(s) {', '.join(extra)} (keys: {', '.join(sorted(SPEC_KEYS))})")
        if "type" not in spec:
            raise InjectionRefused(f"{where}: missing 'type'")
        try:
            at = get_anomaly(spec["type"])
            has_after, has_at = spec.get("after") is not None, spec.get("at_s") is not None
            if has_after == has_at:
                raise InjectionRefused(
                    f"{at.name} needs exactly one trigger, 'after' (a skill name) or 'at_s' (sim seconds), "
                    f"got {'both' if has_after else 'neither'}"
                )
            after, at_s = spec.get("after"), spec.get("at_s")
            if has_after and (not isinstance(after, str) or after not in SKILLS):
                raise InjectionRefused(f"'after' must name a skill, got {after!r}; skills: {', '.join(SKILLS)}")
            if has_at:
                if isinstance(at_s, bool) or not isinstance(at_s, numbers.Real) or not math.isfinite(float(at_s)):
                    raise InjectionRefused(f"'at_s' must be a finite number of seconds, got {at_s!r}")
                if float(at_s) < 0:
                    raise InjectionRefused(f"'at_s' must be >= 0 s, got {at_s!r}")
                at_s = float(at_s)
            args = validate_args(at, spec.get("params"), self.bs)
        except InjectionRefused as e:
            raise InjectionRefused(f"{where}: {e.reason}") from None
        return _Pending(at, args, after, at_s)

    def schedule(self, specs: object) -> None:
        if not isinstance(specs, (list, tuple)):
            raise InjectionRefused(f"injections must be a list of specs, got {type(specs).__name__}")
        checked = [self.validate(s, i) for i, s in enumerate(specs)]
        self.pending.extend(checked)

    def inject_now(self, type_: str, params: dict | None = None) -> dict:
        """Validate and fire at once (the bus's direct route); returns the label."""
        try:
            at = get_anomaly(type_)
            args = validate_args(at, params, self.bs)
        except InjectionRefused as e:
            raise InjectionRefused(f"direct injection: {e.reason}") from None
        return self._fire(at, args, {"direct": True})

    # ----- firing (inside tick) -------------------------------------------------------------
    def on_outcome(self, out: SkillOutcome) -> None:
        if out.status == "succeeded":
            self._fire_all([p for p in self.pending if p.after == out.name])

    def update(self, t: float) -> None:
        for eff in list(self.effects):
            if t >= eff.until - 1e-9:
                again = eff.end()
                if again is None:
                    self.effects.remove(eff)
                else:
                    eff.until = again
        self._fire_all([p for p in self.pending if p.at_s is not None and t >= p.at_s - 1e-9])

    def _fire_all(self, due: list[_Pending]) -> None:
        for p in due:
            self.pending.remove(p)
            self._fire(p.at, p.args, p.trigger())

    def _fire(self, at: AnomalyType, args: dict, trigger: dict) -> dict:
        rng = np.random.default_rng([self.seed, self._fired, 0xA7])
        self._fired += 1
        res = at.apply(self.bs, rng, **args)
        if res.effect is not None:
            self.effects.append(res.effect)
        label = {
            "type": at.name,
            "class": at.cls,
            "sim_time": self.bs.world.time,
            "object": res.object,
            "objects": res.objects(),
            "details": res.details | {"params": dict(args)},
            "trigger": trigger,
            "applied": res.applied,
        }
        label = jsonable_dict(label)
        self.injected.append(label)
        self._unread.append(label)
        return label

    def pop_labels(self) -> list[dict]:
        out, self._unread = self._unread, []
        return out
