"""What the dashboard reads from the gateway, over an in-memory bus: the page and its files, the camera (its latest
frame, its stream), GET /events, and what the task record keeps for it (VLM calls, node lines, the robot's clock).

The page itself runs in a real browser in tests/e2e/test_dashboard.py."""

from __future__ import annotations

import base64
import io
import re
from collections.abc import AsyncIterator
from dataclasses import dataclass
from typing import Any

import httpx
import pytest
from PIL import Image

from services.gateway.app import create_app
from services.gateway.book import VLM_TEXT_CHARS
from services.gateway.deps import GatewayState
from services.gateway.feed import subscribe
from services.gateway.lifelines import Lifelines
from services.gateway.routes.dashboard import STATIC
from shared.bus import MemoryBus, MemoryHub, Role, keys
from shared.messages import (
    PRIMITIVE_KINDS,
    CompressedImage,
    EStop,
    FoxgloveTime,
    ProgramMessage,
    RobotInfo,
    RobotState,
    SimInfo,
    TaskEvent,
    VLMRequest,
    VLMResponse,
)
from shared.program import parse_het
from shared.settings import Settings
from tests.services.test_gateway import parse_sse, submit
from tests.services.util import OBJECTS, ROBOT, SKILLS, eventually

PROGRAM = 'def main():\n    locate("red_block")\n\n    grasp("red_block")\n'


@dataclass
class Gateway:
    state: GatewayState
    client: httpx.AsyncClient
    bus: MemoryBus  # what the rest of the cluster publishes on


@pytest.fixture
async def gw(hub: MemoryHub) -> AsyncIterator[Gateway]:
    """The gateway's app fed by its real subscriptions; streams last 0.5 s, so a test reads each one whole."""
    bus = MemoryBus(hub, "gateway", role=Role.OBSERVER)
    state = GatewayState(
        bus=bus, settings=Settings(robot_id=ROBOT, query_timeout_s=1.0, sse_max_s=0.5, camera_sse_hz=20)
    )
    state.robots[ROBOT] = RobotInfo(robot=ROBOT, primitives=list(PRIMITIVE_KINDS))
    state.sims[ROBOT] = SimInfo(robot=ROBOT, scenes=["block_picking"], anomalies=["gripper_slip"])
    subscribe(state, Lifelines(state))
    others = MemoryBus(hub, "robot-sim", role=Role.SIMULATOR)
    transport = httpx.ASGITransport(app=create_app(state))
    async with httpx.AsyncClient(transport=transport, base_url="http://gateway") as client:
        yield Gateway(state, client, others)
    await bus.close()
    await others.close()


def jpeg(colour: tuple[int, int, int]) -> bytes:
    out = io.BytesIO()
    Image.new("RGB", (32, 24), colour).save(out, format="JPEG")
    return out.getvalue()


def frame(data: bytes | str, fmt: str = "jpeg") -> CompressedImage:
    text = data if isinstance(data, str) else base64.b64encode(data).decode()
    return CompressedImage(timestamp=FoxgloveTime(sec=100, nsec=0), frame_id="camera", data=text, format=fmt)


# ---------------------------------------------------------------- the page
async def test_the_page_and_its_files_are_served(gw: Gateway) -> None:
    page = await gw.client.get("/")
    assert page.status_code == 200 and page.headers["content-type"].startswith("text/html")
    loaded = re.findall(r'(?:src|href)="([^"]+)"', page.text)
    assert "/static/dashboard.js" in loaded and "/static/dashboard.css" in loaded
    for url in loaded:
        assert url.startswith(("/", "data:")), f"the page loads {url} from elsewhere"
        if url.startswith("/"):
            assert (await gw.client.get(url)).status_code == 200, url
    assert (await gw.client.get("/static/nothing.js")).status_code == 404
    assert "/" not in (await gw.client.get("/openapi.json")).json()["paths"]  # a page, not an API operation


def test_the_static_files_load_nothing_from_elsewhere() -> None:
    """No CDN: the only absolute URL in the page's files is the SVG namespace (a name, never fetched)."""
    for path in STATIC.iterdir():
        urls = set(re.findall(r"https?://[^\s\"'`)]+", path.read_text()))
        assert urls <= {"http://www.w3.org/2000/svg"}, (path.name, urls)


# ---------------------------------------------------------------- the camera
async def test_the_latest_frame_is_served_as_a_jpeg(gw: Gateway) -> None:
    before = await gw.client.get(f"/robots/{ROBOT}/camera.jpg")
    assert before.status_code == 404 and "no frame yet" in before.json()["error"]
    unknown = await gw.client.get("/robots/nobody/camera.jpg")
    assert unknown.status_code == 404 and "nobody" in unknown.json()["error"]
    red, blue = jpeg((200, 0, 0)), jpeg((0, 0, 200))
    await gw.bus.publish(keys.camera_rgb(ROBOT), frame(red))
    await gw.bus.publish(keys.camera_rgb(ROBOT), frame(blue))
    await eventually(lambda: (f := gw.state.cameras.latest(ROBOT)) is not None and f.jpeg == blue, what="the frame")
    resp = await gw.client.get(f"/robots/{ROBOT}/camera.jpg")
    assert resp.status_code == 200 and resp.headers["content-type"] == "image/jpeg"
    assert resp.content == blue  # the newest one, as it came


async def test_a_frame_that_is_not_a_jpeg_is_counted_malformed(gw: Gateway) -> None:
    await gw.bus.publish(keys.camera_rgb(ROBOT), frame(jpeg((0, 200, 0))))
    await eventually(lambda: gw.state.cameras.latest(ROBOT) is not None, what="the first frame")
    for bad in (frame("not base64 at all!"), frame(b"GIF89a..."), frame(jpeg((1, 2, 3)), fmt="png")):
        await gw.bus.publish(keys.camera_rgb(ROBOT), bad)
    await eventually(lambda: gw.state.bus.stats.malformed == 3, what="three malformed frames counted")
    kept = gw.state.cameras.latest(ROBOT)
    assert kept is not None and kept.jpeg == jpeg((0, 200, 0))  # the good frame stays


async def test_the_camera_stream_pushes_new_frames_and_leaves_out_repeats(gw: Gateway) -> None:
    green, blue = jpeg((0, 200, 0)), jpeg((0, 0, 200))
    await gw.bus.publish(keys.camera_rgb(ROBOT), frame(green))
    await eventually(lambda: gw.state.cameras.latest(ROBOT) is not None, what="a frame")
    cameras, real = gw.state.cameras, gw.state.cameras.newer
    turns = 0

    async def newer(robot: str, than: int, timeout: float) -> Any:
        """While the stream waits for its 2nd frame: a new picture; for its 3rd: the same picture again."""
        nonlocal turns
        turns += 1
        if turns in (2, 3):
            cameras.put(ROBOT, frame(blue))
        return await real(robot, than, timeout)

    cameras.newer = newer  # type: ignore[method-assign]
    resp = await gw.client.get(f"/robots/{ROBOT}/camera")
    assert resp.status_code == 200 and resp.headers["content-type"].startswith("text/event-stream")
    events = parse_sse(resp.text)
    assert turns >= 3 and [e["event"] for e in events] == ["frame", "frame"]
    assert [base64.b64decode(e["data"]["jpeg"]) for e in events] == [green, blue]  # the repeat is left out
    assert events[0]["data"]["robot"] == ROBOT and events[0]["data"]["time"] == 100.0
    assert (await gw.client.get("/robots/nobody/camera")).status_code == 404


# ---------------------------------------------------------------- GET /events
async def test_events_lists_tasks_and_robots(gw: Gateway) -> None:
    task_id = await submit(gw)
    gw.state.estops[ROBOT] = EStop(engaged=True, reason="someone in the cell")
    events = parse_sse((await gw.client.get("/events")).text)
    tasks = [e["data"] for e in events if e["event"] == "task"]
    robots = [e["data"] for e in events if e["event"] == "robot"]
    assert tasks == [{"id": task_id, "status": "queued", "instruction": "pick up the red block"}]
    assert [(r["id"], r["estop"]) for r in robots] == [(ROBOT, {"engaged": True, "reason": "someone in the cell"})]


async def test_events_sends_a_task_again_when_its_status_changes(gw: Gateway) -> None:
    task_id = await submit(gw)
    await gw.bus.publish(keys.task_event(task_id), TaskEvent(task_id=task_id, kind="status", status="planning"))
    await eventually(lambda: (r := gw.state.book.get(task_id)) is not None and r.status == "planning", what="planning")
    events = parse_sse((await gw.client.get("/events")).text)
    assert [e["data"]["status"] for e in events if e["event"] == "task"] == ["planning"]  # the line as it is now


# ---------------------------------------------------------------- what the record keeps
async def test_the_record_keeps_each_vlm_call_with_its_tokens(gw: Gateway) -> None:
    task_id = await submit(gw)
    base = {"task_id": task_id, "call_index": 1, "backend": "openai", "model": "gpt-4o"}
    long_prompt = "x" * (VLM_TEXT_CHARS + 10)
    request = VLMRequest(
        **base,
        image=True,
        messages=[
            {"role": "system", "content": long_prompt},
            {"role": "user", "content": [{"type": "text", "text": "pick up the red block"}, {"type": "image_url"}]},
        ],
    )
    usage = {"prompt_tokens": 1200, "completion_tokens": 80, "total_tokens": 1280}
    answer = VLMResponse(**base, ok=True, text="def main(): ...", latency_s=1.5, usage=usage)
    await gw.bus.publish(keys.vlm_response(task_id), answer)  # the answer may overtake its request
    await gw.bus.publish(keys.vlm_request(task_id), request)
    await eventually(lambda: [set(c) >= {"request", "answer"} for c in record(gw, task_id)["vlm"]] == [True])
    [call] = (await gw.client.get(f"/tasks/{task_id}")).json()["vlm"]
    assert (call["call"], call["model"], call["image"], call["ok"], call["usage"]) == (1, "gpt-4o", True, True, usage)
    system, user = call["request"]
    assert system["text"].endswith("[... 10 more characters]") and len(system["text"]) < VLM_TEXT_CHARS + 40
    assert user == {"role": "user", "text": "pick up the red block\n[image_url]"}
    assert call["answer"] == "def main(): ..." and call["latency_s"] == 1.5


def record(gw: Gateway, task_id: str) -> dict[str, Any]:
    """The task's record as the book holds it now."""
    rec = gw.state.book.get(task_id)
    assert rec is not None
    return rec.model_dump(mode="json")


async def test_the_record_keeps_the_line_of_each_node(gw: Gateway) -> None:
    task_id = await submit(gw)
    program = parse_het(PROGRAM, SKILLS, OBJECTS)
    await gw.bus.publish(
        keys.task_program(task_id), ProgramMessage(task_id=task_id, ok=True, text=PROGRAM, program=program)
    )
    await eventually(lambda: record(gw, task_id)["node_lines"], what="the node lines")
    lines = (await gw.client.get(f"/tasks/{task_id}")).json()["node_lines"]
    text = PROGRAM.split("\n")
    by_line = {text[line - 1].strip() for line in lines.values()}
    assert by_line >= {'locate("red_block")', 'grasp("red_block")'}


async def test_events_carry_the_robot_clock_once_the_scene_is_loaded(gw: Gateway) -> None:
    task_id = await submit(gw)  # its `queued` event came before any robot state
    state = RobotState(robot=ROBOT, sim_time=7.5, joints=[0.0] * 6, gripper=0.08, tcp=(0.0, 0.4, 0.3))
    await gw.bus.publish(keys.robot_state(ROBOT), state)
    await eventually(lambda: ROBOT in gw.state.states, what="the robot's state")
    for ev in (
        TaskEvent(task_id=task_id, kind="info", message="task begun"),  # before planning: the last episode's clock
        TaskEvent(task_id=task_id, kind="status", status="planning"),
        TaskEvent(task_id=task_id, kind="node", message="n1 started", data={"node": "n1", "state": "started"}),
    ):
        await gw.bus.publish(keys.task_event(task_id), ev)
    await eventually(lambda: len(record(gw, task_id)["events"]) == 4, what="the events")
    events = (await gw.client.get(f"/tasks/{task_id}")).json()["events"]
    assert [e.get("sim_time") for e in events] == [None, None, 7.5, 7.5]
