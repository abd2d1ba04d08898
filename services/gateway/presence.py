"""What the gateway has seen of each service since it started: up, restarting or down, and how often it restarted.

Whether a service is there now is Zenoh liveliness: each service declares a token, and the router withdraws it the
moment the service's session is gone (a crash included). What liveliness cannot say is whether a missing service was
ever there, or how many times it came back. An incarnation is a service's instance name (its token's last part, the
process id unless FB_INSTANCE names it) with the process id and start time its heartbeats carry: an incarnation the
gateway has not seen before, of a service it had seen, is a restart. (Two unnamed instances of one service that run
side by side count as one restart; named ones, as a fleet's robots name theirs, are members side by side, and a
restart of one is its name with another process.) The counts are the gateway's own, from its start; they do not
depend on what restarts the processes (supervisord under `make up`, or anything else).
"""

from __future__ import annotations

import time
from collections import OrderedDict
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from typing import Literal

from shared.bus import Bus, Envelope, keys
from shared.messages import Heartbeat

Status = Literal["up", "restarting", "down"]

KEPT_INCARNATIONS = 16  # per service: the recent ones, so a late heartbeat of an old one is not a restart


@dataclass
class Seen:
    """One service as the gateway has seen it."""

    restarts: int = 0
    pid: int | None = None
    last_seen: float = 0.0  # the clock's time of its last heartbeat or token
    # instance name -> (pid, started_at) of its heartbeats; None while only its token has been seen
    incarnations: OrderedDict[str, tuple[int, float] | None] = field(default_factory=OrderedDict)

    def incarnation(self, instance: str, process: tuple[int, float] | None) -> bool:
        """Note an incarnation seen (a new one, after others, is a restart); whether it is the latest."""
        if instance not in self.incarnations:
            # A new process-id name after others is a restart; a named instance (FB_INSTANCE: each robot's own in a
            # fleet) is a member beside the others, and restarts under its own name.
            self.restarts += instance.isdigit() and any(k.isdigit() for k in self.incarnations)
        elif process is None or self.incarnations[instance] in (None, process):
            if process is not None:
                self.incarnations[instance] = process  # the first heartbeat of a token seen before
            return next(reversed(self.incarnations)) == instance
        else:  # the same name, another process
            self.restarts += 1
            del self.incarnations[instance]
        self.incarnations[instance] = process
        while len(self.incarnations) > KEPT_INCARNATIONS:
            self.incarnations.popitem(last=False)
        return True


@dataclass(frozen=True)
class ServiceState:
    status: Status
    restarts: int
    pid: int | None
    last_seen_s: float | None  # how long ago it was last seen up


class Presence:
    """The named services as seen: incarnations and restarts; `state` joins that with the tokens alive now. What
    other sessions announce (a benchmark's, a test's) is not kept, so nothing on the bus makes this grow."""

    def __init__(
        self, services: Iterable[str], restarting_s: float, clock: Callable[[], float] = time.monotonic
    ) -> None:
        self.services = tuple(services)
        self.restarting_s = restarting_s
        self._clock = clock
        self._seen: dict[str, Seen] = {}

    def watch(self, bus: Bus) -> None:
        """Follow every service's heartbeat on `bus`."""
        bus.subscribe(keys.ALL_HEARTBEATS, self.on_heartbeat)

    def on_heartbeat(self, env: Envelope) -> None:
        self.heartbeat(env.decode(Heartbeat))

    def heartbeat(self, beat: Heartbeat) -> None:
        if beat.service not in self.services:
            return
        seen = self._seen.setdefault(beat.service, Seen())
        if seen.incarnation(beat.instance, (beat.pid, beat.started_at)):
            seen.pid = beat.pid
        seen.last_seen = self._clock()

    def state(self, alive: Iterable[str]) -> dict[str, ServiceState]:
        """Each service: up when one of its tokens is in `alive` (token keys); restarting when it was up within
        `restarting_s` and is gone now; down otherwise (never seen, or gone for longer)."""
        now = self._clock()
        up = set()
        for token in alive:
            try:
                name = keys.service_name_from_token(token)
            except ValueError:
                continue  # not a service token: nothing to count
            if name not in self.services:
                continue
            up.add(name)
            here = self._seen.setdefault(name, Seen())
            here.incarnation(token.rsplit("/", 1)[1], None)
            here.last_seen = now
        out = {}
        for name in self.services:
            seen = self._seen.get(name)
            if seen is None:
                out[name] = ServiceState(status="down", restarts=0, pid=None, last_seen_s=None)
                continue
            gone_s = now - seen.last_seen
            status: Status = "up" if name in up else "restarting" if gone_s <= self.restarting_s else "down"
            out[name] = ServiceState(status=status, restarts=seen.restarts, pid=seen.pid, last_seen_s=round(gone_s, 3))
        return out
