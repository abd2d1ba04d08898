"""The bus FrankenBot services speak: its asyncio interface, the envelope of a sample and its attachment.

Zenoh's Python API is callback-based. Callbacks here only copy the sample's bytes and hand them to the
event loop with `call_soon_threadsafe`; they never block and never call Zenoh. Each subscription feeds a
queue drained by one task, so a handler sees samples in arrival order.
"""

from __future__ import annotations

import asyncio
import collections
import contextlib
import inspect
import itertools
import json
import logging
import os
import time
from abc import ABC, abstractmethod
from collections.abc import Awaitable, Callable
from dataclasses import dataclass, field
from typing import Any, TypeVar

from pydantic import ValidationError

from shared.bus import keys
from shared.errors import BadMessage, BoundaryError, BusError, BusTimeout, FrankenBotError, RemoteError
from shared.messages import ErrorReply, LogEntry, Message, QueryLog

log = logging.getLogger("fb.bus")

M = TypeVar("M", bound=Message)
Handler = Callable[["Envelope"], Awaitable[None] | None]
QueryHandler = Callable[[Any], Awaitable[Message]]


@dataclass(frozen=True)
class Meta:
    """The attachment on every sample: who sent it, its per-publisher sequence number, when, and its schema."""

    source: str
    seq: int
    ts_ns: int
    schema: str

    def to_bytes(self) -> bytes:
        return json.dumps({"src": self.source, "seq": self.seq, "ts": self.ts_ns, "schema": self.schema}).encode()

    @classmethod
    def from_bytes(cls, raw: bytes | None) -> Meta | None:
        if not raw:
            return None
        try:
            d = json.loads(raw)
            return cls(source=str(d["src"]), seq=int(d["seq"]), ts_ns=int(d["ts"]), schema=str(d.get("schema", "")))
        except (ValueError, KeyError, TypeError):
            return None


@dataclass(frozen=True)
class Envelope:
    """One received sample: key, raw payload and attachment metadata."""

    key: str
    payload: bytes
    meta: Meta | None
    received_ns: int = field(default_factory=time.time_ns)

    def decode(self, model: type[M]) -> M:
        """Validate the payload as `model`, or raise BadMessage with a readable reason."""
        try:
            return model.model_validate_json(self.payload)
        except ValidationError as exc:
            problems = "; ".join(
                f"{'.'.join(str(p) for p in e['loc']) or '(payload)'}: {e['msg']}" for e in exc.errors()[:5]
            )
            raise BadMessage(f"{self.key}: not a valid {model.SCHEMA}: {problems}") from None


@dataclass
class BusStats:
    published: int = 0
    received: int = 0
    rejected: int = 0
    queries_served: int = 0


class Subscription:
    """A handler fed in arrival order from an inbox, drained by one task; cancelled on close.

    Zenoh's callback thread appends to the inbox and wakes the loop once per batch, not once per sample:
    a wake-up through the loop's self-pipe costs more than handling a small sample.
    """

    def __init__(self, bus: Bus, key_expr: str, handler: Handler) -> None:
        self.key_expr = key_expr
        self._bus = bus
        self._handler = handler
        self._loop = asyncio.get_running_loop()
        self._inbox: collections.deque[Envelope] = collections.deque()
        self._wake = asyncio.Event()
        self._wake_scheduled = False  # written by the callback thread, cleared on the loop
        self._idle = asyncio.Event()
        self._idle.set()
        self._task = self._loop.create_task(self._drain(), name=f"sub:{key_expr}")
        self.native: Any = None

    def feed(self, env: Envelope) -> None:
        """Hand a sample over, from the event loop's thread."""
        self._inbox.append(env)
        self._idle.clear()
        self._wake.set()

    def feed_threadsafe(self, env: Envelope) -> None:
        """Hand a sample over from any thread; never blocks, never calls Zenoh."""
        self._inbox.append(env)
        if not self._wake_scheduled:
            self._wake_scheduled = True
            self._loop.call_soon_threadsafe(self._on_wake)

    def _on_wake(self) -> None:
        self._wake_scheduled = False
        self._idle.clear()
        self._wake.set()

    async def idle(self) -> None:
        """Wait until every sample received so far has been handled."""
        await self._idle.wait()

    async def _drain(self) -> None:
        while True:
            if not self._inbox:
                self._idle.set()
                self._wake.clear()
                await self._wake.wait()
                continue
            env = self._inbox.popleft()
            self._bus.stats.received += 1
            try:
                result = self._handler(env)
                if inspect.isawaitable(result):
                    await result
            except BadMessage as exc:
                await self._bus.report("warning", str(exc), env.key)
            except asyncio.CancelledError:
                raise
            except Exception as exc:  # a handler bug must not kill the subscription
                log.exception("handler for %s failed", env.key)
                await self._bus.report("error", f"handler failed on {env.key}: {type(exc).__name__}: {exc}", env.key)

    async def close(self) -> None:
        self._task.cancel()
        with contextlib.suppress(asyncio.CancelledError):
            await self._task


class Bus(ABC):
    """What a service needs from the bus. ZenohBus is the real one; MemoryBus the fake."""

    def __init__(self, service: str, instance: str | None = None) -> None:
        self.service = keys.chunk(service)
        self.instance = keys.chunk(instance or str(os.getpid()))
        self.stats = BusStats()
        self._seq: dict[str, itertools.count[int]] = {}
        self._subs: list[Subscription] = []
        # Every key expression this bus subscribed to, queried and served: what a service reads of the bus.
        self.subscribed: list[str] = []
        self.queried: list[str] = []
        self.served: list[str] = []
        self.is_brain = self.service in keys.BRAIN_SERVICES

    def _check_boundary(self, key_expr: str, what: str) -> None:
        """The brain never reads the simulator's answer key: refuse before anything is declared or asked."""
        if self.is_brain and keys.is_sim_key(key_expr):
            raise BoundaryError(
                f"{self.service} may not {what} {key_expr!r}: fb/sim/** is the simulator's answer key, "
                "which the brain never reads"
            )

    @property
    def source(self) -> str:
        return f"{self.service}/{self.instance}"

    def _next_meta(self, key: str, schema: str) -> Meta:
        counter = self._seq.setdefault(key, itertools.count())
        return Meta(source=self.source, seq=next(counter), ts_ns=time.time_ns(), schema=schema)

    # -- publish / subscribe
    async def publish(self, key: str, msg: Message) -> None:
        """Publish a message; the attachment gets source, sequence number, timestamp and schema."""
        await self.publish_raw(key, msg.to_bytes(), msg.schema_id())

    async def publish_raw(self, key: str, payload: bytes, schema: str) -> None:
        meta = self._next_meta(key, schema)
        self._put(key, payload, meta)
        self.stats.published += 1

    @abstractmethod
    def _put(self, key: str, payload: bytes, meta: Meta) -> None: ...

    def subscribe(self, key_expr: str, handler: Handler) -> Subscription:
        self._check_boundary(key_expr, "subscribe to")
        if key_expr not in self.subscribed:
            self.subscribed.append(key_expr)
        sub = Subscription(self, key_expr, handler)
        self._declare_subscriber(sub)
        self._subs.append(sub)
        return sub

    @abstractmethod
    def _declare_subscriber(self, sub: Subscription) -> None: ...

    async def report(self, level: str, message: str, key: str | None = None) -> None:
        """Log a problem with something received, and publish it so it is visible and recorded."""
        self.stats.rejected += level != "info"
        getattr(log, level)("%s", message)
        if key is not None and keys.is_log_key(key):
            # A problem with a log entry is not published as another log entry: a handler on fb/** that
            # rejects log entries would otherwise feed itself forever.
            return
        entry = LogEntry(service=self.service, instance=self.instance, level=level, message=message, key=key)  # type: ignore[arg-type]
        try:
            await self.publish(keys.log(self.service, self.instance), entry)
        except BusError:
            log.exception("could not publish a log entry")

    # -- queries
    async def query(self, key: str, request: Message, reply_model: type[M], timeout: float) -> M:
        """Ask the queryable at `key`; raise BusTimeout, RemoteError, BadMessage (or BoundaryError)."""
        self._check_boundary(key, "query")
        if key not in self.queried:
            self.queried.append(key)
        raw = await self._get(key, request.to_bytes(), self._next_meta(key, request.schema_id()), timeout)
        if raw is None:
            raise BusTimeout(f"no answer from {key} within {timeout:.1f} s: is that service running?")
        env = Envelope(key=key, payload=raw[0], meta=Meta.from_bytes(raw[1]))
        if env.meta is not None and env.meta.schema == ErrorReply.schema_id():
            err = env.decode(ErrorReply)
            raise RemoteError(err.code, err.message)
        return env.decode(reply_model)

    @abstractmethod
    async def _get(self, key: str, payload: bytes, meta: Meta, timeout: float) -> tuple[bytes, bytes | None] | None: ...

    def serve(self, key: str, request_model: type[M], handler: Callable[[M], Awaitable[Message]]) -> None:
        """Answer queries on `key`. Errors become ErrorReply messages, never tracebacks."""
        self._check_boundary(key, "serve")  # a queryable receives the requests sent to its key
        self.served.append(key)

        async def answer(payload: bytes) -> tuple[bytes, Meta]:
            t0 = time.perf_counter()
            env = Envelope(key=key, payload=payload, meta=None)
            request: Message | None = None
            try:
                request = env.decode(request_model)
                reply: Message = await handler(request)  # type: ignore[arg-type]
            except BadMessage as exc:
                reply = ErrorReply(code="bad_request", message=str(exc))
                await self.report("warning", str(exc), key)
            except FrankenBotError as exc:
                reply = ErrorReply(code=type(exc).__name__, message=str(exc))
            except Exception as exc:
                log.exception("query handler for %s failed", key)
                reply = ErrorReply(code="internal", message=f"{type(exc).__name__}: {exc}")
                await self.report("error", f"query handler for {key} failed: {exc}", key)
            self.stats.queries_served += 1
            entry = QueryLog(
                key=key,
                request_schema=request_model.schema_id(),
                request=request.model_dump(mode="json")
                if request is not None
                else {"raw": payload[:512].decode(errors="replace")},
                reply_schema=reply.schema_id(),
                reply=_loggable(reply),
                latency_s=time.perf_counter() - t0,
            )
            await self.publish(keys.rpc_log(key), entry)
            return reply.to_bytes(), self._next_meta(key, reply.schema_id())

        self._declare_queryable(key, answer)

    @abstractmethod
    def _declare_queryable(self, key: str, answer: Callable[[bytes], Awaitable[tuple[bytes, Meta]]]) -> None: ...

    # -- liveliness
    @abstractmethod
    def declare_token(self, key: str) -> None: ...

    @abstractmethod
    async def alive(self, key_expr: str, timeout: float = 1.0) -> list[str]:
        """Keys of the liveliness tokens alive now."""

    async def close(self) -> None:
        for sub in self._subs:
            await sub.close()
        self._close()
        self._subs.clear()

    @abstractmethod
    def _close(self) -> None: ...


def _loggable(reply: Message) -> dict[str, Any]:
    """The reply as recorded in the rpc log; a camera image is shortened (it is on the camera keys)."""
    data = reply.model_dump(mode="json")
    for k, v in list(data.items()):
        if isinstance(v, str) and len(v) > 4096:
            data[k] = f"<{len(v)} characters>"
    return data
