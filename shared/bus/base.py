"""The bus FrankenBot services speak: its asyncio interface, the envelope of a sample and its attachment.

Zenoh's Python API is callback-based. Callbacks here only copy the sample's bytes and hand them to the
event loop with `call_soon_threadsafe`; they never block and never call Zenoh. Each subscription feeds a
bounded inbox drained by one task, so a handler sees samples in arrival order.

Garbage on the bus is never fatal. A sample that is malformed (too large, an attachment that is not ours, a
payload its handler's model refuses: bad JSON, another message type, missing fields) is counted on the key
expression it came in on, logged at most once per `BusLimits.problem_log_s` per key, and dropped; a malformed
query gets an ErrorReply. The counts go out in the service's heartbeat.
"""

from __future__ import annotations

import asyncio
import collections
import contextlib
import dataclasses
import inspect
import itertools
import json
import logging
import os
import threading
import time
from abc import ABC, abstractmethod
from collections.abc import Awaitable, Callable, Iterator
from dataclasses import dataclass, field
from typing import Any, Literal, TypeVar

from pydantic import ValidationError

from shared.bus import keys, roles
from shared.bus.limits import BusLimits, ProblemLog
from shared.bus.roles import Role
from shared.bus.seal import Seal
from shared.errors import BadMessage, BusError, BusTimeout, FrankenBotError, RemoteError
from shared.messages import ErrorReply, LogEntry, Message, QueryLog

log = logging.getLogger("fb.bus")

M = TypeVar("M", bound=Message)
Handler = Callable[["Envelope"], Awaitable[None] | None]
QueryHandler = Callable[[Any], Awaitable[Message]]
Answer = Callable[[bytes, bytes | None], Awaitable[tuple[bytes, "Meta"]]]  # a queryable's: payload, attachment


@dataclass(frozen=True)
class Meta:
    """The attachment on every sample: who sent it, its per-publisher sequence number, when, and its schema; the
    simulator's seal on what it sends under fb/sim/** (shared.bus.seal)."""

    source: str
    seq: int
    ts_ns: int
    schema: str
    seal: str = ""

    def to_bytes(self) -> bytes:
        d: dict[str, Any] = {"src": self.source, "seq": self.seq, "ts": self.ts_ns, "schema": self.schema}
        if self.seal:
            d["seal"] = self.seal
        return json.dumps(d).encode()

    @classmethod
    def from_bytes(cls, raw: bytes | None) -> Meta | None:
        if not raw:
            return None
        try:
            d = json.loads(raw)
            return cls(
                source=str(d["src"]),
                seq=int(d["seq"]),
                ts_ns=int(d["ts"]),
                schema=str(d.get("schema", "")),
                seal=str(d.get("seal", "")),
            )
        except (ValueError, KeyError, TypeError):
            return None


@dataclass(frozen=True)
class Envelope:
    """One received sample: key, raw payload and attachment metadata.

    `problem` says why the sample is malformed before any model reads it (an attachment that is not ours, a
    payload over the size limit); such a sample never reaches a handler.
    """

    key: str
    payload: bytes
    meta: Meta | None
    received_ns: int = field(default_factory=time.time_ns)
    problem: str = ""

    @classmethod
    def received(cls, key: str, payload: bytes, attachment: bytes | None) -> Envelope:
        """A sample as it came off the bus. No attachment is accepted (a foreign tool's put); an unreadable one is
        a problem."""
        meta = Meta.from_bytes(attachment)
        problem = ""
        if attachment and meta is None:
            problem = f"{key}: the attachment is not a FrankenBot one (src, seq, ts, schema): {attachment[:80]!r}"
        return cls(key=key, payload=payload, meta=meta, problem=problem)

    def oversized(self, limit: int) -> Envelope:
        """This sample without its payload, marked malformed for being over `limit` bytes."""
        size = len(self.payload)
        problem = f"{self.key}: a payload of {size} bytes is over the limit of {limit} (FB_BUS_MAX_PAYLOAD_BYTES)"
        return dataclasses.replace(self, payload=b"", problem=problem)

    def decode(self, model: type[M]) -> M:
        """Validate the payload as `model`, or raise BadMessage with a readable reason.

        A sample whose attachment names another message type is refused before its payload is read.
        """
        if self.problem:
            raise BadMessage(self.problem)
        if self.meta is not None and self.meta.schema:
            name = self.meta.schema.partition("/")[0]
            if name != model.SCHEMA:
                raise BadMessage(f"{self.key}: a {self.meta.schema} where a {model.SCHEMA} belongs")
        try:
            return model.model_validate_json(self.payload)
        except ValidationError as exc:
            problems = "; ".join(
                f"{'.'.join(str(p) for p in e['loc']) or '(payload)'}: {e['msg']}" for e in exc.errors()[:5]
            )
            raise BadMessage(f"{self.key}: not a valid {model.SCHEMA}: {problems}") from None


@dataclass
class BusStats:
    """Totals since the bus opened; what the heartbeat's `counters` say (with `dropped`, summed over inboxes)."""

    published: int = 0
    received: int = 0
    rejected: int = 0  # malformed samples and queries, and handlers that failed
    malformed: int = 0
    handler_errors: int = 0
    queries_served: int = 0


class Subscription:
    """A handler fed in arrival order from a bounded inbox, drained by one task; cancelled on close.

    Zenoh's callback thread appends to the inbox and wakes the loop once per batch, not once per sample:
    a wake-up through the loop's self-pipe costs more than handling a small sample. When the inbox is full
    (in samples or in bytes) the oldest sample is dropped (a controller wants the newest state) and counted in
    `dropped`.
    """

    def __init__(self, bus: Bus, key_expr: str, handler: Handler, maxlen: int | None = None) -> None:
        self.key_expr = key_expr
        self.maxlen = maxlen or bus.limits.inbox
        self.max_bytes = bus.limits.inbox_bytes
        self.dropped = 0  # written under the lock, by whichever thread feeds
        self._bytes = 0
        self._closed = False
        self._bus = bus
        self._handler = handler
        self._max_payload = bus.limits.max_payload_bytes
        self._loop = asyncio.get_running_loop()
        self._inbox: collections.deque[Envelope] = collections.deque()
        self._lock = threading.Lock()
        self._dropped_logged = 0
        self._wake = asyncio.Event()
        self._wake_scheduled = False  # written by the callback thread, cleared on the loop
        self._idle = asyncio.Event()
        self._idle.set()
        self._task = self._loop.create_task(self._drain(), name=f"sub:{key_expr}")
        self.native: Any = None

    def _push(self, env: Envelope) -> None:
        if len(env.payload) > self._max_payload:
            env = env.oversized(self._max_payload)  # its bytes are not kept while it waits
        with self._lock:
            self._inbox.append(env)
            self._bytes += len(env.payload)
            while len(self._inbox) > self.maxlen or (self._bytes > self.max_bytes and len(self._inbox) > 1):
                self._bytes -= len(self._inbox.popleft().payload)
                self.dropped += 1

    def feed(self, env: Envelope) -> None:
        """Hand a sample over, from the event loop's thread."""
        self._push(env)
        self._idle.clear()
        self._wake.set()

    def feed_threadsafe(self, env: Envelope) -> None:
        """Hand a sample over from any thread; never blocks, never calls Zenoh."""
        if self._closed:
            return  # Zenoh may still call back while the subscriber is being undeclared
        self._push(env)
        if not self._wake_scheduled:
            self._wake_scheduled = True
            try:
                self._loop.call_soon_threadsafe(self._on_wake)
            except RuntimeError:  # the loop has closed under a late sample
                self._closed = True

    def _on_wake(self) -> None:
        self._wake_scheduled = False
        self._idle.clear()
        self._wake.set()

    async def idle(self) -> None:
        """Wait until every sample received so far has been handled."""
        await self._idle.wait()

    async def _drain(self) -> None:
        while True:
            with self._lock:
                env = self._inbox.popleft() if self._inbox else None
                if env is not None:
                    self._bytes -= len(env.payload)
                dropped = self.dropped
            if dropped != self._dropped_logged and self._bus.problem_due("dropped", self.key_expr):
                await self._bus.report(
                    "warning",
                    f"{self.key_expr}: {dropped - self._dropped_logged} samples dropped ({dropped} in all), its inbox "
                    f"({self.maxlen} samples, FB_BUS_INBOX; {self.max_bytes} bytes, FB_BUS_INBOX_BYTES) was full: "
                    "the handler is slower than they arrive",
                    self.key_expr,
                )
                self._dropped_logged = dropped
            if env is None:
                self._idle.set()
                self._wake.clear()
                await self._wake.wait()
                continue
            self._bus.stats.received += 1
            if env.problem:
                await self._bus.problem("malformed", self.key_expr, env.problem, key=env.key)
                continue
            try:
                result = self._handler(env)
                if inspect.isawaitable(result):
                    await result
            except BadMessage as exc:
                await self._bus.problem("malformed", self.key_expr, str(exc), key=env.key)
            except asyncio.CancelledError:
                raise
            except Exception as exc:  # a handler bug must not kill the subscription
                message = f"handler failed on {env.key}: {type(exc).__name__}: {exc}"
                await self._bus.problem("failed", self.key_expr, message, exc=exc, key=env.key)

    async def close(self) -> None:
        self._closed = True
        self._task.cancel()
        with contextlib.suppress(asyncio.CancelledError):
            await self._task


class Bus(ABC):
    """What a service needs from the bus. ZenohBus is the real one; MemoryBus the fake.

    `role` is the service's (its class's ROLE, as the service shell passes it); a bus opened without one is a
    brain's. A brain's bus refuses, with a BoundaryError naming the service and the key expression, to
    subscribe to, query, serve, publish on, or use liveliness on anything that intersects fb/sim/**: every
    way to the bus goes through one of those methods, and each checks before it declares, sends or asks.
    """

    def __init__(
        self,
        service: str,
        instance: str | None = None,
        limits: BusLimits | None = None,
        clock: Callable[[], float] | None = None,
        role: Role = Role.BRAIN,
    ) -> None:
        self.service = keys.chunk(service)
        self.instance = keys.chunk(instance or str(os.getpid()))
        self.limits = limits or BusLimits()
        self.stats = BusStats()
        # Malformed samples and queries by the key expression they came in on (a subscription's, or a served key).
        self.malformed: dict[str, int] = {}
        self._problems = ProblemLog(self.limits.problem_log_s, clock or time.monotonic)
        self._seq: dict[str, itertools.count[int]] = {}
        self.sent: collections.Counter[str] = collections.Counter()  # samples put (or begun to be) per key
        self._subs: list[Subscription] = []
        # Every key expression this bus subscribed to, queried and served: what a service reads of the bus.
        self.subscribed: list[str] = []
        self.queried: list[str] = []
        self.served: list[str] = []
        self.role = Role(role)
        # The simulator's seal (shared.bus.seal): set, every sample put and reply served under fb/sim/** is sealed.
        self.sealer: Seal | None = None
        # Puts and queries under way: a lock-step member is not done with a point while it still sends or asks.
        self.in_flight = 0
        self.on_settled: list[Callable[[], None]] = []  # called each time the last put or query under way ends

    @contextlib.contextmanager
    def _in_flight(self) -> Iterator[None]:
        self.in_flight += 1
        try:
            yield
        finally:
            self.in_flight -= 1
            if self.in_flight == 0:
                for fn in self.on_settled:
                    fn()

    @property
    def is_brain(self) -> bool:
        return self.role is Role.BRAIN

    def _check_boundary(self, key_expr: str, what: str) -> None:
        """The brain never reads or writes the simulator's answer key: refuse before anything is declared or sent."""
        roles.check(self.service, self.role, key_expr, what)

    @property
    def source(self) -> str:
        return f"{self.service}/{self.instance}"

    def _next_meta(self, key: str, schema: str, payload: bytes | None = None) -> Meta:
        counter = self._seq.setdefault(key, itertools.count())
        self.sent[key] += 1
        seal = ""
        if self.sealer is not None and payload is not None and keys.is_sim_key(key):
            seal = self.sealer.sign(key, schema, payload)
        return Meta(source=self.source, seq=next(counter), ts_ns=time.time_ns(), schema=schema, seal=seal)

    # -- publish / subscribe
    async def publish(self, key: str, msg: Message) -> None:
        """Publish a message; the attachment gets source, sequence number, timestamp and schema."""
        await self.publish_raw(key, msg.to_bytes(), msg.schema_id())

    async def publish_raw(self, key: str, payload: bytes, schema: str) -> None:
        self._check_boundary(key, "publish on")
        meta = self._next_meta(key, schema, payload)
        with self._in_flight():
            await self._put(key, payload, meta)
        self.stats.published += 1

    @abstractmethod
    async def _put(self, key: str, payload: bytes, meta: Meta) -> None:
        """Put a sample on the bus; may wait for room, never blocks the event loop."""

    def subscribe(self, key_expr: str, handler: Handler, inbox: int | None = None) -> Subscription:
        """Feed `handler` every sample on `key_expr`, in order, from an inbox of `inbox` samples (default:
        the bus's limit). A BadMessage from the handler counts the sample as malformed."""
        self._check_boundary(key_expr, "subscribe to")
        if key_expr not in self.subscribed:
            self.subscribed.append(key_expr)
        sub = Subscription(self, key_expr, handler, inbox)
        self._declare_subscriber(sub)
        self._subs.append(sub)
        return sub

    @abstractmethod
    def _declare_subscriber(self, sub: Subscription) -> None: ...

    # -- problems with what was received
    def dropped(self) -> dict[str, int]:
        """Samples dropped from full inboxes, by key expression."""
        out: dict[str, int] = {}
        for sub in self._subs:
            if sub.dropped:
                out[sub.key_expr] = out.get(sub.key_expr, 0) + sub.dropped
        return out

    def counters(self) -> dict[str, int]:
        """The heartbeat's counters: the totals of `stats`, and `dropped` summed over the inboxes."""
        return {**vars(self.stats), "dropped": sum(self.dropped().values())}

    async def problem(
        self,
        kind: Literal["malformed", "failed"],
        key_expr: str,
        message: str,
        exc: BaseException | None = None,
        key: str | None = None,
    ) -> None:
        """Count a problem with what came in on `key_expr` (the sample's own `key`, where there is one); log it
        and publish a LogEntry only if none of this kind was logged for that key expression within the period."""
        self.stats.rejected += 1
        if kind == "malformed":
            self.malformed[key_expr] = self.malformed.get(key_expr, 0) + 1
            self.stats.malformed += 1
        else:
            self.stats.handler_errors += 1
        unlogged = self._problems.due((kind, key_expr))
        if unlogged is None:
            return
        if unlogged:
            message += f" (and {unlogged} more on {key_expr} since the last report)"
        if exc is not None:
            log.error("%s", message, exc_info=exc)
        await self.report("error" if kind == "failed" else "warning", message, key or key_expr, logged=exc is not None)

    def problem_due(self, kind: str, key_expr: str) -> bool:
        """Whether a problem of this kind on `key_expr` is to be logged now (once per period per key)."""
        return self._problems.due((kind, key_expr)) is not None

    async def report(self, level: str, message: str, key: str | None = None, logged: bool = False) -> None:
        """Log a problem with something received, and publish it so it is visible and recorded."""
        if not logged:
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
    async def query(
        self,
        key: str,
        request: Message,
        reply_model: type[M],
        timeout: float,
        check: Callable[[Envelope], None] | None = None,
    ) -> M:
        """Ask the queryable at `key`; raise BusTimeout, RemoteError, BadMessage (or BoundaryError). `check` sees
        the reply as received, before anything reads it, and may refuse it (with a BadMessage, say)."""
        env = await self.query_raw(key, request.to_bytes(), request.schema_id(), timeout)
        if check is not None:
            check(env)
        if env.meta is not None and env.meta.schema == ErrorReply.schema_id():
            err = env.decode(ErrorReply)
            raise RemoteError(err.code, err.message)
        return env.decode(reply_model)

    async def query_raw(self, key: str, payload: bytes, schema: str, timeout: float) -> Envelope:
        """Ask the queryable at `key` with any payload; the reply as received. Raises BusTimeout."""
        self._check_boundary(key, "query")
        if key not in self.queried:
            self.queried.append(key)
        with self._in_flight():
            raw = await self._get(key, payload, self._next_meta(key, schema), timeout)
        if raw is None:
            raise BusTimeout(f"no answer from {key} within {timeout:.1f} s: is that service running?")
        return Envelope.received(key, raw[0], raw[1])

    @abstractmethod
    async def _get(self, key: str, payload: bytes, meta: Meta, timeout: float) -> tuple[bytes, bytes | None] | None: ...

    def serve(self, key: str, request_model: type[M], handler: Callable[[M], Awaitable[Message]]) -> None:
        """Answer queries on `key`. Every query gets a reply: a malformed one an ErrorReply `bad_request` (counted
        like a malformed sample), a failing handler an ErrorReply naming the error, never a traceback."""
        self._check_boundary(key, "serve")  # a queryable receives the requests sent to its key
        self.served.append(key)

        async def answer(payload: bytes, attachment: bytes | None) -> tuple[bytes, Meta]:
            t0 = time.perf_counter()
            env = Envelope.received(key, payload, attachment)
            if len(payload) > self.limits.max_payload_bytes:
                env = env.oversized(self.limits.max_payload_bytes)
            request: Message | None = None
            try:
                request = env.decode(request_model)
                reply: Message = await handler(request)  # type: ignore[arg-type]
            except BadMessage as exc:
                reply = ErrorReply(code="bad_request", message=str(exc))
                await self.problem("malformed", key, str(exc))
            except FrankenBotError as exc:
                reply = ErrorReply(code=type(exc).__name__, message=str(exc))
            except Exception as exc:
                reply = ErrorReply(code="internal", message=f"{type(exc).__name__}: {exc}")
                await self.problem("failed", key, f"query handler for {key} failed: {exc}", exc=exc)
            self.stats.queries_served += 1
            entry = QueryLog(
                key=key,
                request_schema=request_model.schema_id(),
                request=request.model_dump(mode="json")
                if request is not None
                else {"raw": env.payload[:512].decode(errors="replace")},
                reply_schema=reply.schema_id(),
                reply=_loggable(reply),
                latency_s=time.perf_counter() - t0,
            )
            await self.publish(keys.rpc_log(key), entry)
            body = reply.to_bytes()
            return body, self._next_meta(key, reply.schema_id(), body)

        self._declare_queryable(key, answer)

    def error_reply(self, key: str, code: str, message: str) -> tuple[bytes, Meta]:
        """An ErrorReply and its attachment, for a query that could not be answered otherwise."""
        reply = ErrorReply(code=code, message=message)
        body = reply.to_bytes()
        return body, self._next_meta(key, reply.schema_id(), body)

    @abstractmethod
    def _declare_queryable(self, key: str, answer: Answer) -> None: ...

    # -- liveliness
    def declare_token(self, key: str) -> None:
        """Declare a liveliness token on `key`, alive until the bus closes."""
        self._check_boundary(key, "declare a liveliness token on")
        self._declare_token(key)

    @abstractmethod
    def _declare_token(self, key: str) -> None: ...

    def watch_alive(
        self,
        key_expr: str,
        on_change: Callable[[str, bool], None],
        on_unseen: Callable[[str], None] | None = None,
    ) -> None:
        """Call `on_change(key, alive)` on the loop for each token alive now (history), then each appearing or gone.

        A token withdrawn because this session lost its own router (it died, or the link to it) says nothing of the
        token's service, which may run on: with `on_unseen`, such a withdrawal is `on_unseen(key)`, not
        `on_change(key, False)`. The token comes back as `on_change(key, True)` once the session is linked again
        (`linked`)."""
        self._check_boundary(key_expr, "watch the liveliness of")
        self._watch_alive(key_expr, on_change, on_unseen or (lambda key: on_change(key, False)))

    @abstractmethod
    def _watch_alive(
        self, key_expr: str, on_change: Callable[[str, bool], None], on_unseen: Callable[[str], None]
    ) -> None: ...

    def linked(self) -> bool:
        """Whether this session is connected to a router now (a bus with no router to lose is always linked)."""
        return True

    async def alive(self, key_expr: str, timeout: float = 1.0) -> list[str]:
        """Keys of the liveliness tokens alive now."""
        self._check_boundary(key_expr, "ask the liveliness of")
        return await self._alive(key_expr, timeout)

    @abstractmethod
    async def _alive(self, key_expr: str, timeout: float) -> list[str]: ...

    async def close(self) -> None:
        for sub in self._subs:
            await sub.close()
        await self._flush()
        self._close()
        self._subs.clear()

    @abstractmethod
    async def _flush(self) -> None:
        """Wait (a bounded time) until what was published has left."""

    @abstractmethod
    def _close(self) -> None: ...


def _loggable(reply: Message) -> dict[str, Any]:
    """The reply as recorded in the rpc log; a camera image is shortened (it is on the camera keys)."""
    data = reply.model_dump(mode="json")
    for k, v in list(data.items()):
        if isinstance(v, str) and len(v) > 4096:
            data[k] = f"<{len(v)} characters>"
    return data
