"""A service's Python log lines on the bus (foxglove.Log on fb/log/<service>): what a line carries, the rate bound and
its notice, and that publishing a line never logs another one, never waits and never blocks whoever logs."""

from __future__ import annotations

import asyncio
import json
import logging
import threading
from collections.abc import AsyncIterator, Iterator
from dataclasses import dataclass

import pytest

from shared.bus import Envelope, MemoryBus, MemoryHub, keys
from shared.bus.base import Meta
from shared.bus.logs import MAX_CHARS, QUEUE, BusLogHandler, foxglove_level, source_file
from shared.bus.sender import Sender
from shared.messages import Log, TaskEvent
from tests.foxglove import problems
from tests.shared.test_bus_contract import eventually, uid


class Clock:
    def __init__(self) -> None:
        self.now = 100.0

    def __call__(self) -> float:
        return self.now


@dataclass
class Setup:
    bus: MemoryBus
    logger: logging.Logger
    lines: list[Log]
    clock: Clock


@pytest.fixture
def logger() -> Iterator[logging.Logger]:
    """A logger of the test's own (nothing else in the process logs to it), at INFO."""
    log = logging.getLogger(f"test.logs.{uid()}")
    log.setLevel(logging.INFO)
    log.propagate = False
    yield log
    log.handlers.clear()


@pytest.fixture
async def setup(logger: logging.Logger) -> AsyncIterator[Setup]:
    hub = MemoryHub()
    bus, listener = MemoryBus(hub, "svc"), MemoryBus(hub, "listener")
    lines: list[Log] = []
    listener.subscribe(keys.service_log("svc"), lambda env: lines.append(env.decode(Log)))
    try:
        yield Setup(bus, logger, lines, Clock())
    finally:
        await bus.close()
        await listener.close()


def attach(s: Setup, rate: float = 100.0) -> BusLogHandler:
    handler = BusLogHandler(s.bus, rate, clock=s.clock)
    s.logger.addHandler(handler)
    return handler


async def test_a_line_carries_its_level_logger_file_line_and_traceback(setup: Setup) -> None:
    handler = attach(setup)
    setup.logger.warning("robot %s is %s", "ur5e-1", "late")
    try:
        raise ValueError("no such block")
    except ValueError:
        setup.logger.exception("locate failed")
    await eventually(lambda: len(setup.lines) == 2, "two lines")
    warning, error = setup.lines
    assert (warning.level, warning.message, warning.name) == (3, "robot ur5e-1 is late", setup.logger.name)
    assert warning.file == "tests/shared/test_bus_logs.py" and warning.line > 0
    assert warning.timestamp.sec > 1_600_000_000  # the record's own wall-clock time
    assert error.level == 4 and error.message.startswith("locate failed\nTraceback")
    assert "ValueError: no such block" in error.message
    assert handler.published == 2 and handler.left_out == 0
    for line in setup.lines:  # as it went on the bus, it is a Foxglove log message
        assert problems("foxglove.Log", json.loads(line.to_bytes())) == []
    await handler.stop()


@pytest.mark.parametrize(
    ("levelno", "level"),
    [(logging.DEBUG, 1), (logging.INFO, 2), (logging.WARNING, 3), (logging.ERROR, 4), (logging.CRITICAL, 5), (5, 0)],
)
def test_python_levels_map_to_foxglove_levels(levelno: int, level: int) -> None:
    assert foxglove_level(levelno) == level


def test_a_file_outside_the_project_is_named_without_its_folders() -> None:
    assert source_file("/usr/lib/python3/asyncio/base_events.py") == "base_events.py"
    assert source_file(__file__) == "tests/shared/test_bus_logs.py"


async def test_over_the_rate_lines_are_left_out_and_the_next_line_says_how_many(setup: Setup) -> None:
    handler = attach(setup, rate=2.0)  # a burst of 10 (5 s worth), then 2 per second
    for i in range(25):
        setup.logger.info("line %d", i)
    await eventually(lambda: len(setup.lines) == 10, "the burst")
    assert handler.left_out == 15
    setup.clock.now += 1.0  # two tokens back
    setup.logger.info("after a second")
    await eventually(lambda: len(setup.lines) == 12, "the notice and the line")
    notice, line = setup.lines[10:]
    assert notice.level == 3 and notice.message.startswith("15 log lines were not published")
    assert "FB_LOG_BUS_RATE" in notice.message
    assert line.message == "after a second"
    assert [x.message for x in setup.lines[:10]] == [f"line {i}" for i in range(10)]
    await handler.stop()


async def test_a_close_publishes_what_is_queued_and_what_was_left_out(setup: Setup) -> None:
    handler = attach(setup, rate=1.0)  # a burst of 5
    for i in range(8):
        setup.logger.info("line %d", i)
    await handler.stop()
    await eventually(lambda: len(setup.lines) == 6, "5 lines and a notice")
    assert setup.lines[-1].message.startswith("3 log lines were not published")
    setup.logger.info("after the close")  # no error, nothing sent
    await asyncio.sleep(0)
    assert len(setup.lines) == 6


class LoudBus(MemoryBus):
    """A bus that logs about every sample it puts, as a bus might on a slow or failed put."""

    logger: logging.Logger

    async def _put(self, key: str, payload: bytes, meta: Meta) -> None:
        self.logger.warning("put %d bytes on %s", len(payload), key)
        await super()._put(key, payload, meta)


async def test_what_is_logged_while_a_line_is_published_is_not_published(logger: logging.Logger) -> None:
    hub = MemoryHub()
    bus, listener = LoudBus(hub, "svc"), MemoryBus(hub, "listener")
    bus.logger = logger
    got: list[Envelope] = []
    listener.subscribe(keys.service_log("svc"), got.append)
    handler = BusLogHandler(bus, 1000.0)
    logger.addHandler(handler)
    try:
        logger.info("one")
        await eventually(lambda: len(got) == 1, "the line")
        for _ in range(20):  # the put's own warning would come back here, and again, if it were published
            await asyncio.sleep(0)
        assert [e.decode(Log).message for e in got] == ["one"]
        assert handler.published == 1
        # Logging from elsewhere on the loop, while nothing is being published, still goes out.
        await bus.publish(keys.task_event("t1"), TaskEvent(task_id="t1", kind="info"))
        await eventually(lambda: len(got) == 2, "the put's warning, logged outside the handler")
        for _ in range(20):
            await asyncio.sleep(0)
        assert len(got) == 2 and got[1].decode(Log).message.endswith("on fb/task/t1/event")
    finally:
        await handler.stop()
        await bus.close()
        await listener.close()


async def test_what_a_sender_thread_logs_is_not_published(setup: Setup) -> None:
    handler = attach(setup)
    sender = Sender(asyncio.get_running_loop(), 10, name="zenoh-send:test")
    try:
        await sender.send(lambda: setup.logger.error("a put to Zenoh failed"))
        assert await sender.flush(5.0)
        setup.logger.info("from the loop")
        await eventually(lambda: len(setup.lines) == 1, "the loop's line")
        assert setup.lines[0].message == "from the loop"
    finally:
        sender.stop()
        await handler.stop()


async def test_lines_logged_on_another_thread_are_published(setup: Setup) -> None:
    handler = attach(setup)
    thread = threading.Thread(target=lambda: setup.logger.warning("from the simulation thread"))
    thread.start()
    thread.join()
    await eventually(lambda: len(setup.lines) == 1, "the thread's line")
    assert setup.lines[0].message == "from the simulation thread"
    await handler.stop()


class StuckBus(MemoryBus):
    """A bus whose puts never complete (a router that takes nothing)."""

    async def _put(self, key: str, payload: bytes, meta: Meta) -> None:
        await asyncio.Event().wait()


async def test_logging_never_waits_for_the_bus(logger: logging.Logger) -> None:
    """Whoever logs goes on while the bus takes nothing: past QUEUE lines waiting, lines are left out."""
    bus = StuckBus(MemoryHub(), "svc")
    handler = BusLogHandler(bus, 10_000.0)
    logger.addHandler(handler)
    try:
        for i in range(QUEUE + 500):
            logger.info("line %d", i)
        await asyncio.sleep(0)  # the drain task takes the first line and waits on the put forever
        for i in range(10):
            logger.info("more %d", i)
        assert handler.published == 0
        assert handler.left_out >= 500
    finally:
        logger.removeHandler(handler)
        handler._task.cancel()


async def test_a_rate_of_zero_is_refused(setup: Setup) -> None:
    with pytest.raises(ValueError, match="FB_LOG_BUS_RATE=0"):
        BusLogHandler(setup.bus, 0.0)


async def test_a_logging_reconfiguration_does_not_silence_it(setup: Setup) -> None:
    """logging.config (uvicorn runs it in the gateway) closes every handler there is and leaves them attached."""
    handler = attach(setup)
    handler.close()  # what logging.config.dictConfig does to each handler
    setup.logger.warning("after the reconfiguration")
    await eventually(lambda: len(setup.lines) == 1, "the line")
    await handler.stop()


async def test_a_very_long_line_is_cut_and_says_by_how_much(setup: Setup) -> None:
    handler = attach(setup)
    setup.logger.info("x" * (MAX_CHARS + 10))
    await eventually(lambda: len(setup.lines) == 1, "the line")
    assert setup.lines[0].message == "x" * MAX_CHARS + "... (10 more characters)"
    await handler.stop()
