"""The bus's bounds (inbox and outbox sizes, the largest payload) and its rate-limited account of problems."""

from __future__ import annotations

import time
from collections.abc import Callable, Hashable
from dataclasses import dataclass

MiB = 1 << 20


@dataclass(frozen=True)
class BusLimits:
    """How much a bus holds and how often it speaks of problems (FB_BUS_* settings; see shared/bus/service.py).

    Attributes:
        inbox: samples waiting per subscription; past it the oldest is dropped and counted.
        inbox_bytes: payload bytes waiting per subscription; past it too the oldest is dropped and counted.
        outbox: samples waiting to be put on Zenoh; past it `publish` waits (the event loop does not).
        max_payload_bytes: a larger sample is malformed, counted and dropped before any handler sees it.
        problem_log_s: each key's malformed samples and failed handlers are logged at most once per period.
    """

    inbox: int = 100_000
    inbox_bytes: int = 256 * MiB
    outbox: int = 10_000
    max_payload_bytes: int = 16 * MiB
    problem_log_s: float = 60.0


class ProblemLog:
    """Which problems to log now: the first of each kind on each key, then at most one per period per key.

    The clock is injected so a test runs a period in milliseconds.
    """

    def __init__(self, period_s: float, clock: Callable[[], float] = time.monotonic) -> None:
        self.period_s = period_s
        self._clock = clock
        self._last: dict[Hashable, float] = {}
        self._unlogged: dict[Hashable, int] = {}

    def due(self, topic: Hashable) -> int | None:
        """None when this problem is not to be logged; else how many on `topic` went unlogged since the last."""
        now = self._clock()
        last = self._last.get(topic)
        if last is not None and now - last < self.period_s:
            self._unlogged[topic] = self._unlogged.get(topic, 0) + 1
            return None
        self._last[topic] = now
        return self._unlogged.pop(topic, 0)
