"""Replay: the recorded episode re-run from its MCAP; the recorded program reaches the executor and runs again."""

from __future__ import annotations

import asyncio
from pathlib import Path
from typing import Any

import httpx
import pytest

from services.cluster import Cluster
from services.recorder.replay import replay
from shared.bus import Envelope, Role, ZenohBus, keys
from shared.messages import SceneSpec, SetupReply, SetupRequest, TaskEvent, TaskResult, Verdict
from shared.recording import read_recording
from tests.e2e.conftest import TASK
from tests.services.util import wait_alive

pytestmark = [pytest.mark.e2e, pytest.mark.timeout(240)]


async def test_replayed_episode_drives_the_executor_with_the_recorded_program(
    episode: dict[str, Any], tmp_path: Path
) -> None:
    tid = episode["task_id"]
    recorded_program = episode["record"]["program"]
    # No planner and no gateway: the only program the executor can get is the recorded one.
    cluster = Cluster(tmp_path, processes=("router", "robot-sim", "perception", "executor", "recorder")).start()
    try:
        bus = await ZenohBus.connect(
            "test", [cluster.endpoint], timeout_s=30, role=Role.OBSERVER, credentials=cluster.credentials
        )
        try:
            await wait_alive(bus, {"robot-sim", "perception", "executor", "recorder"}, 90)
            events: list[TaskEvent] = []
            done: asyncio.Future[TaskResult] = asyncio.get_running_loop().create_future()
            judged: asyncio.Future[Verdict] = asyncio.get_running_loop().create_future()

            def on_event(env: Envelope) -> None:
                events.append(env.decode(TaskEvent))

            def on_result(env: Envelope) -> None:
                if not done.done():
                    done.set_result(env.decode(TaskResult))

            def on_verdict(env: Envelope) -> None:
                verdict = env.decode(Verdict)
                if verdict.task_id == tid and not judged.done():
                    judged.set_result(verdict)

            bus.subscribe(keys.task_event(tid), on_event)
            bus.subscribe(keys.task_result(tid), on_result)
            bus.subscribe(keys.sim_verdict(keys.ANY), on_verdict)
            # As the gateway did for the recorded task: its scene goes to the simulator (a query, not a sample).
            setup = SetupRequest(task_id=tid, scene=SceneSpec(**TASK["scene"]), instruction=str(TASK["instruction"]))
            await bus.query(keys.sim_setup(episode["record"]["robot"]), setup, SetupReply, 30)
            await asyncio.sleep(0.5)  # subscriptions reach the router before the replay starts
            n = await replay(bus, episode["mcap"], topics=[keys.task_request(tid), keys.task_program(tid)], speed=0)
            assert n == 2
            result = await asyncio.wait_for(done, 120)
            verdict = await asyncio.wait_for(judged, 60)
        finally:
            await bus.close()
    finally:
        cluster.stop()
    program_events = [e for e in events if e.kind == "program"]
    assert len(program_events) == 1
    assert program_events[0].data["text"] == recorded_program
    assert result.program == recorded_program
    assert result.outcome == "completed", (result, cluster.log())
    assert verdict.success, (verdict, cluster.log())  # the referee judged the scene the replayed program left
    assert result.vlm_calls == 1  # the recorded episode's count, not a new call


def test_the_recorded_vlm_answers_replan_the_same_task(episode: dict[str, Any], tmp_path: Path) -> None:
    """FB_VLM=replay:FILE: the whole cluster, its cortex answering from the recording instead of a VLM."""
    cluster = Cluster(tmp_path, env={"FB_VLM": f"replay:{episode['mcap']}"}).start()
    try:
        cluster.wait_healthy()
        accepted = httpx.post(f"{cluster.url}/tasks", json=TASK, timeout=5)
        record = cluster.wait_task(accepted.json()["id"])
    finally:
        cluster.stop()
    assert record["status"] == "succeeded", (record, cluster.log())
    assert record["program"] == episode["record"]["program"]
    assert record["vlm_calls"] == 1
    messages = list(read_recording(cluster.recordings()[0]))
    [response] = [m.json() for m in messages if m.topic.startswith("fb/vlm/") and m.topic.endswith("/response")]
    assert response["backend"] == "replay" and response["ok"]
