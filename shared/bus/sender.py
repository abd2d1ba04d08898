"""A thread of its own for what a bus sends to Zenoh, so a put that blocks never blocks the event loop.

FrankenBot's publishers use CongestionControl.BLOCK (what the recorder must keep is never dropped): under
congestion a put waits for room in Zenoh's queue, for up to its link's timeout. Puts and query replies are
therefore handed, in order, to one sender thread through a bounded queue. When that queue is full, the
coroutine that publishes waits (asyncio backpressure); the loop goes on serving everything else.
"""

from __future__ import annotations

import asyncio
import collections
import contextlib
import logging
import threading
from collections.abc import Callable

log = logging.getLogger("fb.bus")

_thread = threading.local()


def on_sender_thread() -> bool:
    """Whether the caller runs on a bus's sender thread: what it logs is not sent through a bus again (a failed
    put that logs would otherwise queue another put)."""
    return bool(getattr(_thread, "sender", False))


class Sender:
    """Runs the callables it is given on one thread, in the order given."""

    def __init__(self, loop: asyncio.AbstractEventLoop, maxlen: int, name: str) -> None:
        self._loop = loop
        self._maxlen = max(1, maxlen)
        self._queue: collections.deque[Callable[[], None]] = collections.deque()
        self._cv = threading.Condition(threading.Lock())
        self._full = False  # a coroutine waits for room; both flags are read and written under _cv
        self._stopping = False
        self._queued = 0  # written on the loop only
        self._done = 0  # written on the sender thread only
        self._room = asyncio.Event()  # set and cleared on the loop only
        self._room.set()
        self._thread = threading.Thread(target=self._run, name=name, daemon=True)
        self._thread.start()

    async def send(self, fn: Callable[[], None]) -> None:
        """Queue `fn` for the sender thread; waits (without blocking the loop) while the queue is full."""
        while True:
            with self._cv:
                if self._stopping:
                    return
                if len(self._queue) < self._maxlen:
                    self._queue.append(fn)
                    self._queued += 1
                    self._cv.notify()
                    return
                self._full = True
                self._room.clear()
            await self._room.wait()

    @property
    def pending(self) -> int:
        """How many of the callables given have not run yet."""
        return self._queued - self._done

    async def flush(self, timeout_s: float) -> bool:
        """Wait until everything queued so far has been sent; False if that took longer than `timeout_s`."""
        done: asyncio.Future[None] = self._loop.create_future()

        def resolve() -> None:
            if not done.done():
                done.set_result(None)

        def mark() -> None:  # on the sender thread
            self._loop.call_soon_threadsafe(resolve)

        await self.send(mark)
        try:
            await asyncio.wait_for(done, timeout_s)
        except TimeoutError:
            return False
        return True

    def stop(self, timeout_s: float = 1.0) -> None:
        """Stop the thread once what is queued has gone (or after `timeout_s`, if a put stays blocked)."""
        with self._cv:
            self._stopping = True
            self._cv.notify()
        self._thread.join(timeout_s)

    def _run(self) -> None:
        _thread.sender = True
        while True:
            with self._cv:
                while not self._queue and not self._stopping:
                    self._cv.wait()
                if not self._queue:
                    return
                batch, self._queue = self._queue, collections.deque()  # one lock per batch, not per put
                wake = self._full
                self._full = False
            if wake:
                with contextlib.suppress(RuntimeError):  # the loop has closed
                    self._loop.call_soon_threadsafe(self._room.set)
            for fn in batch:
                try:
                    fn()
                except Exception:  # one failed put must not stop the ones after it
                    log.exception("a put to Zenoh failed")
                self._done += 1
