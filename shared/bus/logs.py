"""A service's Python log lines on the bus, as foxglove.Log on fb/log/<service>, so recordings and Foxglove hold them.

Logging happens on any thread (the loop, robot-sim's simulation thread, a bus's sender thread) and must never wait
for the bus: `emit` only formats the record, takes a token from a rate bucket and appends to a bounded queue; one
task on the loop publishes. Past the rate (FB_LOG_BUS_RATE lines per second, a burst of BURST_S seconds' worth) or
a full queue, a line is counted and left out, and the next line published says how many were. What is logged while
a line is being published (the drain task's own context) or on a sender thread is never published: a log about
publishing would publish another.
"""

from __future__ import annotations

import asyncio
import collections
import contextlib
import contextvars
import logging
import threading
import time
from collections.abc import Callable
from pathlib import Path

from shared.bus import keys
from shared.bus.base import Bus
from shared.bus.sender import on_sender_thread
from shared.errors import BusError
from shared.messages import FoxgloveTime, Log

BURST_S = 5.0  # a burst of this many seconds' worth of lines passes the rate at once
QUEUE = 1000  # lines waiting for the loop; past it a line is left out
CLOSE_S = 1.0  # on close, how long the lines still queued may take to go out
MAX_CHARS = 16_384  # a longer line (a prompt, a long traceback) is cut, and says by how much
_ROOT = Path(__file__).resolve().parents[2]
_publishing: contextvars.ContextVar[bool] = contextvars.ContextVar("fb_log_publishing", default=False)


def foxglove_level(levelno: int) -> int:
    """Foxglove's log level (1 debug ... 5 fatal, 0 unknown) for a Python level number."""
    for threshold, level in ((logging.CRITICAL, 5), (logging.ERROR, 4), (logging.WARNING, 3), (logging.INFO, 2)):
        if levelno >= threshold:
            return level
    return 1 if levelno >= logging.DEBUG else 0


def _cut(text: str) -> str:
    if len(text) <= MAX_CHARS:
        return text
    return f"{text[:MAX_CHARS]}... ({len(text) - MAX_CHARS} more characters)"


def source_file(pathname: str) -> str:
    """The record's file, relative to the project when it is one of the project's."""
    path = Path(pathname)
    with contextlib.suppress(ValueError):
        return path.resolve().relative_to(_ROOT).as_posix()
    return path.name


class BusLogHandler(logging.Handler):
    """Publishes every record it is given on the service's log key, rate-bounded; see the module docstring."""

    def __init__(self, bus: Bus, rate_per_s: float, clock: Callable[[], float] = time.monotonic) -> None:
        super().__init__()
        if rate_per_s <= 0:
            raise ValueError("the rate must be positive (FB_LOG_BUS_RATE=0 turns the handler off)")
        self.bus = bus
        self.key = keys.service_log(bus.service)
        self.rate = rate_per_s
        self.burst = max(1.0, rate_per_s * BURST_S)
        self.published = 0
        self.left_out = 0  # over the rate or the queue, since the handler started
        self._unreported = 0  # left out since the last line queued
        self._clock = clock
        self._tokens = self.burst
        self._refilled = clock()
        self._lock = threading.Lock()
        self._queue: collections.deque[tuple[Log, int]] = collections.deque()  # a line, how many left out before it
        self._format = logging.Formatter("%(message)s")
        self._loop = asyncio.get_running_loop()
        self._wake = asyncio.Event()
        self._scheduled = False
        self._stopped = False  # (not logging.Handler's own _closed, which logging.config sets on every handler)
        self._task = self._loop.create_task(_publishing_context(self._drain), name=f"logs:{self.key}")

    def emit(self, record: logging.LogRecord) -> None:
        if self._stopped or _publishing.get() or on_sender_thread():
            return
        try:
            entry = Log(
                timestamp=FoxgloveTime.from_seconds(record.created),
                level=foxglove_level(record.levelno),  # type: ignore[arg-type]
                message=_cut(self._format.format(record)),
                name=record.name,
                file=source_file(record.pathname),
                line=max(0, record.lineno),
            )
        except Exception:
            self.handleError(record)
            return
        with self._lock:
            now = self._clock()
            self._tokens = min(self.burst, self._tokens + (now - self._refilled) * self.rate)
            self._refilled = now
            if self._tokens < 1.0 or len(self._queue) >= QUEUE:
                self.left_out += 1
                self._unreported += 1
                return
            self._tokens -= 1.0
            self._queue.append((entry, self._unreported))
            self._unreported = 0
            if self._scheduled:
                return
            self._scheduled = True
        try:
            self._loop.call_soon_threadsafe(self._on_wake)
        except RuntimeError:  # the loop has closed
            self._stopped = True

    def _on_wake(self) -> None:
        with self._lock:
            self._scheduled = False
        self._wake.set()

    def _next(self) -> tuple[Log | None, int]:
        with self._lock:
            return self._queue.popleft() if self._queue else (None, 0)

    async def _drain(self) -> None:
        while True:
            await self._wake.wait()
            self._wake.clear()
            await self._publish_queued()

    async def _publish_queued(self) -> None:
        while True:
            entry, unreported = self._next()
            if entry is None:
                return
            if unreported:
                await self._publish(self._notice(unreported, entry.timestamp))
            await self._publish(entry)

    def _notice(self, n: int, stamp: FoxgloveTime) -> Log:
        return Log(
            timestamp=stamp,
            level=3,
            message=f"{n} log lines were not published: over FB_LOG_BUS_RATE ({self.rate:g} lines/s) or "
            f"{QUEUE} lines waiting",
            name="fb.logs",
            file=source_file(__file__),
            line=0,
        )

    async def _publish(self, entry: Log) -> None:
        try:
            await self.bus.publish(self.key, entry)
            self.published += 1
        except BusError:
            pass  # the bus is going; the line is still in the service's own output

    async def stop(self) -> None:
        """Publish what is queued (for CLOSE_S at most, with a last notice of what was left out), then stop."""
        self._stopped = True
        self._task.cancel()
        with contextlib.suppress(asyncio.CancelledError):
            await self._task

        async def last() -> None:
            await self._publish_queued()
            with self._lock:
                n, self._unreported = self._unreported, 0
            if n:
                await self._publish(self._notice(n, FoxgloveTime.from_seconds(time.time())))

        task = self._loop.create_task(_publishing_context(last))  # a task: the mark stays in its own context
        with contextlib.suppress(TimeoutError):
            await asyncio.wait_for(task, CLOSE_S)


async def _publishing_context(fn: Callable[[], object]) -> None:
    """Run `fn` (a coroutine function) with the mark that what is logged in it is not published."""
    _publishing.set(True)
    result = fn()
    if asyncio.iscoroutine(result):
        await result
