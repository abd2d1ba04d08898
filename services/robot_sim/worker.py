"""The simulation's own thread: the one thread that touches MuJoCo, fed commands by the asyncio loop.

MuJoCo's model and data (and the renderer's GL context) are not thread-safe, and physics, IK, rendering and
perception take milliseconds to a tenth of a second each: run on the service's asyncio loop, they would keep the
e-stop, a cancel or a query waiting. Here one thread owns the engine (engine.py). The loop posts commands to it;
the thread runs them in order between control ticks and ticks when a tick is due. An engaged e-stop is also put
ahead of the queue, where the thread looks before every tick and between commands. What the engine publishes,
and each command's result, go back through one outbox that a single task on the loop drains in order, so a
query's reply never overtakes a message the engine sent before answering it.
"""

from __future__ import annotations

import asyncio
import collections
import contextlib
import logging
import threading
from collections.abc import Awaitable, Callable, Iterator
from typing import Any, Generic, Protocol, TypeVar

from shared.errors import Refused
from shared.messages import Message

log = logging.getLogger("fb.robot-sim")

T = TypeVar("T")
OUTBOX_LIMIT = 2000  # messages waiting for the loop; past this the simulation waits (it never drops one)
JOIN_TIMEOUT_S = 10.0  # how long stop() waits for the thread to finish its current tick and close the engine


class Engine(Protocol):
    """What the thread drives: a tick when one is due, and a close at the end (both on the thread)."""

    def delay(self) -> float:
        """Seconds until the next control tick is due (0: now)."""
        ...

    def tick(self) -> None: ...

    def close(self) -> None: ...


E = TypeVar("E", bound=Engine)
Publish = Callable[[str, Message], Awaitable[None]]


class Outbox:
    """From the simulation thread to the loop, in order: messages to publish, and callbacks (a command's result).

    The thread appends and wakes the loop once per batch; one task on the loop publishes. When OUTBOX_LIMIT
    items wait, the thread waits for the loop rather than drop a message.
    """

    def __init__(self, loop: asyncio.AbstractEventLoop, publish: Publish, limit: int = OUTBOX_LIMIT) -> None:
        self._loop = loop
        self._publish = publish
        self._limit = limit
        self._items: collections.deque[tuple[str, Message] | Callable[[], None]] = collections.deque()
        self._room = threading.Condition()
        self._wake = asyncio.Event()
        self._scheduled = False
        self._batching = False
        self._closed = False
        self.published = 0

    def put(self, item: tuple[str, Message] | Callable[[], None]) -> None:
        """From the simulation thread; waits while the outbox is full (until the loop drains it, or close).
        Within a batch (batch()), the loop is woken at its end, or when the outbox is full."""
        with self._room:
            while len(self._items) >= self._limit and not self._closed:
                self._schedule_locked()
                self._room.wait(0.1)
            self._items.append(item)
            if self._batching:
                return
            self._schedule_locked()

    @contextlib.contextmanager
    def batch(self) -> Iterator[None]:
        """What the thread puts inside wakes the loop once, at the end: one control tick's messages, one wake-up
        (each wake-up is a write to the loop's pipe and a hand-over of the GIL)."""
        self._batching = True
        try:
            yield
        finally:
            with self._room:
                self._batching = False
                if self._items:
                    self._schedule_locked()

    def _schedule_locked(self) -> None:
        if self._scheduled:
            return
        self._scheduled = True
        with contextlib.suppress(RuntimeError):  # the loop has closed: nothing is left to hand this to
            self._loop.call_soon_threadsafe(self._on_wake)

    def _on_wake(self) -> None:
        with self._room:
            self._scheduled = False
        self._wake.set()

    async def run(self) -> None:
        """Publish what the thread sends, in order, until cancelled."""
        while True:
            await self._wake.wait()
            self._wake.clear()
            while True:
                with self._room:
                    if not self._items:
                        break
                    item = self._items.popleft()
                    self._room.notify()
                if callable(item):
                    item()
                    continue
                key, msg = item
                try:
                    await self._publish(key, msg)
                    self.published += 1
                except asyncio.CancelledError:
                    raise
                except Exception:  # one failed publish must not stop the others
                    log.exception("could not publish %s on %s", msg.schema_id(), key)

    def close(self) -> None:
        with self._room:
            self._closed = True
            self._room.notify_all()


class _Command(Generic[E]):
    """A function of the engine to run on the thread, and the loop's future for its result (None: no reply)."""

    __slots__ = ("fn", "future")

    def __init__(self, fn: Callable[[E], Any], future: asyncio.Future[Any] | None) -> None:
        self.fn = fn
        self.future = future


class SimWorker(Generic[E]):
    """The one thread that owns the engine: commands in order between control ticks, ticks when due."""

    def __init__(
        self, publish: Publish, name: str = "robot-sim", on_error: Callable[[str], None] | None = None
    ) -> None:
        """on_error(why) runs on the loop when the thread stops after an internal error (the service exits then,
        so that its supervisor restarts it)."""
        self._publish = publish
        self._name = name
        self._on_error = on_error
        self._commands: collections.deque[_Command[E]] = collections.deque()
        self._halts: collections.deque[Callable[[E], Any]] = collections.deque()
        self._wake = threading.Event()
        self._stopping = threading.Event()
        self._thread: threading.Thread | None = None
        self._outbox: Outbox | None = None
        self._drain: asyncio.Task[None] | None = None
        self._loop: asyncio.AbstractEventLoop | None = None
        self._pending: set[asyncio.Future[Any]] = set()
        self.engine: E | None = None
        self.error: str | None = None  # why the thread stopped ticking (an internal error), if it did
        self.ticks = 0

    # ----- the loop's side -------------------------------------------------------------------
    async def start(self, make: Callable[[Callable[[str, Message], None]], E]) -> E:
        """Start the thread; it builds the engine with `make(emit)` (so MuJoCo is created on it) and returns it."""
        loop = asyncio.get_running_loop()
        self._loop = loop
        self._outbox = Outbox(loop, self._publish)
        self._drain = loop.create_task(self._outbox.run(), name=f"{self._name}:outbox")
        built: asyncio.Future[E] = loop.create_future()
        self._thread = threading.Thread(target=self._main, args=(make, built), name=self._name, daemon=True)
        self._thread.start()
        try:
            self.engine = await built
        except BaseException:
            self._drain.cancel()
            raise
        return self.engine

    def post(self, fn: Callable[[E], Any]) -> None:
        """Run fn(engine) on the thread, after the commands before it; no reply (its errors are logged)."""
        self._commands.append(_Command(fn, None))
        self._wake.set()

    async def call(self, fn: Callable[[E], T]) -> T:
        """Run fn(engine) on the thread, after the commands before it; its result, or the exception it raised."""
        future: asyncio.Future[T] = self._future()
        self._commands.append(_Command(fn, future))
        self._wake.set()
        return await future

    async def call_at_point(self, fn: Callable[[E], T]) -> T:
        """As call(), at a lock-step point's tick (the engine's at_point: now, or at the next point while the
        simulation runs ahead of a frame the brain works on)."""
        future: asyncio.Future[T] = self._future()

        def defer(engine: E) -> None:
            def done(result: Any, error: BaseException | None) -> None:
                self._reply(future, result, error)

            engine.at_point(lambda: fn(engine), done)  # type: ignore[attr-defined]

        self._commands.append(_Command(defer, None))
        self._wake.set()
        return await future

    def _future(self) -> asyncio.Future[Any]:
        """A reply's future, kept until it is settled (stop() cancels those left); refused once the thread stops."""
        if self.error is not None:
            raise Refused(f"the simulation stopped after an internal error: {self.error}")
        if self._stopping.is_set():
            raise Refused("robot-sim is stopping")
        assert self._loop is not None, "start() first"
        future: asyncio.Future[Any] = self._loop.create_future()
        self._pending.add(future)
        future.add_done_callback(self._pending.discard)
        return future

    def halt(self, fn: Callable[[E], Any]) -> None:
        """Run fn(engine) on the thread before its next tick, ahead of any queued command (the e-stop)."""
        self._halts.append(fn)
        self._wake.set()

    async def stop(self) -> None:
        """Stop the thread after its current tick or command; the engine is closed on it."""
        self._stopping.set()
        self._wake.set()
        if self._outbox is not None:
            self._outbox.close()
        if self._thread is not None and self._thread.is_alive():
            await asyncio.to_thread(self._thread.join, JOIN_TIMEOUT_S)
            if self._thread.is_alive():
                log.error("the simulation thread did not stop within %.0f s", JOIN_TIMEOUT_S)
        for future in list(self._pending):
            future.cancel()
        if self._drain is not None:
            self._drain.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await self._drain

    # ----- the thread's side -----------------------------------------------------------------
    def _emit(self, key: str, msg: Message) -> None:
        assert self._outbox is not None
        self._outbox.put((key, msg))

    def _reply(self, future: asyncio.Future[Any], result: Any = None, error: BaseException | None = None) -> None:
        def settle() -> None:
            if future.done():
                return
            if error is not None:
                future.set_exception(error)
            else:
                future.set_result(result)

        assert self._outbox is not None
        self._outbox.put(settle)

    def _main(self, make: Callable[[Callable[[str, Message], None]], E], built: asyncio.Future[E]) -> None:
        assert self._loop is not None
        try:
            engine = make(self._emit)
        except BaseException as exc:
            self._loop.call_soon_threadsafe(built.set_exception, exc)
            return
        self._loop.call_soon_threadsafe(built.set_result, engine)
        try:
            self._run(engine)
        except Exception as exc:  # a bug in physics or perception: logged, and every later command refused
            log.exception("the simulation thread stopped")
            self.error = f"{type(exc).__name__}: {exc}"
            if self._on_error is not None:
                self._loop.call_soon_threadsafe(self._on_error, self.error)
        finally:
            self._stopping.set()  # from here on, call() refuses at once
            for cmd in list(self._commands):
                if cmd.future is not None:
                    self._reply(cmd.future, error=Refused(f"robot-sim is stopping ({self.error or 'shut down'})"))
            self._commands.clear()
            engine.close()

    def _run(self, engine: E) -> None:
        while not self._stopping.is_set():
            self._run_halts(engine)
            if self._commands:
                self._run_command(engine, self._commands.popleft())
                continue
            delay = engine.delay()
            if delay > 0:
                self._wake.wait(delay)
                self._wake.clear()
                continue
            self._run_halts(engine)
            assert self._outbox is not None
            with self._outbox.batch():
                engine.tick()
            self.ticks += 1

    def _run_halts(self, engine: E) -> None:
        while self._halts:
            fn = self._halts.popleft()
            try:
                fn(engine)
            except Exception:
                log.exception("an e-stop command failed")

    def _run_command(self, engine: E, cmd: _Command[E]) -> None:
        try:
            result = cmd.fn(engine)
        except Exception as exc:
            if cmd.future is not None:
                self._reply(cmd.future, error=exc)
            else:
                log.exception("a command to the simulation failed")
            return
        if cmd.future is not None:
            self._reply(cmd.future, result)
