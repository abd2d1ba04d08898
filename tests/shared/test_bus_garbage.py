"""Garbage on the bus: every kind of malformed sample and query is counted per key, logged once per period and
dropped, and the service goes on; inboxes are bounded; a blocked put never blocks the event loop.

Each bus case runs on the in-memory bus and (mark `bus`) on a real Zenoh router on loopback. The clock of the
reports is injected, so a minute passes in no time.
"""

from __future__ import annotations

import asyncio
import threading
import time
from collections.abc import AsyncIterator, Callable
from dataclasses import dataclass

import pytest
import zenoh

from shared.bus import Bus, Envelope, MemoryBus, MemoryHub, ZenohBus, keys
from shared.bus.limits import BusLimits, ProblemLog
from shared.bus.sender import Sender
from shared.bus.service import heartbeat_loop
from shared.errors import RemoteError
from shared.messages import ErrorReply, EStop, Heartbeat, LogEntry, Observation, ObserveRequest, TaskEvent
from tests.shared.test_bus_contract import WAIT_S, eventually, uid

LIMITS = BusLimits(inbox=5, outbox=100, max_payload_bytes=64 << 10, problem_log_s=60.0)


class Clock:
    def __init__(self) -> None:
        self.now = 1000.0

    def __call__(self) -> float:
        return self.now


@dataclass
class Pair:
    """`a` speaks (and can put raw bytes with any attachment, as a foreign tool would), `b` listens."""

    a: Bus
    b: Bus
    clock: Clock
    put_raw: Callable[[str, bytes, bytes | None], None]


@pytest.fixture(params=["memory", pytest.param("zenoh", marks=pytest.mark.bus)])
async def pair(request: pytest.FixtureRequest) -> AsyncIterator[Pair]:
    clock = Clock()
    if request.param == "zenoh":
        endpoint = request.getfixturevalue("zenoh_router")
        a: Bus = await ZenohBus.connect("svc-a", [endpoint], 10)
        b: Bus = await ZenohBus.connect("svc-b", [endpoint], 10, limits=LIMITS, clock=clock)
        session = a._session  # type: ignore[attr-defined]

        def put_raw(key: str, payload: bytes, attachment: bytes | None) -> None:
            session.put(key, payload, attachment=attachment, congestion_control=zenoh.CongestionControl.BLOCK)
    else:
        hub = MemoryHub()
        a, b = MemoryBus(hub, "svc-a"), MemoryBus(hub, "svc-b", limits=LIMITS, clock=clock)
        put_raw = hub.put_raw
    try:
        yield Pair(a, b, clock, put_raw)
    finally:
        await a.close()
        await b.close()


class Decoder:
    """A handler that decodes every sample as a TaskEvent, as a service's handler does."""

    def __init__(self) -> None:
        self.events: list[TaskEvent] = []

    def __call__(self, env: Envelope) -> None:
        self.events.append(env.decode(TaskEvent))


async def listening(pair: Pair, key: str, decoder: Decoder) -> None:
    """Publish a good event until the decoder has one: the route from `a` to `b` is up."""
    deadline = time.monotonic() + WAIT_S
    while not decoder.events:
        assert time.monotonic() < deadline, f"the subscriber never matched {key}"
        await pair.a.publish(key, TaskEvent(task_id="probe", kind="info"))
        await asyncio.sleep(0.01)


def log_entries(envs: list[Envelope]) -> list[LogEntry]:
    return [e.decode(LogEntry) for e in envs if e.meta and e.meta.schema == LogEntry.schema_id()]


GOOD = TaskEvent(task_id="t", kind="info", message="good")
GARBAGE: list[tuple[str, bytes, bytes | None]] = [
    ("bad JSON", b"{not json", None),
    ("a JSON array", b"[1, 2]", None),
    ("an unknown field", b'{"task_id": "t", "kind": "info", "colour": "red"}', None),
    ("a missing field", b'{"task_id": "t"}', None),
    ("a wrong type", b'{"task_id": "t", "kind": 3}', None),
    ("not UTF-8", b"\xff\xfe\x00", None),
    ("another message type", EStop(reason="home").to_bytes(), None),
    ("another type in its attachment", GOOD.to_bytes(), b'{"src": "x/1", "seq": 0, "ts": 0, "schema": "fb.EStop/1"}'),
    ("an attachment that is not ours", GOOD.to_bytes(), b"\x00garbage"),
    ("a huge payload", b'{"task_id": "' + b"x" * (100 << 10) + b'", "kind": "info"}', None),
]


async def test_every_kind_of_garbage_is_counted_logged_once_and_dropped(pair: Pair) -> None:
    key = keys.task_event("t-" + uid())
    decoder = Decoder()
    pair.b.subscribe(key, decoder, inbox=100)  # room for all of it: nothing is dropped here
    logs: list[Envelope] = []
    pair.a.subscribe(keys.log(pair.b.service, pair.b.instance), logs.append)
    await listening(pair, key, decoder)
    before = len(decoder.events)

    for _, payload, attachment in GARBAGE:
        pair.put_raw(key, payload, attachment)
    await pair.a.publish(key, GOOD)
    await eventually(lambda: len(decoder.events) > before, "the good event after the garbage")

    assert decoder.events[before:] == [GOOD], "garbage reached the handler"
    assert pair.b.malformed == {key: len(GARBAGE)}
    assert pair.b.stats.malformed == len(GARBAGE) and pair.b.stats.rejected == len(GARBAGE)
    assert pair.b.counters()["malformed"] == len(GARBAGE)
    await eventually(lambda: len(log_entries(logs)) >= 1, "the report")
    first = log_entries(logs)
    assert len(first) == 1, [e.message for e in first]  # within the period: counted, not logged again
    assert first[0].key == key and first[0].level == "warning" and "fb.TaskEvent" in first[0].message

    pair.clock.now += 61  # a minute on: the next one is logged, with how many were not
    pair.put_raw(key, b"{not json", None)
    await eventually(lambda: len(log_entries(logs)) == 2, "the next period's report")
    assert f"and {len(GARBAGE) - 1} more on {key}" in log_entries(logs)[1].message
    assert pair.b.malformed == {key: len(GARBAGE) + 1}


@pytest.mark.parametrize(("what", "payload", "attachment"), GARBAGE, ids=[g[0] for g in GARBAGE])
async def test_each_kind_of_garbage_says_what_is_wrong(what: str, payload: bytes, attachment: bytes | None) -> None:
    hub = MemoryHub()
    bus = MemoryBus(hub, "svc", limits=LIMITS)
    logs: list[Envelope] = []
    bus.subscribe(keys.log(bus.service, bus.instance), logs.append)
    bus.subscribe(keys.task_event("t"), Decoder())
    hub.put_raw(keys.task_event("t"), payload, attachment)
    await eventually(lambda: bool(log_entries(logs)), "the report")
    message = log_entries(logs)[0].message
    assert message.startswith("fb/task/t/event: ") and "Traceback" not in message
    assert any(word in message for word in ("fb.TaskEvent", "attachment", "FB_BUS_MAX_PAYLOAD_BYTES")), message
    await bus.close()


async def test_garbage_on_a_queryable_gets_a_readable_error_at_once(pair: Pair) -> None:
    key = keys.perception_observe("r-" + uid())
    asked: list[ObserveRequest] = []

    async def observe(req: ObserveRequest) -> Observation:
        asked.append(req)
        return Observation(robot="r", sim_time=0.0, objects=[])

    pair.b.serve(key, ObserveRequest, observe)
    deadline = time.monotonic() + WAIT_S
    while True:  # until the queryable is reachable
        try:
            await pair.a.query(key, ObserveRequest(image=False), Observation, timeout=1.0)
            break
        except Exception:
            assert time.monotonic() < deadline
            await asyncio.sleep(0.02)

    for payload, schema in [
        (b"{not json", "fb.ObserveRequest/1"),
        (b'{"image": "yes please"}', "fb.ObserveRequest/1"),
        (ObserveRequest().to_bytes(), "fb.EStop/1"),
        (b'{"image": true, "pad": "' + b"x" * (100 << 10) + b'"}', "fb.ObserveRequest/1"),
    ]:
        env = await pair.a.query_raw(key, payload, schema, timeout=WAIT_S)
        assert env.meta is not None and env.meta.schema == ErrorReply.schema_id()
        err = env.decode(ErrorReply)
        assert err.code == "bad_request" and key in err.message and "Traceback" not in err.message
    assert pair.b.malformed == {key: 4}
    assert len(asked) == 1, "a malformed query reached the handler"
    with pytest.raises(RemoteError, match="bad_request"):
        await pair.a.query(key, TaskEvent(task_id="t", kind="info"), Observation, timeout=WAIT_S)


async def test_a_full_inbox_drops_the_oldest_and_counts_them(pair: Pair) -> None:
    key = keys.task_event("t-" + uid())
    gate = asyncio.Event()
    handled: list[int] = []

    async def slow(env: Envelope) -> None:
        ev = env.decode(TaskEvent)
        if ev.task_id == "probe":
            handled.append(-2 if ev.message == "last" else -1)
            return
        await gate.wait()
        handled.append(int(ev.message))

    pair.b.subscribe(key, slow)
    logs: list[Envelope] = []
    pair.a.subscribe(keys.log(pair.b.service, pair.b.instance), logs.append)
    deadline = time.monotonic() + WAIT_S
    while not handled:
        assert time.monotonic() < deadline
        await pair.a.publish(key, TaskEvent(task_id="probe", kind="info"))
        await asyncio.sleep(0.01)
    await pair.a.publish(key, TaskEvent(task_id="probe", kind="info", message="last"))
    await eventually(lambda: -2 in handled, "every probe handled")  # in order: the inbox is empty now

    n = 40
    for i in range(n):
        await pair.a.publish(key, TaskEvent(task_id="t", kind="info", message=str(i)))
    # The handler holds the first; the inbox (5) keeps the newest; everything else is dropped and counted.
    await eventually(lambda: pair.b.dropped().get(key, 0) >= n - 1 - LIMITS.inbox, "the drops")
    gate.set()
    await eventually(lambda: len([h for h in handled if h >= 0]) + pair.b.dropped()[key] == n, "every sample")
    got = [h for h in handled if h >= 0]
    assert got[-LIMITS.inbox :] == list(range(n - LIMITS.inbox, n))
    assert pair.b.counters()["dropped"] == pair.b.dropped()[key] == n - len(got)
    await eventually(lambda: any("dropped" in e.message for e in log_entries(logs)), "the report of the drops")


async def test_the_heartbeat_carries_the_counts_by_key() -> None:
    hub = MemoryHub()
    bus = MemoryBus(hub, "svc", limits=LIMITS)
    watcher = MemoryBus(hub, "watcher")
    beats: list[Heartbeat] = []
    watcher.subscribe(keys.heartbeat(bus.service, bus.instance), lambda env: beats.append(env.decode(Heartbeat)))
    bus.subscribe(keys.task_event(keys.ANY_TASK), Decoder())
    hub.put_raw(keys.task_event("x"), b"junk", None)
    hub.put_raw(keys.task_event("y"), b"[]", None)
    beat = asyncio.create_task(heartbeat_loop(bus, 0.01))
    try:
        await eventually(lambda: bool(beats) and beats[-1].malformed.get("fb/task/*/event") == 2, "a heartbeat")
        assert beats[-1].counters["malformed"] == 2 and beats[-1].counters["dropped"] == 0
        assert beats[-1].dropped == {}
        assert beats[-1].subscribed == ["fb/task/*/event"]
    finally:
        beat.cancel()
        await bus.close()
        await watcher.close()


def test_the_problem_log_speaks_once_per_period_per_topic() -> None:
    clock = Clock()
    plog = ProblemLog(60.0, clock)
    assert plog.due("a") == 0
    assert plog.due("a") is None and plog.due("a") is None
    assert plog.due("b") == 0
    clock.now += 59.9
    assert plog.due("a") is None
    clock.now += 0.2
    assert plog.due("a") == 3 and plog.due("b") == 0
    assert plog.due("a") is None


async def test_a_blocked_put_holds_the_sender_thread_not_the_loop() -> None:
    loop = asyncio.get_running_loop()
    sender = Sender(loop, maxlen=2, name="test-sender")
    gate, started = threading.Event(), threading.Event()
    sent: list[str] = []

    def blocked() -> None:  # a put that Zenoh's congestion control holds
        started.set()
        gate.wait(WAIT_S)
        sent.append("blocked")

    try:
        await sender.send(blocked)
        assert await asyncio.to_thread(started.wait, WAIT_S)
        await sender.send(lambda: sent.append("a"))  # these return at once: the loop goes on
        await sender.send(lambda: sent.append("b"))
        third = asyncio.create_task(sender.send(lambda: sent.append("c")))
        for _ in range(20):
            await asyncio.sleep(0)  # the loop runs other work meanwhile
        assert not third.done(), "a full queue makes the publisher wait (backpressure)"
        assert sent == []
        gate.set()
        await asyncio.wait_for(third, WAIT_S)
        assert await sender.flush(WAIT_S)
        assert sent == ["blocked", "a", "b", "c"]
    finally:
        gate.set()
        sender.stop()


async def test_an_inbox_is_bounded_in_bytes_too() -> None:
    hub = MemoryHub()
    bus = MemoryBus(hub, "svc", limits=BusLimits(inbox=1000, inbox_bytes=3500))
    talker = MemoryBus(hub, "talker")
    gate = asyncio.Event()
    handled: list[int] = []

    async def slow(env: Envelope) -> None:
        await gate.wait()
        handled.append(int(env.decode(TaskEvent).message.split()[0]))

    key = keys.task_event("t")
    bus.subscribe(key, slow)
    for i in range(10):  # about 1 kB each, all in before the handler runs
        await talker.publish(key, TaskEvent(task_id="t", kind="info", message=f"{i} " + "x" * 1000))
    gate.set()
    await eventually(lambda: len(handled) + bus.dropped().get(key, 0) == 10, "every sample handled or dropped")
    assert handled == [7, 8, 9] and bus.dropped() == {key: 7}
    await bus.close()
    await talker.close()


async def test_the_sender_counts_what_has_not_gone_yet() -> None:
    sender = Sender(asyncio.get_running_loop(), maxlen=10, name="test-sender")
    gate = threading.Event()
    try:
        await sender.send(lambda: gate.wait(WAIT_S) and None)
        await sender.send(lambda: None)
        assert sender.pending == 2
        gate.set()
        assert await sender.flush(WAIT_S)  # everything before the flush has run...
        await eventually(lambda: sender.pending == 0, "the count")  # ...and the flush's own marker is counted
    finally:
        gate.set()
        sender.stop()
