"""The bus FrankenBot services speak: an asyncio interface, its Zenoh implementation and the envelope of a sample.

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

from shared import keys
from shared.errors import BadMessage, BusError, BusTimeout, FrankenBotError, RemoteError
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
    """What a service needs from the bus. ZenohBus is the real one; shared.bus_memory.MemoryBus the fake."""

    def __init__(self, service: str, instance: str | None = None) -> None:
        self.service = keys.chunk(service)
        self.instance = keys.chunk(instance or str(os.getpid()))
        self.stats = BusStats()
        self._seq: dict[str, itertools.count[int]] = {}
        self._subs: list[Subscription] = []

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
        """Ask the queryable at `key`; raise BusTimeout, RemoteError or BadMessage."""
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


# ---------------------------------------------------------------- Zenoh
def zenoh_config(mode: str, endpoints: list[str]) -> Any:
    """A Zenoh config: routers listen on `endpoints`, clients connect to them; multicast scouting off."""
    import zenoh

    conf = zenoh.Config()
    conf.insert_json5("mode", json.dumps(mode))
    conf.insert_json5("listen/endpoints" if mode == "router" else "connect/endpoints", json.dumps(endpoints))
    conf.insert_json5("scouting/multicast/enabled", "false")
    return conf


async def open_zenoh(mode: str, endpoints: list[str], timeout_s: float) -> Any:
    """Open a Zenoh session, retrying while the router is not up yet."""
    import zenoh

    deadline = time.monotonic() + timeout_s
    while True:
        try:
            return await asyncio.to_thread(zenoh.open, zenoh_config(mode, endpoints))
        except zenoh.ZError as exc:
            if time.monotonic() > deadline:
                raise BusError(f"cannot reach the Zenoh router at {', '.join(endpoints)}: {exc}") from None
            await asyncio.sleep(0.2)


class ZenohBus(Bus):
    """The bus over a Zenoh session (client mode, connected to the router)."""

    def __init__(self, session: Any, service: str, instance: str | None = None) -> None:
        super().__init__(service, instance)
        import zenoh

        self._zenoh = zenoh
        self._session = session
        self._loop = asyncio.get_running_loop()
        self._publishers: dict[str, Any] = {}
        self._entities: list[Any] = []
        self._tasks: set[asyncio.Task[None]] = set()

    @classmethod
    async def connect(
        cls, service: str, endpoints: list[str], timeout_s: float = 20.0, instance: str | None = None
    ) -> ZenohBus:
        session = await open_zenoh("client", endpoints, timeout_s)
        return cls(session, service, instance)

    def _put(self, key: str, payload: bytes, meta: Meta) -> None:
        pub = self._publishers.get(key)
        if pub is None:
            # BLOCK: what the recorder must keep is never dropped under congestion.
            pub = self._session.declare_publisher(
                key,
                encoding=self._zenoh.Encoding.APPLICATION_JSON,
                congestion_control=self._zenoh.CongestionControl.BLOCK,
            )
            self._publishers[key] = pub
        pub.put(payload, attachment=meta.to_bytes())

    def _declare_subscriber(self, sub: Subscription) -> None:
        def on_sample(sample: Any) -> None:
            att = sample.attachment
            env = Envelope(
                key=str(sample.key_expr),
                payload=sample.payload.to_bytes(),
                meta=Meta.from_bytes(att.to_bytes() if att is not None else None),
            )
            sub.feed_threadsafe(env)

        sub.native = self._session.declare_subscriber(sub.key_expr, on_sample)
        self._entities.append(sub.native)

    async def _get(self, key: str, payload: bytes, meta: Meta, timeout: float) -> tuple[bytes, bytes | None] | None:
        def blocking_get() -> tuple[bytes, bytes | None] | None:
            for reply in self._session.get(key, payload=payload, attachment=meta.to_bytes(), timeout=timeout):
                if reply.ok is not None:
                    att = reply.ok.attachment
                    return reply.ok.payload.to_bytes(), att.to_bytes() if att is not None else None
                # Our queryables answer errors as ErrorReply samples; an error reply is Zenoh's own, e.g.
                # "Timeout" when the queryable did not answer in time: that is a BusTimeout, not a bad reply.
                log.debug("error reply from %s: %r", key, reply.err.payload.to_bytes()[:200])
            return None

        return await asyncio.to_thread(blocking_get)

    def _declare_queryable(self, key: str, answer: Callable[[bytes], Awaitable[tuple[bytes, Meta]]]) -> None:
        loop = self._loop

        async def respond(query: Any, payload: bytes) -> None:
            try:
                body, meta = await answer(payload)
                query.reply(key, body, attachment=meta.to_bytes())
            finally:
                query.drop()  # finalizes the query: the asker stops waiting

        def spawn(query: Any, payload: bytes) -> None:
            task = loop.create_task(respond(query, payload))
            self._tasks.add(task)
            task.add_done_callback(self._tasks.discard)

        def on_query(query: Any) -> None:
            payload = query.payload.to_bytes() if query.payload is not None else b""
            loop.call_soon_threadsafe(spawn, query, payload)

        self._entities.append(self._session.declare_queryable(key, on_query))

    def declare_token(self, key: str) -> None:
        self._entities.append(self._session.liveliness().declare_token(key))

    async def alive(self, key_expr: str, timeout: float = 1.0) -> list[str]:
        def blocking() -> list[str]:
            return [str(r.ok.key_expr) for r in self._session.liveliness().get(key_expr, timeout=timeout) if r.ok]

        return await asyncio.to_thread(blocking)

    def _close(self) -> None:
        for entity in reversed(self._entities):
            with contextlib.suppress(Exception):  # already undeclared by a closing session
                entity.undeclare()
        self._entities.clear()
        for pub in self._publishers.values():
            with contextlib.suppress(Exception):
                pub.undeclare()
        self._publishers.clear()
        self._session.close()
