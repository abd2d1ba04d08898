"""The cortex: the offline planner, the plan step over an in-memory bus, the prompt, and the OpenAI backend
against a real local HTTP server."""

from __future__ import annotations

import asyncio
import json
import time
from collections.abc import AsyncIterator, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pytest
import pytest_asyncio

from services.memory.core import TaskMemory
from services.planner import offline
from services.planner.backends import (
    OfflinePlanner,
    OpenAIChatBackend,
    PlanContext,
    ReplayBackend,
    VLMAnswer,
    make_backend,
)
from services.planner.core import Planner
from services.planner.prompt import build_messages, memory_lines, tokens, without_image
from services.recorder.core import McapRecorder
from shared import latency
from shared.bus import Envelope, MemoryBus, MemoryHub, Meta, keys
from shared.errors import ConfigError, PlannerRefused, VLMError
from shared.latency import Latency
from shared.llm.openai_chat import has_image, text_only
from shared.messages import (
    ContextRequest,
    MemoryContext,
    MemoryEntry,
    Observation,
    ObserveRequest,
    PerceivedObject,
    PlanRequest,
    ReuseAnswer,
    ReuseRequest,
    TaskResult,
    VLMRequest,
    VLMResponse,
)
from shared.program import PROGRAM_SCHEMA, HetProgram, SkillNode, extract_program_text, parse_het, to_text
from shared.settings import Settings, load_settings
from tests.services.util import OBJECTS, ROBOT, SKILLS, FakeHTTP, Probe, eventually

IMAGE_B64 = "/9j/4AAQSkZJRgABAQ" * 10
GOOD = (
    '```python\ndef main():\n    locate("red_block")\n    move_above("red_block")\n'
    '    grasp("red_block")\n    lift()\n```'
)
BAD = "```python\ndef main(:\n    locate('red_block')\n```"


def plan_request(task_id: str = "t1", instruction: str = "pick up the red block") -> PlanRequest:
    return PlanRequest(task_id=task_id, robot=ROBOT, instruction=instruction, skills=SKILLS, objects=OBJECTS)


def skill_nodes(program: HetProgram) -> list[SkillNode]:
    """main's skill calls in order (the programs here are straight sequences)."""
    return [n for n in program.block(program.entry) if isinstance(n, SkillNode)]


# ---------------------------------------------------------------- offline planner
@pytest.mark.parametrize(
    ("instruction", "obj"),
    [
        ("pick up the red block", "red_block"),
        ("Pick up the green cube.", "green_block"),
        ("grab the blue block", "blue_block"),
        ("please lift the RED block up!", "red_block"),
    ],
)
async def test_offline_planner_writes_a_valid_pick_program(instruction: str, obj: str) -> None:
    answer = await OfflinePlanner().complete([], PlanContext(instruction=instruction, objects=OBJECTS))
    program = parse_het(extract_program_text(answer.text), SKILLS, OBJECTS)
    assert [(c.skill, c.args) for c in skill_nodes(program)] == [
        ("locate", {"object": obj}),
        ("move_above", {"object": obj}),
        ("grasp", {"object": obj}),
        ("lift", {}),
    ]


async def test_offline_planner_refuses_what_it_does_not_understand() -> None:
    with pytest.raises(PlannerRefused) as info:
        await OfflinePlanner().complete([], PlanContext(instruction="make me a sandwich", objects=OBJECTS))
    assert "does not understand" in str(info.value)
    assert "FB_VLM_BASE_URL" in str(info.value)
    assert "make me a sandwich" in str(info.value)


async def test_offline_planner_refuses_an_object_not_in_the_scene() -> None:
    with pytest.raises(PlannerRefused) as info:
        await OfflinePlanner().complete([], PlanContext(instruction="pick up the purple block", objects=OBJECTS))
    message = str(info.value)
    assert "purple_block" in message
    for obj in OBJECTS:
        assert obj in message


async def test_make_backend_picks_offline_without_a_url() -> None:
    assert isinstance(make_backend(Settings()), OfflinePlanner)
    backend = make_backend(Settings(vlm_base_url="http://127.0.0.1:1/v1", vlm_retries=0))
    assert isinstance(backend, OpenAIChatBackend) and backend.retries == 0
    await backend.aclose()


# ---------------------------------------------------------------- replay backend
def _record_vlm_calls(path: Path, calls: list[tuple[str, int, str, bool]]) -> None:
    """An MCAP with (task, call index, answer, ok) VLM request/response pairs, as the recorder writes them."""
    rec = McapRecorder(path)
    seq = 0
    for task, index, answer, ok in calls:
        instruction = f"pick up the {task.split('-')[0]} block"
        req = VLMRequest(
            task_id=task,
            call_index=index,
            backend="openai",
            model="m",
            messages=without_image(build_messages(instruction, SKILLS, None, None)),
        )
        resp = VLMResponse(
            task_id=task,
            call_index=index,
            backend="openai",
            model="m",
            ok=ok,
            text=answer if ok else "",
            error="" if ok else answer,
        )
        for key, msg in ((keys.vlm_request(task), req), (keys.vlm_response(task), resp)):
            rec.write(
                Envelope(key=key, payload=msg.to_bytes(), meta=Meta("planner/1", seq, time.time_ns(), msg.schema_id()))
            )
            seq += 1
    rec.finish()


async def test_replay_backend_answers_from_the_recording(tmp_path: Path) -> None:
    path = tmp_path / "episode.mcap"
    _record_vlm_calls(path, [("red-1", 1, "BAD", True), ("red-1", 2, GOOD, True), ("green-1", 1, "GREEN", True)])
    backend = make_backend(Settings(vlm=f"replay:{path}"))
    assert isinstance(backend, ReplayBackend) and backend.recorded == 3
    red = PlanContext(instruction="pick up the red block", objects=OBJECTS)
    first = build_messages(red.instruction, SKILLS, None, None)
    assert (await backend.complete(first, red)).text == "BAD"
    repair = build_messages(red.instruction, SKILLS, None, None, repair=("BAD", "line 1: no"))
    red_again = PlanContext(instruction="pick up the red block", objects=OBJECTS, call_index=2)
    assert (await backend.complete(repair, red_again)).text == GOOD
    green = PlanContext(instruction="pick up the green block", objects=OBJECTS)
    assert (await backend.complete(build_messages(green.instruction, SKILLS, None, None), green)).text == "GREEN"
    with pytest.raises(VLMError, match="no VLM answer"):
        await backend.complete(first, red)  # each recorded answer is used once


async def test_replay_backend_replays_a_recorded_failure(tmp_path: Path) -> None:
    path = tmp_path / "episode.mcap"
    _record_vlm_calls(path, [("red-1", 1, "VLM endpoint answered HTTP 500", False)])
    backend = ReplayBackend(path)
    ctx = PlanContext(instruction="pick up the red block", objects=OBJECTS)
    with pytest.raises(VLMError, match=r"\(recorded\) VLM endpoint answered HTTP 500"):
        await backend.complete(build_messages(ctx.instruction, SKILLS, None, None), ctx)


def test_replay_backend_needs_an_existing_file(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="no such recording"):
        ReplayBackend(tmp_path / "missing.mcap")


# ---------------------------------------------------------------- Planner over the bus
@dataclass
class Scripted:
    """A backend that answers from a script and keeps the messages it was sent."""

    answers: list[str | Exception]
    name: str = "scripted"
    model: str = "script-1"
    calls: list[list[dict[str, Any]]] = field(default_factory=list)

    async def complete(self, messages: list[dict[str, Any]], ctx: PlanContext) -> VLMAnswer:
        self.calls.append(messages)
        answer = self.answers[len(self.calls) - 1]
        if isinstance(answer, Exception):
            raise answer
        return VLMAnswer(text=answer, latency_s=0.01, usage={"prompt_tokens": 10, "completion_tokens": 5})

    def sends_images(self, messages: list[dict[str, Any]]) -> bool:
        return False

    async def aclose(self) -> None:
        pass


@pytest.fixture
async def services(hub: MemoryHub) -> AsyncIterator[dict[str, list[Any]]]:
    """Fake memory and robot queryables; yields the requests they got."""
    bus = MemoryBus(hub, "fakes")
    seen: dict[str, list[Any]] = {"memory": [], "observe": []}

    async def on_context(req: ContextRequest) -> MemoryContext:
        seen["memory"].append(req)
        entry = MemoryEntry(
            task_id="old",
            instruction="pick up the red block",
            program='def main():\n    locate("red_block")\n',
            status="succeeded",
            finished_at=1.0,
        )
        return MemoryContext(entries=[entry], total_tasks=1)

    async def on_observe(req: ObserveRequest) -> Observation:
        seen["observe"].append(req)
        objs = [PerceivedObject(name="red_block", position=(0.41234, -0.1, 0.02), pixels=300)]
        return Observation(robot=ROBOT, sim_time=1.0, objects=objs, image_jpeg_b64=IMAGE_B64, width=8, height=8)

    bus.serve(keys.memory_context(), ContextRequest, on_context)
    bus.serve(keys.perception_observe(ROBOT), ObserveRequest, on_observe)
    yield seen
    await bus.close()


async def test_plan_with_memory_and_camera(hub: MemoryHub, probe: Probe, services: dict[str, list[Any]]) -> None:
    backend = Scripted([GOOD])
    planner = Planner(MemoryBus(hub, "planner"), backend, query_timeout_s=1.0)
    msg = await planner.plan(plan_request())
    assert msg.ok and msg.error == ""
    assert msg.vlm_calls == 1 and msg.task_id == "t1"
    assert msg.program is not None
    assert [c.skill for c in skill_nodes(msg.program)] == ["locate", "move_above", "grasp", "lift"]
    assert msg.text.startswith("def main():") and "```" not in msg.text
    assert msg.generation_s >= 0

    [ctx_req] = services["memory"]
    assert ctx_req.instruction == "pick up the red block" and ctx_req.robot == ROBOT
    assert len(services["observe"]) == 1

    # the backend got the image, the scene metadata and the memory in its prompt
    [messages] = backend.calls
    user = messages[1]["content"]
    assert {"type": "image_url", "image_url": {"url": f"data:image/jpeg;base64,{IMAGE_B64}"}} in user
    text = user[0]["text"]
    assert "0.412" in text and "block_picking" not in text  # the camera's objects, and no scene's name
    assert "'pick up the red block' -> succeeded" in text
    assert "Instruction: pick up the red block" in text
    assert "evaluate" not in text  # executor-only skill is not offered

    await asyncio.sleep(0.01)
    [vreq] = probe.of(VLMRequest, keys.vlm_request("t1"))
    [vresp] = probe.of(VLMResponse, keys.vlm_response("t1"))
    assert (vreq.call_index, vreq.backend, vreq.model) == (1, "scripted", "script-1")
    assert IMAGE_B64 not in json.dumps(vreq.messages)  # the bus copy has no image
    assert vresp.ok and vresp.text == GOOD and vresp.usage == {"prompt_tokens": 10, "completion_tokens": 5}
    await planner.bus.close()


async def test_plan_with_the_offline_planner(hub: MemoryHub, probe: Probe, services: dict[str, list[Any]]) -> None:
    planner = Planner(MemoryBus(hub, "planner"), OfflinePlanner(), query_timeout_s=1.0)
    msg = await planner.plan(plan_request(instruction="grab the blue block"))
    assert msg.ok and msg.vlm_calls == 1
    assert msg.program is not None and skill_nodes(msg.program)[0].args == {"object": "blue_block"}
    await asyncio.sleep(0.01)
    assert len(probe.of(VLMRequest)) == 1 and len(probe.of(VLMResponse)) == 1
    assert probe.of(VLMResponse)[0].backend == "offline"
    await planner.bus.close()


async def test_the_offline_planner_calls_a_learned_skill_memory_offers(hub: MemoryHub) -> None:
    """The learned skill reaches the offline planner through memory's context, as it reaches a VLM's prompt; the
    program calls it, and the planner appends its definition before the parser checks the call."""
    memory = TaskMemory(":memory:")
    pick = "pick up the red block"
    first = to_text(parse_het(extract_program_text(offline.program_for(pick, OBJECTS)), SKILLS, OBJECTS))
    for i in range(6):
        source = {"kind": "vlm"} if i == 0 else {"kind": "memory", **memory.reuse(pick, OBJECTS).source}
        memory.record(
            TaskResult(
                task_id=f"p{i}", robot=ROBOT, instruction=pick, outcome="completed", first_program=first,
                attempts=1, objects=OBJECTS, plan_source=source,
            )
        )  # fmt: skip
    fakes = MemoryBus(hub, "fakes")

    async def context(req: ContextRequest) -> MemoryContext:
        return memory.context(req.instruction, robot=req.robot)

    async def no_reuse(req: ReuseRequest) -> ReuseAnswer:  # the stored program would be reused: not this time
        return ReuseAnswer(why="not here")

    fakes.serve(keys.memory_context(), ContextRequest, context)
    fakes.serve(keys.memory_reuse(), ReuseRequest, no_reuse)
    planner = Planner(MemoryBus(hub, "planner"), OfflinePlanner(), query_timeout_s=1.0, memory=True)
    msg = await planner.plan(plan_request(instruction="grab the blue block"))
    assert msg.ok and msg.vlm_calls == 1, msg.error
    assert 'learned_pick_v1("blue_block")' in msg.text and "def learned_pick_v1(object):" in msg.text
    assert msg.program is not None and "learned_pick_v1" in msg.program.functions
    await planner.bus.close()
    await fakes.close()
    memory.close()


async def test_plan_without_memory_and_camera(hub: MemoryHub) -> None:
    backend = Scripted([GOOD])
    planner = Planner(MemoryBus(hub, "planner"), backend, query_timeout_s=0.05)
    msg = await planner.plan(plan_request())
    assert msg.ok and msg.vlm_calls == 1
    content = backend.calls[0][1]["content"]
    assert [p["type"] for p in content] == ["text"]  # no image
    assert "Memory:" not in content[0]["text"]
    await planner.bus.close()


async def test_plan_when_memory_and_camera_hang(hub: MemoryHub) -> None:
    slow = MemoryBus(hub, "slow")

    async def hang(_: Any) -> MemoryContext:
        await asyncio.sleep(10)
        raise AssertionError("unreachable")

    slow.serve(keys.memory_context(), ContextRequest, hang)
    slow.serve(keys.perception_observe(ROBOT), ObserveRequest, hang)
    planner = Planner(MemoryBus(hub, "planner"), Scripted([GOOD]), query_timeout_s=0.05)
    t0 = time.perf_counter()
    msg = await planner.plan(plan_request())
    assert msg.ok and time.perf_counter() - t0 < 1.0
    await planner.bus.close()
    await slow.close()


async def test_plan_repairs_a_program_that_does_not_parse(hub: MemoryHub, probe: Probe) -> None:
    backend = Scripted([BAD, GOOD])
    planner = Planner(MemoryBus(hub, "planner"), backend, query_timeout_s=0.05)
    msg = await planner.plan(plan_request())
    assert msg.ok and msg.vlm_calls == 2
    second = backend.calls[1]
    assert second[-2] == {"role": "assistant", "content": BAD}
    repair = second[-1]["content"]
    assert second[-1]["role"] == "user"
    assert "syntax error" in repair and "line 1" in repair
    await asyncio.sleep(0.01)
    assert [r.call_index for r in probe.of(VLMRequest)] == [1, 2]
    assert [r.call_index for r in probe.of(VLMResponse)] == [1, 2]
    await planner.bus.close()


async def test_plan_gives_up_after_two_bad_programs(hub: MemoryHub) -> None:
    backend = Scripted([BAD, 'def main():\n    fly_to("moon")\n', GOOD])
    planner = Planner(MemoryBus(hub, "planner"), backend, query_timeout_s=0.05)
    msg = await planner.plan(plan_request())
    assert not msg.ok and msg.program is None
    assert msg.vlm_calls == 2 and len(backend.calls) == 2
    assert "rejected" in msg.error and "fly_to" in msg.error
    await planner.bus.close()


async def test_plan_rejects_a_program_calling_evaluate(hub: MemoryHub) -> None:
    backend = Scripted(["def main():\n    evaluate()\n"] * 2)
    planner = Planner(MemoryBus(hub, "planner"), backend, query_timeout_s=0.05)
    msg = await planner.plan(plan_request())
    assert not msg.ok and "evaluate" in msg.error
    await planner.bus.close()


async def test_plan_reports_a_backend_error(hub: MemoryHub, probe: Probe) -> None:
    backend = Scripted([VLMError("VLM endpoint answered HTTP 500: boom")])
    planner = Planner(MemoryBus(hub, "planner"), backend, query_timeout_s=0.05)
    msg = await planner.plan(plan_request())
    assert not msg.ok and msg.vlm_calls == 1 and "HTTP 500" in msg.error
    await asyncio.sleep(0.01)
    [resp] = probe.of(VLMResponse)
    assert not resp.ok and "HTTP 500" in resp.error
    await planner.bus.close()


async def test_plan_offline_refusal_is_a_failed_program(hub: MemoryHub) -> None:
    planner = Planner(MemoryBus(hub, "planner"), OfflinePlanner(), query_timeout_s=0.05)
    msg = await planner.plan(plan_request(instruction="make me a sandwich"))
    assert not msg.ok and msg.vlm_calls == 1
    assert "does not understand" in msg.error and "FB_VLM_BASE_URL" in msg.error
    await planner.bus.close()


# ---------------------------------------------------------------- prompt
def test_build_messages_carries_the_image_and_without_image_strips_it() -> None:
    obs = Observation(robot=ROBOT, sim_time=0.0, objects=[], image_jpeg_b64=IMAGE_B64)
    messages = build_messages("pick up the red block", SKILLS[:4], obs, None)
    assert messages[0]["role"] == "system" and "def main():" in messages[0]["content"]
    parts = messages[1]["content"]
    [image] = [p for p in parts if p["type"] == "image_url"]
    assert image["image_url"]["url"] == f"data:image/jpeg;base64,{IMAGE_B64}"
    assert "- lift(height: float = 0.15): lift what the gripper holds" in parts[0]["text"]
    assert "- locate(object: object):" in parts[0]["text"]

    stripped = without_image(messages)
    assert IMAGE_B64 not in json.dumps(stripped) and "base64" not in json.dumps(stripped)
    [placeholder] = [p for p in stripped[1]["content"] if p["type"] == "image_url"]
    assert placeholder["image_url"]["url"].startswith("<jpeg, ")
    assert stripped[1]["content"][0] == parts[0]
    # the original is not changed
    assert messages[1]["content"][1]["image_url"]["url"].startswith("data:image/jpeg;base64,")


def test_build_messages_without_observation_has_no_image() -> None:
    messages = build_messages("pick", SKILLS, None, None, repair=("old answer", "line 2, column 5: boom"))
    assert [p["type"] for p in messages[1]["content"]] == ["text"]
    assert messages[2] == {"role": "assistant", "content": "old answer"}
    assert "line 2, column 5: boom" in messages[3]["content"]
    assert without_image(messages) == messages


# ---------------------------------------------------------------- OpenAI backend against a real HTTP server
# The modes whose answer is the same whatever was asked: HTTP errors and malformed completions.
CANNED: dict[str, tuple[int, bytes]] = {
    "400": (400, b'{"error": {"message": "bad request: unknown field"}}'),
    "500": (500, b'{"error": {"message": "the model crashed"}}'),
    "429": (429, b'{"error": {"message": "rate limit reached, retry in 20 s"}}'),
    "malformed": (200, b'{"choices": [{"message": '),
    "no choices": (200, b'{"id": "c1", "object": "chat.completion"}'),
    "empty choices": (200, b'{"choices": []}'),
    "null content": (200, b'{"choices": [{"message": {"role": "assistant", "content": null}}]}'),
    "array": (200, b"[1, 2]"),
}


class FakeOpenAI:
    """POST /v1/chat/completions on 127.0.0.1, with a mode that picks the answer."""

    def __init__(self) -> None:
        self.mode = "ok"
        self.script: list[str] = []  # modes for the next requests, one each, before `mode` applies again
        self.requests: list[dict[str, Any]] = []
        self.http = FakeHTTP(self._post)
        self.base_url = self.http.url

    def _post(self, path: str, headers: dict[str, str], body: bytes) -> tuple[int, bytes, dict[str, str]]:
        self.requests.append({"path": path, "headers": headers, "body": json.loads(body)})
        status, payload = self.answer(path)
        sent = {"content-type": "application/json"}
        if status == 429:
            sent["retry-after"] = "0.05"
        return status, payload, sent

    def answer(self, path: str) -> tuple[int, bytes]:
        completion = {
            "id": "c1",
            "object": "chat.completion",
            "choices": [{"index": 0, "message": {"role": "assistant", "content": GOOD}, "finish_reason": "stop"}],
            "usage": {
                "prompt_tokens": 120,
                "completion_tokens": 30,
                "total_tokens": 150,
                "prompt_tokens_details": {"cached_tokens": 0},
            },
        }
        if path != "/v1/chat/completions":
            return 404, b'{"error": "no such route"}'
        mode = self.script.pop(0) if self.script else self.mode
        if mode in CANNED:
            return CANNED[mode]
        if mode == "ok":
            return 200, json.dumps(completion).encode()
        if mode == "usage not a dict":
            return 200, json.dumps({**completion, "usage": "n/a"}).encode()
        if mode == "json":  # structured output: the program in a JSON object's field
            content = json.dumps({"reasoning": "pick it up", "program": extract_program_text(GOOD)})
            answer = {**completion, "choices": [{"index": 0, "message": {"role": "assistant", "content": content}}]}
            return 200, json.dumps(answer).encode()
        if mode == "no structured output":  # as vLLM without guided decoding, or an old Ollama
            if "response_format" in self.requests[-1]["body"]:
                return 400, b'{"error": {"message": "response_format json_schema is not supported"}}'
            return 200, json.dumps(completion).encode()
        if mode == "text only":  # llama.cpp's server with a model that has no vision projector
            if has_image(self.requests[-1]["body"]["messages"]):
                return 500, b'{"error": {"code": 500, "message": "image input is not supported - hint: mmproj"}}'
            return 200, json.dumps(completion).encode()
        if mode == "slow":
            time.sleep(1.0)
            return 200, json.dumps(completion).encode()
        raise AssertionError(mode)

    def close(self) -> None:
        self.http.close()


@pytest.fixture(scope="module")
def fake_openai() -> Iterator[FakeOpenAI]:
    server = FakeOpenAI()
    yield server
    server.close()


@pytest.fixture
def openai(fake_openai: FakeOpenAI) -> FakeOpenAI:
    fake_openai.mode = "ok"
    fake_openai.requests.clear()
    return fake_openai


def _backend(
    server: FakeOpenAI, api_key: str | None = "sk-test", timeout_s: float = 5.0, retries: int = 0, images: str = "on"
) -> OpenAIChatBackend:
    return OpenAIChatBackend(
        server.base_url,
        "gpt-test",
        api_key,
        timeout_s=timeout_s,
        max_tokens=256,
        retries=retries,
        backoff_s=0.01,
        images=images,
    )


CTX = PlanContext(instruction="pick up the red block", objects=OBJECTS)

# An httpx client costs a few hundred ms to create (its SSL context): the tests below share one, on one loop.
module_loop = pytest.mark.asyncio(loop_scope="module")


@pytest_asyncio.fixture(loop_scope="module", scope="module")
async def shared_backend(fake_openai: FakeOpenAI) -> AsyncIterator[OpenAIChatBackend]:
    backend = _backend(fake_openai, timeout_s=0.3)
    yield backend
    await backend.aclose()


@module_loop
async def test_openai_backend_normal_completion(openai: FakeOpenAI, shared_backend: OpenAIChatBackend) -> None:
    obs = Observation(robot=ROBOT, sim_time=0.0, objects=[], image_jpeg_b64=IMAGE_B64)
    messages = build_messages("pick up the red block", SKILLS, obs, None)
    answer = await shared_backend.complete(messages, CTX)
    assert answer.text == GOOD and answer.latency_s > 0
    assert answer.usage == {"prompt_tokens": 120, "completion_tokens": 30, "total_tokens": 150}
    [req] = openai.requests
    assert req["path"] == "/v1/chat/completions"
    assert req["headers"]["Authorization"] == "Bearer sk-test"
    body = req["body"]
    assert body["model"] == "gpt-test" and body["max_tokens"] == 256 and body["temperature"] == 0
    assert body["messages"] == messages
    [image] = [p for p in body["messages"][1]["content"] if p["type"] == "image_url"]
    assert image["image_url"]["url"] == f"data:image/jpeg;base64,{IMAGE_B64}"


def _with_image() -> list[dict[str, Any]]:
    obs = Observation(robot=ROBOT, sim_time=0.0, objects=[], image_jpeg_b64=IMAGE_B64)
    return build_messages("pick up the red block", SKILLS, obs, None)


@module_loop
async def test_a_text_only_endpoint_is_asked_again_without_the_image_and_never_sent_one_again(
    openai: FakeOpenAI, hub: MemoryHub
) -> None:
    probe = Probe(hub)  # on this test's loop (the module's)
    openai.mode = "text only"
    backend = _backend(openai, retries=2, images="auto")
    planner = Planner(MemoryBus(hub, "planner"), backend, query_timeout_s=0.05)
    try:
        first = await backend.complete(_with_image(), CTX)
        assert first.text == GOOD and first.image_refused and not first.image_sent
        assert [has_image(r["body"]["messages"]) for r in openai.requests] == [True, False]  # no retry of the same
        assert openai.requests[1]["body"]["messages"][1]["content"] == text_only(_with_image())[1]["content"]
        assert isinstance(openai.requests[1]["body"]["messages"][1]["content"], str)  # the scene's text remains
        assert not backend.sends_images(_with_image())
        openai.requests.clear()
        again = await backend.complete(_with_image(), CTX)
        assert not again.image_refused and [has_image(r["body"]["messages"]) for r in openai.requests] == [False]
        msg = await planner.plan(plan_request())  # the bus says it was not sent, and so does the plan's source
        assert msg.ok and msg.plan_source["image"] is False
        await asyncio.sleep(0.01)
        assert [r.image for r in probe.of(VLMRequest)] == [False]
        assert [r.image_sent for r in probe.of(VLMResponse)] == [False]
    finally:
        await backend.aclose()
        await planner.bus.close()
        await probe.bus.close()


@module_loop
async def test_images_on_fails_with_the_setting_named_and_off_never_sends_one(openai: FakeOpenAI) -> None:
    openai.mode = "text only"
    on = _backend(openai, retries=2, images="on")
    try:
        with pytest.raises(VLMError, match=r"image input is not supported.*FB_VLM_IMAGES=off"):
            await on.complete(_with_image(), CTX)
        assert len(openai.requests) == 1  # a refusal is not retried
    finally:
        await on.aclose()
    openai.requests.clear()
    openai.mode = "ok"
    off = _backend(openai, images="off")
    try:
        answer = await off.complete(_with_image(), CTX)
        assert not answer.image_sent and not has_image(openai.requests[0]["body"]["messages"])
    finally:
        await off.aclose()
    with pytest.raises(ValueError, match="images must be one of"):
        _backend(openai, images="sometimes")


@module_loop
async def test_openai_backend_drives_the_planner(
    openai: FakeOpenAI, shared_backend: OpenAIChatBackend, hub: MemoryHub
) -> None:
    planner = Planner(MemoryBus(hub, "planner"), shared_backend, query_timeout_s=0.05)
    msg = await planner.plan(plan_request())
    await planner.bus.close()
    assert msg.ok and msg.vlm_calls == 1
    assert len(openai.requests) == 1


@module_loop
@pytest.mark.parametrize(
    ("mode", "words"),
    [
        ("500", ["HTTP 500", "the model crashed"]),
        ("429", ["HTTP 429", "rate limit"]),
        ("malformed", ["not a chat completion"]),
        ("no choices", ["not a chat completion", "choices"]),
        ("empty choices", ["not a chat completion"]),
        ("null content", ["not a chat completion", "not a string"]),
        ("array", ["not a chat completion"]),
        ("slow", ["gave no answer within 0.3 s per attempt"]),
    ],
)
async def test_openai_backend_errors_are_vlm_errors(
    openai: FakeOpenAI, shared_backend: OpenAIChatBackend, mode: str, words: list[str]
) -> None:
    openai.mode = mode
    with pytest.raises(VLMError) as info:
        await shared_backend.complete(build_messages("pick", SKILLS, None, None), CTX)
    for word in words:
        assert word in str(info.value), str(info.value)


@module_loop
@pytest.mark.parametrize("failures", [["429"], ["500", "500"], ["slow"], ["429", "slow"]])
async def test_openai_backend_retries_rate_limits_server_errors_and_timeouts(
    openai: FakeOpenAI, failures: list[str]
) -> None:
    backend = _backend(openai, timeout_s=0.3, retries=2)
    openai.script = [*failures, "ok"]
    try:
        answer = await backend.complete(build_messages("pick", SKILLS, None, None), CTX)
    finally:
        await backend.aclose()
    assert answer.text == GOOD
    assert answer.attempts == len(failures) + 1 == len(openai.requests)


@module_loop
async def test_openai_backend_gives_up_after_its_retries(openai: FakeOpenAI) -> None:
    backend = _backend(openai, timeout_s=0.3, retries=2)
    openai.script = ["500", "429", "500"]
    try:
        with pytest.raises(VLMError, match=r"HTTP 500.*after 3 attempts"):
            await backend.complete(build_messages("pick", SKILLS, None, None), CTX)
    finally:
        await backend.aclose()
    assert len(openai.requests) == 3


@module_loop
async def test_openai_backend_does_not_retry_a_client_error(openai: FakeOpenAI) -> None:
    backend = _backend(openai, timeout_s=0.3, retries=2)
    openai.script = ["400"]
    try:
        with pytest.raises(VLMError, match="HTTP 400"):
            await backend.complete(build_messages("pick", SKILLS, None, None), CTX)
    finally:
        await backend.aclose()
    assert len(openai.requests) == 1


@module_loop
async def test_openai_backend_ignores_a_usage_that_is_not_an_object(
    openai: FakeOpenAI, shared_backend: OpenAIChatBackend
) -> None:
    openai.mode = "usage not a dict"  # used to raise AttributeError out of complete()
    answer = await shared_backend.complete(build_messages("pick", SKILLS, None, None), CTX)
    assert answer.text == GOOD and answer.usage == {}


@module_loop
async def test_openai_backend_without_api_key_sends_no_authorization(openai: FakeOpenAI) -> None:
    backend = _backend(openai, api_key=None)
    await backend.complete(build_messages("pick", SKILLS, None, None), CTX)
    await backend.aclose()
    assert "Authorization" not in openai.requests[0]["headers"]


async def test_openai_backend_unreachable_endpoint() -> None:
    with socket_closed_port() as port:
        backend = OpenAIChatBackend(f"http://127.0.0.1:{port}/v1", "m", None, timeout_s=1.0, max_tokens=64)
        with pytest.raises(VLMError) as info:
            await backend.complete([], CTX)
        await backend.aclose()
    assert "unreachable" in str(info.value) and str(port) in str(info.value)


class socket_closed_port:
    """A port that nothing listens on (bound, then released)."""

    def __enter__(self) -> int:
        import socket

        with socket.socket() as s:
            s.bind(("127.0.0.1", 0))
            return int(s.getsockname()[1])

    def __exit__(self, *exc: object) -> None:
        pass


# ---------------------------------------------------------------- structured output
@module_loop
@pytest.mark.parametrize("fmt", ["auto", "json_schema"])
async def test_openai_backend_asks_for_structured_output(openai: FakeOpenAI, hub: MemoryHub, fmt: str) -> None:
    openai.mode = "json"
    backend = OpenAIChatBackend(
        openai.base_url, "gpt-test", None, 5.0, 256, retries=0, response_format=fmt, json_schema=PROGRAM_SCHEMA
    )
    planner = Planner(MemoryBus(hub, "planner"), backend, query_timeout_s=0.05)
    probe = Probe(hub, "fb/vlm/**")
    msg = await planner.plan(plan_request())
    await planner.bus.close()
    await backend.aclose()
    [req] = openai.requests
    assert req["body"]["response_format"] == {"type": "json_schema", "json_schema": PROGRAM_SCHEMA}
    assert msg.ok and msg.vlm_calls == 1 and msg.text == extract_program_text(GOOD)
    await eventually(lambda: probe.of(VLMResponse), what="the VLM response on the bus")
    assert [r.response_format for r in probe.of(VLMResponse)] == ["json_schema"]
    await probe.bus.close()


@module_loop
async def test_openai_backend_json_object_mode(openai: FakeOpenAI) -> None:
    openai.mode = "json"
    backend = OpenAIChatBackend(openai.base_url, "m", None, 5.0, 256, retries=0, response_format="json_object")
    answer = await backend.complete(build_messages("pick", SKILLS, None, None), CTX)
    await backend.aclose()
    assert openai.requests[0]["body"]["response_format"] == {"type": "json_object"}
    assert answer.response_format == "json_object"
    assert "grasp" in extract_program_text(answer.text)


@module_loop
async def test_auto_falls_back_to_text_where_the_server_has_no_structured_output(openai: FakeOpenAI) -> None:
    openai.mode = "no structured output"
    backend = OpenAIChatBackend(
        openai.base_url, "m", None, 5.0, 256, retries=0, response_format="auto", json_schema=PROGRAM_SCHEMA
    )
    first = await backend.complete(build_messages("pick", SKILLS, None, None), CTX)
    second = await backend.complete(build_messages("pick", SKILLS, None, None), CTX)
    await backend.aclose()
    assert first.text == second.text == GOOD
    assert (first.response_format, second.response_format) == ("text", "text")
    # The refusal, the plain retry, then plain text straight away: the client remembers.
    assert ["response_format" in r["body"] for r in openai.requests] == [True, False, False]


@module_loop
async def test_a_required_json_schema_refused_by_the_server_is_a_readable_error(openai: FakeOpenAI) -> None:
    openai.mode = "no structured output"
    backend = OpenAIChatBackend(
        openai.base_url, "m", None, 5.0, 256, retries=0, response_format="json_schema", json_schema=PROGRAM_SCHEMA
    )
    with pytest.raises(VLMError, match=r"HTTP 400.*not supported"):
        await backend.complete(build_messages("pick", SKILLS, None, None), CTX)
    await backend.aclose()
    assert len(openai.requests) == 1


def test_structured_modes_need_a_schema_and_a_known_name() -> None:
    with pytest.raises(ValueError, match="needs a json_schema"):
        OpenAIChatBackend("http://127.0.0.1:1/v1", "m", None, 1.0, 64, response_format="json_schema")
    with pytest.raises(ValueError, match="must be one of"):
        OpenAIChatBackend("http://127.0.0.1:1/v1", "m", None, 1.0, 64, response_format="yaml")


def test_settings_choose_structured_output_by_default(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("FB_VLM_BASE_URL", "http://127.0.0.1:9/v1")
    backend = make_backend(Settings())
    assert isinstance(backend, OpenAIChatBackend)
    assert backend.response_format == "auto" and backend.json_schema == PROGRAM_SCHEMA
    monkeypatch.setenv("FB_VLM_RESPONSE_FORMAT", "xml")
    with pytest.raises(ConfigError, match="FB_VLM_RESPONSE_FORMAT"):
        load_settings()


# ------------------------------------------------------------------ reuse of a stored program (no VLM call)
STORED = 'def main():\n    locate("red_block")\n    pick("red_block")\n'


@pytest_asyncio.fixture
async def stored(hub: MemoryHub, services: dict[str, list[Any]]) -> AsyncIterator[dict[str, Any]]:
    """Memory's reuse answer, settable by the test; the requests it got."""
    state: dict[str, Any] = {"answer": ReuseAnswer(why="nothing stored"), "requests": []}
    bus = MemoryBus(hub, "memory-reuse")

    async def on_reuse(req: ReuseRequest) -> ReuseAnswer:
        state["requests"].append(req)
        return state["answer"]

    bus.serve(keys.memory_reuse(), ReuseRequest, on_reuse)
    yield state
    await bus.close()


async def test_a_stored_program_runs_with_no_vlm_call(hub: MemoryHub, stored: dict[str, Any]) -> None:
    source = {"template": 3, "source_task": "old", "uses": 4, "successes": 4}
    stored["answer"] = ReuseAnswer(program=STORED, signature="pick(object=red_block)", source=source)
    backend = Scripted([GOOD])
    msg = await Planner(MemoryBus(hub, "planner"), backend, query_timeout_s=1.0).plan(plan_request())
    assert msg.ok and msg.vlm_calls == 0 and backend.calls == []
    assert msg.plan_source == {"kind": "memory", "signature": "pick(object=red_block)", **source}
    assert msg.program is not None and [c.skill for c in skill_nodes(msg.program)] == ["locate", "pick"]
    [req] = stored["requests"]
    assert req.instruction == "pick up the red block" and "red_block" in req.objects


async def test_a_stored_program_that_does_not_fit_goes_to_the_vlm(hub: MemoryHub, stored: dict[str, Any]) -> None:
    stored["answer"] = ReuseAnswer(program='def main():\n    locate("purple_block")\n', source={"template": 1})
    backend = Scripted([GOOD])
    msg = await Planner(MemoryBus(hub, "planner"), backend, query_timeout_s=1.0).plan(plan_request())
    assert msg.ok and msg.vlm_calls == 1 and len(backend.calls) == 1
    assert msg.plan_source == {"kind": "vlm", "backend": "scripted", "model": "script-1", "image": False}


async def test_replans_and_memory_off_never_reuse(
    hub: MemoryHub, stored: dict[str, Any], services: dict[str, list[Any]]
) -> None:
    stored["answer"] = ReuseAnswer(program=STORED, source={"template": 1})
    replan = plan_request().model_copy(update={"attempt": 2, "anomaly": "red_block moved"})
    msg = await Planner(MemoryBus(hub, "planner"), Scripted([GOOD]), query_timeout_s=1.0).plan(replan)
    assert msg.vlm_calls == 1 and stored["requests"] == []
    off = Planner(MemoryBus(hub, "planner-off"), Scripted([GOOD]), query_timeout_s=1.0, memory=False)
    before = len(services["memory"])
    msg = await off.plan(plan_request())
    assert msg.vlm_calls == 1 and stored["requests"] == [] and len(services["memory"]) == before  # no context either


async def test_memorys_ablation_split_turns_off_the_prompts_context_or_the_reuse_alone(
    hub: MemoryHub, stored: dict[str, Any], services: dict[str, list[Any]]
) -> None:
    stored["answer"] = ReuseAnswer(program=STORED, signature="pick(object=red_block)", source={"template": 1})
    backend = Scripted([GOOD, GOOD])
    planner = Planner(MemoryBus(hub, "planner"), backend, query_timeout_s=1.0)
    msg = await planner.plan(plan_request().model_copy(update={"memory_context": False}))
    assert msg.vlm_calls == 0 and len(stored["requests"]) == 1  # reused, as with memory
    no_reuse = plan_request().model_copy(update={"reuse": False})
    msg = await planner.plan(no_reuse)
    assert msg.vlm_calls == 1 and len(stored["requests"]) == 1  # written by the VLM ...
    similar = "Memory: similar tasks done before"
    assert similar in json.dumps(backend.calls[-1])  # ... memory's similar task in its prompt
    msg = await planner.plan(no_reuse.model_copy(update={"memory_context": False}))
    assert msg.vlm_calls == 1 and similar not in json.dumps(backend.calls[-1])  # none of memory's context


def test_the_memory_part_of_the_prompt_has_a_hard_cap() -> None:
    entries = [
        MemoryEntry(
            task_id=f"t{i}",
            instruction="pick up the red block",
            program=STORED * 20,
            status="completed",
            finished_at=float(i),
        )
        for i in range(50)
    ]
    ctx = MemoryContext(
        entries=entries, total_tasks=50, recent=[f"t{i} 'pick up the red block' completed" for i in range(10)]
    )
    lines = memory_lines(ctx, 1500)
    assert tokens("\n".join(lines)) <= 1500
    assert "Recent on this robot (newest first):" in lines and sum(line.startswith("* ") for line in lines) >= 1
    assert memory_lines(ctx, 0) == []
    assert len(memory_lines(ctx, 100_000)) > len(lines)


async def test_each_answer_carries_its_modelled_latency(hub: MemoryHub, probe: Probe) -> None:
    """The cortex's latency in simulated time (shared.latency): per call, from the tokens the endpoint reported (or
    estimated from the texts); the reply adds up its calls', the failed first included."""
    backend = Scripted([BAD, GOOD])
    latency = Latency(fixed_s=0.5, prompt_tok_per_s=100.0, completion_tok_per_s=10.0)
    planner = Planner(MemoryBus(hub, "planner"), backend, query_timeout_s=0.05, latency=latency)
    msg = await planner.plan(plan_request())
    per_call = 0.5 + 10 / 100.0 + 5 / 10.0  # Scripted reports 10 prompt and 5 completion tokens
    assert msg.ok and msg.modelled_s == pytest.approx(2 * per_call)
    await asyncio.sleep(0.01)
    assert [r.modelled_s for r in probe.of(VLMResponse)] == pytest.approx([per_call, per_call])
    await planner.bus.close()


def test_a_latency_model_counts_what_the_endpoint_reported_or_estimates_it() -> None:
    assert latency.GPT_4_1.seconds(0, 89) == pytest.approx(1.52)  # 0.52 s to the first token, 89 tokens a second
    assert latency.NONE.seconds(1000, 1000) == 0.0
    m = Latency(fixed_s=1.0, prompt_tok_per_s=0.0, completion_tok_per_s=50.0)  # a rate of 0: in the fixed part
    assert m.of_call([{"role": "user", "content": "x" * 700}], "y" * 350) == pytest.approx(1.0 + 100 / 50.0)
    assert m.of_call([], "y" * 350, {"prompt_tokens": 9, "completion_tokens": 25}) == pytest.approx(1.5)
