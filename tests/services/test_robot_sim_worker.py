"""robot-sim's simulation thread with a scripted engine: one thread runs everything, in order; replies follow what
was sent before them; an e-stop goes ahead of the queue; a failing tick is reported, not hidden."""

from __future__ import annotations

import asyncio
import threading
from collections.abc import AsyncIterator, Callable

import pytest

from services.robot_sim.worker import SimWorker
from shared.errors import Refused
from shared.messages import EStop, Message

pytestmark = pytest.mark.timeout(60)


class Scripted:
    """An engine that ticks when told to, and notes which thread ran each thing."""

    def __init__(self, emit: Callable[[str, Message], None]) -> None:
        self.emit = emit
        self.threads: set[int] = {threading.get_ident()}
        self.done: list[str] = []
        self.due = threading.Event()
        self.ticked = threading.Event()
        self.fail_tick = False
        self.closed = False

    def delay(self) -> float:
        return 0.0 if self.due.is_set() else 0.05

    def tick(self) -> None:
        self.threads.add(threading.get_ident())
        if self.fail_tick:
            raise ValueError("the physics diverged")
        self.due.clear()
        self.done.append("tick")
        self.ticked.set()

    def close(self) -> None:
        self.closed = True

    def run(self, name: str) -> str:
        self.threads.add(threading.get_ident())
        self.done.append(name)
        self.emit(f"fb/test/{name}", EStop(reason=name))
        return name


@pytest.fixture
async def worker() -> AsyncIterator[tuple[SimWorker[Scripted], list[str]]]:
    published: list[str] = []

    async def publish(key: str, msg: Message) -> None:
        await asyncio.sleep(0)  # a publisher may yield: the order must hold anyway
        published.append(key)

    w: SimWorker[Scripted] = SimWorker(publish, name="scripted")
    await w.start(Scripted)
    yield w, published
    await w.stop()


async def test_one_thread_runs_the_engine_and_a_reply_follows_what_was_sent_before_it(
    worker: tuple[SimWorker[Scripted], list[str]],
) -> None:
    w, published = worker
    w.post(lambda e: e.run("goal"))
    assert await w.call(lambda e: e.run("query")) == "query"
    assert published == ["fb/test/goal", "fb/test/query"]
    assert w.engine is not None and w.engine.done == ["goal", "query"]
    w.engine.due.set()
    await asyncio.to_thread(w.engine.ticked.wait, 10)
    assert len(w.engine.threads) == 1 and threading.get_ident() not in w.engine.threads


async def test_an_estop_goes_ahead_of_the_commands_waiting(worker: tuple[SimWorker[Scripted], list[str]]) -> None:
    w, _ = worker
    started, go_on = threading.Event(), threading.Event()

    def long_plan(e: Scripted) -> None:
        started.set()
        go_on.wait(10)
        e.run("long plan")

    w.post(long_plan)
    await asyncio.to_thread(started.wait, 10)  # the thread is busy with it
    w.post(lambda e: e.run("observe"))
    w.halt(lambda e: e.run("estop"))
    go_on.set()
    await w.call(lambda e: e.run("last"))
    assert w.engine is not None and w.engine.done == ["long plan", "estop", "observe", "last"]


async def test_a_command_that_raises_raises_in_the_caller(worker: tuple[SimWorker[Scripted], list[str]]) -> None:
    w, _ = worker

    def refuse(e: Scripted) -> None:
        raise Refused("no such scene")

    with pytest.raises(Refused, match="no such scene"):
        await w.call(refuse)
    assert await w.call(lambda e: e.run("next")) == "next"  # the thread goes on


async def test_a_tick_that_fails_stops_the_simulation_and_is_named_to_every_later_caller(
    worker: tuple[SimWorker[Scripted], list[str]],
) -> None:
    w, _ = worker
    assert w.engine is not None
    w.engine.fail_tick = True
    w.engine.due.set()
    deadline = asyncio.get_running_loop().time() + 10
    while w.error is None:
        assert asyncio.get_running_loop().time() < deadline, "the failure was not noticed"
        await asyncio.sleep(0.01)
    with pytest.raises(Refused, match="the physics diverged"):
        await w.call(lambda e: e.run("query"))
    await w.stop()
    assert w.engine.closed


async def test_a_failed_simulation_tells_its_service_so_that_the_process_can_end() -> None:
    """robot-sim's on_error ends the process (a supervisor restarts it); here it records the reason instead."""
    told: list[str] = []
    noticed = asyncio.Event()

    def on_error(why: str) -> None:
        told.append(why)
        noticed.set()

    async def publish(key: str, msg: Message) -> None:
        pass

    w: SimWorker[Scripted] = SimWorker(publish, name="scripted", on_error=on_error)
    engine = await w.start(Scripted)
    engine.fail_tick = True
    engine.due.set()
    await asyncio.wait_for(noticed.wait(), 30)
    assert len(told) == 1 and "the physics diverged" in told[0]
    await w.stop()
