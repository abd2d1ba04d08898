"""Anomaly injection schedule: validated specs, triggers fired inside tick(), ground-truth labels.

A spec is {"type": str, "at_s": float} (fires at the first tick at or after that sim time since reset) or
{"type": str, "on": "<event>", "count": n} (fires at the n-th such event, default the first), plus optional
"params". The events are what the simulator sees of the robot, never the brain's skills (it does not know
them): the gripper closing on an object ("grasped"), letting go of one it held ("released"), the held object
raised 5 cm or more above where it was taken and the arm come to rest ("lifted"), the arm starting to move
("motion_started") or coming to rest ("motion_ended"), the tool entering a box ("region", with
"region": {"x": [lo, hi], "y": ..., "z": ...}, any axes); with "delay_s", that many simulated seconds after the
event (within the skill the event began, or the one after it).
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

from shared.jsonable import jsonable_dict
from sim.anomalies.registry import AnomalyType, Effect, get_anomaly, validate_args
from sim.errors import InjectionRefused

if TYPE_CHECKING:
    from sim.brainstem import SimBrainstem

SPEC_KEYS = {"type", "after", "at_s", "on", "count", "region", "delay_s", "params"}
EVENTS = ("grasped", "released", "lifted", "motion_started", "motion_ended", "region")
MOVING = 0.05  # rad/s: the arm moves while a joint turns faster than this
LIFTED = 0.05  # m the held object rises above where it was taken before it counts as lifted


@dataclass
class _Pending:
    at: AnomalyType
    args: dict
    at_s: float | None
    on: str | None = None
    count: int = 1
    region: dict[str, tuple[float, float]] | None = None
    delay_s: float = 0.0  # after the event
    seen: int = 0  # the events of its kind so far
    due_at: float | None = None  # the event came: when it fires (its time plus delay_s)

    def trigger(self) -> dict:
        if self.on is None:
            return {"at_s": self.at_s}
        out = {"on": self.on, "count": self.count} | ({"region": self.region} if self.region else {})
        return out | ({"delay_s": self.delay_s} if self.delay_s else {})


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
        self._moving = False
        self._held: tuple[str, float] | None = None  # the welded object and its height when taken
        self._lifted = False  # this grasp's lift was counted
        self._inside: dict[int, bool] = {}  # per pending region trigger (by id): the tool was in it last tick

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
            if spec.get("after") is not None:
                raise InjectionRefused(
                    f"'after' (a skill's name) is no trigger: the simulator sees the robot, not the brain's skills; "
                    f"give 'on' (one of {', '.join(EVENTS)}) or 'at_s'"
                )
            on, at_s = spec.get("on"), spec.get("at_s")
            if (on is None) == (at_s is None):
                raise InjectionRefused(
                    f"{at.name} needs exactly one trigger, 'on' (an event: {', '.join(EVENTS)}) or 'at_s' "
                    f"(sim seconds), got {'both' if on is not None else 'neither'}"
                )
            count, region, delay = _event_options(spec, on)
            if at_s is not None:
                if isinstance(at_s, bool) or not isinstance(at_s, numbers.Real) or not math.isfinite(float(at_s)):
                    raise InjectionRefused(f"'at_s' must be a finite number of seconds, got {at_s!r}")
                if float(at_s) < 0:
                    raise InjectionRefused(f"'at_s' must be >= 0 s, got {at_s!r}")
                at_s = float(at_s)
            args = validate_args(at, spec.get("params"), self.bs)
        except InjectionRefused as e:
            raise InjectionRefused(f"{where}: {e.reason}") from None
        return _Pending(at, args, at_s, on, count, region, delay)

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
    def _events(self) -> set[str]:
        """What the simulator saw of the robot this tick."""
        w, out = self.bs.world, set()
        moving = float(np.max(np.abs(w.arm_qvel()))) > MOVING
        if moving != self._moving:
            out.add("motion_started" if moving else "motion_ended")
        self._moving = moving
        held = w.welded
        if held is not None and (self._held is None or self._held[0] != held):
            out.add("grasped")
            self._held, self._lifted = (held, float(w.object_pos(held)[2])), False
        elif held is None and self._held is not None:
            if self.bs.gripper_signals()[2] != "object_detected":  # the fingers opened on it (not an injection's)
                out.add("released")
            self._held = None
        taken = self._held
        if held is not None and taken is not None and not (self._lifted or moving):
            self._lifted = float(w.object_pos(held)[2]) >= taken[1] + LIFTED  # raised, and the arm at rest
            if self._lifted:
                out.add("lifted")
        return out

    def _entered(self, p: _Pending) -> bool:
        assert p.region is not None
        tcp = self.bs.world.tcp_pos()
        inside = all(lo <= float(tcp["xyz".index(a)]) <= hi for a, (lo, hi) in p.region.items())
        was = self._inside.get(id(p))
        self._inside[id(p)] = inside
        return inside and was is False  # where the tool is when it is scheduled is no entry

    def update(self, t: float) -> None:
        for eff in list(self.effects):
            if t >= eff.until - 1e-9:
                again = eff.end()
                if again is None:
                    self.effects.remove(eff)
                else:
                    eff.until = again
        self._fire_all([p for p in self.pending if p.at_s is not None and t >= p.at_s - 1e-9])
        events = self._events()
        for p in self.pending:
            if p.on is None or p.due_at is not None:
                continue
            if (p.on == "region" and self._entered(p)) or p.on in events:
                p.seen += 1
                if p.seen >= p.count:
                    p.due_at = t + p.delay_s
        self._fire_all([p for p in self.pending if p.due_at is not None and t >= p.due_at - 1e-9])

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


def _event_options(spec: dict, on: object) -> tuple[int, dict[str, tuple[float, float]] | None, float]:
    """An event trigger's count, region and delay, checked (InjectionRefused with the reason)."""
    if on is None:
        if any(spec.get(k) is not None for k in ("count", "region", "delay_s")):
            raise InjectionRefused("'count', 'region' and 'delay_s' go with an 'on' trigger")
        return 1, None, 0.0
    if on not in EVENTS:
        raise InjectionRefused(f"'on' must be one of {', '.join(EVENTS)}, got {on!r}")
    count = spec.get("count", 1)
    if count is None:
        count = 1
    if isinstance(count, bool) or not isinstance(count, int) or not 1 <= count <= 100:
        raise InjectionRefused(f"'count' must be a whole number from 1 to 100, got {count!r}")
    delay = spec.get("delay_s")
    if delay is None:
        delay = 0.0
    if isinstance(delay, bool) or not isinstance(delay, numbers.Real) or not 0.0 <= float(delay) <= 60.0:
        raise InjectionRefused(f"'delay_s' must be a number of seconds from 0 to 60, got {delay!r}")
    region = spec.get("region")
    if (on == "region") != (region is not None):
        raise InjectionRefused("'region' (a box: {'x': [lo, hi], ...}) goes with 'on': 'region', and only with it")
    if region is None:
        return count, None, float(delay)
    if not isinstance(region, dict) or not region or set(region) - set("xyz"):
        raise InjectionRefused(f"'region' must map some of x, y, z to [lo, hi] in metres, got {region!r}")
    box: dict[str, tuple[float, float]] = {}
    for axis, bounds in region.items():
        ok = isinstance(bounds, (list, tuple)) and len(bounds) == 2
        ok = ok and all(isinstance(v, numbers.Real) and not isinstance(v, bool) and math.isfinite(v) for v in bounds)
        if not ok or bounds[0] > bounds[1]:
            raise InjectionRefused(f"region {axis} must be [lo, hi] with lo <= hi (metres), got {bounds!r}")
        box[axis] = (float(bounds[0]), float(bounds[1]))
    return count, box, float(delay)
