"""One contract for the bus, run against the in-memory fake and a real Zenoh router on loopback.

The Zenoh cases carry the `bus` mark (`pytest -m bus`); the in-memory ones are fast unit tests.
Like rosbag2's tests, every test first waits until the subscriber is matched (a probe is published until
it arrives), then asserts exact counts and payloads.
"""

from __future__ import annotations

import asyncio
import time
import uuid
from collections.abc import AsyncIterator, Callable
from dataclasses import dataclass

import pytest

from shared.bus import Bus, Envelope, MemoryBus, MemoryHub, Meta, Role, ZenohBus, keys
from shared.errors import BusTimeout, ConfigError, RemoteError
from shared.messages import (
    LogEntry,
    Message,
    Observation,
    ObserveRequest,
    QueryLog,
    SetupReply,
    SetupRequest,
    TaskEvent,
)

WAIT_S = 5.0  # how long anything may take to arrive on loopback before a test fails


@dataclass
class Pair:
    """Two buses of two services on one hub or router: `a` usually publishes or asks, `b` subscribes or serves.
    Both are observers: the contract is the same for every role, and the truth boundary has its own tests."""

    kind: str
    a: Bus
    b: Bus


@pytest.fixture(params=["memory", pytest.param("zenoh", marks=pytest.mark.bus)])
def backend(request: pytest.FixtureRequest) -> tuple[str, str | None]:
    if request.param == "zenoh":
        return "zenoh", request.getfixturevalue("zenoh_router")
    return "memory", None


@pytest.fixture
async def pair(backend: tuple[str, str | None]) -> AsyncIterator[Pair]:
    kind, endpoint = backend
    if kind == "zenoh":
        assert endpoint is not None
        a: Bus = await ZenohBus.connect("svc-a", [endpoint], 10, role=Role.OBSERVER)
        try:
            b: Bus = await ZenohBus.connect("svc-b", [endpoint], 10, role=Role.OBSERVER)
        except BaseException:
            await a.close()
            raise
    else:
        hub = MemoryHub()
        a, b = MemoryBus(hub, "svc-a", role=Role.OBSERVER), MemoryBus(hub, "svc-b", role=Role.OBSERVER)
    try:
        yield Pair(kind, a, b)
    finally:
        await a.close()
        await b.close()


def uid() -> str:
    return uuid.uuid4().hex[:10]


class Inbox:
    """A subscription handler that keeps every envelope."""

    def __init__(self) -> None:
        self.envelopes: list[Envelope] = []

    def __call__(self, env: Envelope) -> None:
        self.envelopes.append(env)

    def on(self, key: str) -> list[Envelope]:
        return [e for e in self.envelopes if e.key == key]


async def eventually(check: Callable[[], bool], what: str, timeout: float = WAIT_S) -> None:
    deadline = time.monotonic() + timeout
    while not check():
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out waiting for {what}")
        await asyncio.sleep(0.005)


async def matched(pub: Bus, probe_key: str, inbox: Inbox) -> None:
    """Publish a probe on `probe_key` until `inbox` has one: the route from `pub` to the subscriber is up."""
    deadline = time.monotonic() + WAIT_S
    while not inbox.on(probe_key):
        if time.monotonic() > deadline:
            raise AssertionError(f"the subscriber never matched {probe_key}")
        await pub.publish(probe_key, TaskEvent(task_id="probe", kind="info", message="probe"))
        await asyncio.sleep(0.01)


async def served(asker: Bus, key: str, request: Message, reply_model: type[Message]) -> Message:
    """The first answer once the queryable is reachable (its declaration travels through the router)."""
    deadline = time.monotonic() + WAIT_S
    while True:
        try:
            return await asker.query(key, request, reply_model, timeout=1.0)
        except BusTimeout:
            if time.monotonic() > deadline:
                raise
            await asyncio.sleep(0.02)


# ------------------------------------------------------------------ publish / subscribe
async def test_publish_subscribe_carries_the_message_and_its_meta(pair: Pair) -> None:
    inbox = Inbox()
    pair.b.subscribe(keys.task_event(keys.ANY_TASK), inbox)
    await matched(pair.a, keys.task_event("probe-" + uid()), inbox)

    key = keys.task_event("t-" + uid())
    sent = [TaskEvent(task_id="t", kind="status", status="running", data={"i": i, "x": [1.5, "y"]}) for i in range(3)]
    t0 = time.time_ns()
    for msg in sent:
        await pair.a.publish(key, msg)
    await eventually(lambda: len(inbox.on(key)) == 3, "three events")
    t1 = time.time_ns()

    got = inbox.on(key)
    assert [env.decode(TaskEvent) for env in got] == sent
    for i, env in enumerate(got):
        assert isinstance(env.meta, Meta)
        assert env.meta.source == pair.a.source == f"svc-a/{pair.a.instance}"
        assert env.meta.seq == i
        assert t0 <= env.meta.ts_ns <= t1
        assert env.meta.schema == TaskEvent.schema_id() == "fb.TaskEvent/1"
        assert env.payload == sent[i].to_bytes()
    assert pair.a.stats.published >= 3
    assert pair.b.stats.received >= 3


async def test_sequence_numbers_count_per_key_from_zero(pair: Pair) -> None:
    inbox = Inbox()
    pair.b.subscribe(keys.task_result(keys.ANY_TASK), inbox)
    await matched(pair.a, keys.task_result("probe-" + uid()), inbox)
    k1, k2 = keys.task_result("t1-" + uid()), keys.task_result("t2-" + uid())
    for i in range(4):
        await pair.a.publish(k1, TaskEvent(task_id="1", kind="info", message=str(i)))
        if i % 2:
            await pair.a.publish(k2, TaskEvent(task_id="2", kind="info", message=str(i)))
    await eventually(lambda: len(inbox.on(k1)) == 4 and len(inbox.on(k2)) == 2, "six samples")
    assert [e.meta.seq for e in inbox.on(k1) if e.meta] == [0, 1, 2, 3]
    assert [e.meta.seq for e in inbox.on(k2) if e.meta] == [0, 1]


async def test_a_thousand_messages_arrive_in_order_without_gaps(pair: Pair) -> None:
    inbox = Inbox()
    pair.b.subscribe(keys.task_event(keys.ANY_TASK), inbox)
    await matched(pair.a, keys.task_event("probe-" + uid()), inbox)
    key = keys.task_event("burst-" + uid())
    for i in range(1000):
        await pair.a.publish(key, TaskEvent(task_id="burst", kind="node", data={"i": i}))
    await eventually(lambda: len(inbox.on(key)) >= 1000, "1000 samples")
    await asyncio.sleep(0.05)
    got = inbox.on(key)
    assert len(got) == 1000
    assert [e.meta.seq for e in got if e.meta] == list(range(1000))
    assert [e.decode(TaskEvent).data["i"] for e in got] == list(range(1000))


async def test_async_handlers_are_awaited_in_order(pair: Pair) -> None:
    seen: list[int] = []

    async def slow(env: Envelope) -> None:
        await asyncio.sleep(0.001)
        seen.append(env.meta.seq if env.meta else -1)

    inbox = Inbox()
    key = keys.task_program("t-" + uid())
    pair.b.subscribe(key, inbox)
    await matched(pair.a, key, inbox)
    pair.b.subscribe(key, slow)  # same session, same key: the route matched above serves it too
    start = len(inbox.on(key))
    await asyncio.sleep(0.05)
    for _ in range(20):
        await pair.a.publish(key, TaskEvent(task_id="t", kind="info"))
    await eventually(lambda: len(inbox.on(key)) - start == 20 and len(seen) >= 20, "20 handled")
    assert seen[-20:] == sorted(seen[-20:])
    assert seen[-20:] == list(range(seen[-20], seen[-20] + 20))


async def test_wildcards(pair: Pair) -> None:
    events, everything, one = Inbox(), Inbox(), Inbox()
    robot = "r-" + uid()
    pair.b.subscribe(keys.task_event(keys.ANY_TASK), events)
    pair.b.subscribe(keys.ALL, everything)
    pair.b.subscribe(keys.robot_state(robot), one)
    await matched(pair.a, keys.task_event("probe-" + uid()), events)
    await matched(pair.a, keys.robot_state(robot), one)
    await eventually(lambda: bool(everything.on(keys.robot_state(robot))), "fb/** sees robot state")

    task = "t-" + uid()
    await pair.a.publish(keys.task_result(task), TaskEvent(task_id=task, kind="info"))
    await pair.a.publish(keys.robot_info(robot), TaskEvent(task_id=task, kind="info"))
    await pair.a.publish(keys.task_event(task), TaskEvent(task_id=task, kind="info"))
    await eventually(lambda: bool(events.on(keys.task_event(task))), "the event")
    await eventually(lambda: bool(everything.on(keys.task_event(task))), "the event on fb/**")

    assert not events.on(keys.task_result(task))
    assert not events.on(keys.robot_info(robot))
    assert {keys.task_result(task), keys.robot_info(robot), keys.task_event(task)} <= {
        e.key for e in everything.envelopes
    }
    assert {e.key for e in one.envelopes} == {keys.robot_state(robot)}


# ------------------------------------------------------------------ bad input
async def test_a_bad_payload_is_counted_reported_once_and_the_subscription_lives_on(pair: Pair) -> None:
    """More on bad input (the period of the reports, every kind of garbage, queries) in test_bus_garbage.py."""
    decoded: list[TaskEvent] = []

    def handler(env: Envelope) -> None:
        decoded.append(env.decode(TaskEvent))

    logs = Inbox()
    log_key = keys.log(pair.b.service, pair.b.instance)
    pair.a.subscribe(log_key, logs)
    await matched(pair.b, log_key, logs)

    key = keys.task_event("t-" + uid())
    pair.b.subscribe(key, handler)
    probe_inbox = Inbox()
    pair.b.subscribe(key, probe_inbox)
    await matched(pair.a, key, probe_inbox)
    await eventually(lambda: len(decoded) >= 1, "the probe decoded")
    before = len(decoded)

    rejected = pair.b.stats.rejected
    await pair.a.publish_raw(key, b"{not json", TaskEvent.schema_id())
    await pair.a.publish_raw(key, b'{"task_id": 3}', TaskEvent.schema_id())
    good = TaskEvent(task_id="t", kind="info", message="after")
    await pair.a.publish(key, good)
    await eventually(lambda: len(decoded) > before, "the good message after the bad ones")
    assert decoded[-1] == good

    def reports() -> list[LogEntry]:
        entries = [e.decode(LogEntry) for e in logs.on(log_key) if e.meta and e.meta.schema == LogEntry.schema_id()]
        return [m for m in entries if m.key == key]

    await eventually(lambda: len(reports()) == 1, "a log entry")
    entry = reports()[0]
    assert entry.level == "warning"
    assert (entry.service, entry.instance) == (pair.b.service, pair.b.instance)
    assert "fb.TaskEvent" in entry.message and "Traceback" not in entry.message
    assert pair.b.stats.rejected == rejected + 2
    assert pair.b.malformed == {key: 2}


async def test_a_failing_handler_is_reported_and_the_subscription_lives_on(pair: Pair) -> None:
    calls: list[int] = []

    def handler(env: Envelope) -> None:
        calls.append(1)
        if len(calls) == 1:
            raise RuntimeError("boom")

    key = keys.task_event("t-" + uid())
    logs = Inbox()
    pair.b.subscribe(keys.log(pair.b.service, pair.b.instance), logs)
    pair.b.subscribe(key, handler)
    await pair.b.publish(key, TaskEvent(task_id="t", kind="info"))  # local delivery: no matching needed
    await pair.b.publish(key, TaskEvent(task_id="t", kind="info"))
    await eventually(lambda: len(calls) == 2, "both samples handled")
    await eventually(lambda: bool(logs.envelopes), "the log entry")
    entry = logs.envelopes[0].decode(LogEntry)
    assert entry.level == "error" and "RuntimeError: boom" in entry.message and entry.key == key


async def test_a_strict_handler_on_everything_does_not_feed_on_its_own_log(pair: Pair) -> None:
    """A handler on fb/** that rejects what it gets must not reject its own log entries forever."""
    inbox = Inbox()

    def strict(env: Envelope) -> None:
        inbox(env)
        env.decode(SetupRequest)

    pair.b.subscribe(keys.ALL, strict)
    await matched(pair.a, keys.task_event("probe-" + uid()), inbox)  # each probe is rejected once
    await asyncio.sleep(0.3)
    published = pair.b.stats.published
    await asyncio.sleep(0.3)
    assert pair.b.stats.published == published, "log entries keep coming"
    assert published <= 2 * len([e for e in inbox.envelopes if not keys.is_log_key(e.key)])


# ------------------------------------------------------------------ queries
async def test_query_and_serve_round_trip_with_a_query_log(pair: Pair) -> None:
    key = keys.perception_observe("r-" + uid())
    seen: list[ObserveRequest] = []

    async def observe(req: ObserveRequest) -> Observation:
        seen.append(req)
        return Observation(robot="r", sim_time=1.25, objects=[], image_jpeg_b64="x" * 5000)

    rpc = Inbox()
    pair.a.subscribe(keys.rpc_log(key), rpc)
    await matched(pair.b, keys.rpc_log(key), rpc)

    pair.b.serve(key, ObserveRequest, observe)
    reply = await served(pair.a, key, ObserveRequest(image=False), Observation)
    assert isinstance(reply, Observation)
    assert reply.sim_time == 1.25 and reply.image_jpeg_b64 == "x" * 5000
    assert seen[-1] == ObserveRequest(image=False)

    again = await pair.a.query(key, ObserveRequest(image=True), Observation, timeout=2.0)
    assert again == reply
    served_n = len(seen)
    assert pair.b.stats.queries_served == served_n

    def query_logs() -> list[QueryLog]:
        entries = [e.decode(QueryLog) for e in rpc.on(keys.rpc_log(key)) if e.meta and e.meta.schema == "fb.QueryLog/1"]
        return entries

    await eventually(lambda: len(query_logs()) == served_n, "one query log per served query")
    last = query_logs()[-1]
    assert last.key == key
    assert last.request_schema == ObserveRequest.schema_id() and last.request == {"image": True}
    assert last.reply_schema == Observation.schema_id()
    assert last.reply["image_jpeg_b64"] == "<5000 characters>"  # images are on the camera keys, not the rpc log
    assert last.latency_s >= 0


@pytest.mark.parametrize(
    ("error", "code"),
    [(ConfigError, "ConfigError"), (RuntimeError, "internal")],
)
async def test_a_failing_handler_becomes_a_remote_error(pair: Pair, error: type[Exception], code: str) -> None:
    key = keys.sim_setup("r-" + uid())
    raise_ = error("scene 'moon' is unknown")

    async def reset(req: SetupRequest) -> SetupReply:
        raise raise_

    rpc = Inbox()
    pair.a.subscribe(keys.rpc_log(key), rpc)
    await matched(pair.b, keys.rpc_log(key), rpc)
    pair.b.serve(key, SetupRequest, reset)
    with pytest.raises(RemoteError) as info:
        await served(pair.a, key, SetupRequest(task_id="t", scene={"name": "moon"}), SetupReply)
    assert info.value.code == code
    assert str(raise_) in info.value.message
    assert "Traceback" not in info.value.message

    def error_logs() -> list[QueryLog]:
        return [e.decode(QueryLog) for e in rpc.on(keys.rpc_log(key)) if e.meta and e.meta.schema == "fb.QueryLog/1"]

    await eventually(lambda: bool(error_logs()), "the query log of the failed query")
    assert error_logs()[-1].reply_schema == "fb.ErrorReply/1"
    assert error_logs()[-1].reply["code"] == code


async def test_a_bad_request_is_refused_with_bad_request(pair: Pair) -> None:
    key = keys.sim_setup("r-" + uid())

    async def reset(req: SetupRequest) -> SetupReply:
        raise AssertionError("must not be called")

    pair.b.serve(key, SetupRequest, reset)
    with pytest.raises(RemoteError) as info:
        await served(pair.a, key, ObserveRequest(image=True), SetupReply)
    assert info.value.code == "bad_request"
    assert "fb.SetupRequest" in info.value.message


async def test_query_with_nobody_serving_times_out(pair: Pair) -> None:
    key = keys.sim_setup("nobody-" + uid())
    t0 = time.monotonic()
    with pytest.raises(BusTimeout, match=key):
        await pair.a.query(key, SetupRequest(task_id="t", scene={"name": "x"}), SetupReply, timeout=0.5)
    assert time.monotonic() - t0 < 0.5 + 2.0


async def test_a_slow_handler_times_out(pair: Pair) -> None:
    key = keys.perception_observe("slow-" + uid())
    gate = asyncio.Event()

    async def slow(req: ObserveRequest) -> Observation:
        if not req.image:
            await asyncio.wait_for(gate.wait(), 2.0)
        return Observation(robot="r", sim_time=0.0, objects=[])

    pair.b.serve(key, ObserveRequest, slow)
    await served(pair.a, key, ObserveRequest(image=True), Observation)  # reachable
    t0 = time.monotonic()
    with pytest.raises(BusTimeout):
        await pair.a.query(key, ObserveRequest(image=False), Observation, timeout=0.3)
    assert time.monotonic() - t0 < 0.3 + 2.0
    gate.set()
    await asyncio.sleep(0.05)


# ------------------------------------------------------------------ liveliness and closing
async def test_liveliness_token_appears_and_goes_with_close(pair: Pair) -> None:
    token = keys.service_token(pair.b.service, "inst-" + uid())
    pair.b.declare_token(token)

    async def alive() -> list[str]:
        return await pair.a.alive(keys.ALL_SERVICE_TOKENS, timeout=1.0)

    deadline = time.monotonic() + WAIT_S
    while token not in await alive():
        assert time.monotonic() < deadline, "the token never appeared"
        await asyncio.sleep(0.02)
    assert keys.service_name_from_token(token) == "svc-b"
    assert await pair.a.alive(token) == [token]
    assert await pair.a.alive(keys.service_token("svc-a", "nobody")) == []

    await pair.b.close()
    deadline = time.monotonic() + WAIT_S
    while token in await alive():
        assert time.monotonic() < deadline, "the token outlived close()"
        await asyncio.sleep(0.02)


async def test_close_is_clean(pair: Pair) -> None:
    key = keys.task_event("t-" + uid())
    inbox = Inbox()
    pair.b.subscribe(key, inbox)
    pair.b.serve(keys.perception_observe("c-" + uid()), ObserveRequest, _never)
    await matched(pair.a, key, inbox)

    await pair.b.close()
    await pair.b.close()  # twice is harmless
    assert not [t for t in asyncio.all_tasks() if t.get_name().startswith("sub:") and not t.done()]

    n = len(inbox.envelopes)
    await pair.a.publish(key, TaskEvent(task_id="t", kind="info"))
    await asyncio.sleep(0.1)
    assert len(inbox.envelopes) == n, "a closed bus still receives"


async def _never(req: ObserveRequest) -> Observation:
    raise AssertionError("not called")


def test_buses_refuse_ids_that_cannot_be_keys() -> None:
    hub = MemoryHub()
    for bad in ["a/b", "*", "", "x y"]:
        with pytest.raises(ValueError):
            MemoryBus(hub, bad)
        with pytest.raises(ValueError):
            MemoryBus(hub, "ok", bad or "a\n")


# The truth boundary (what a brain's bus refuses) has its own tests: tests/shared/test_truth_boundary.py.
