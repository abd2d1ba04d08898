"""POST /tasks, GET /tasks, GET /tasks/{id}, GET /tasks/{id}/events (Server-Sent Events), DELETE /tasks/{id}."""

from __future__ import annotations

import asyncio
import json
import time
import uuid
from collections.abc import AsyncIterator
from typing import Annotated, Any

from fastapi import APIRouter, Header, Request
from fastapi.responses import JSONResponse, StreamingResponse
from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator
from pydantic.json_schema import JsonDict

from services.gateway.book import MAX_EVENTS_PER_TASK, TaskBook, TaskRecord
from services.gateway.deps import GatewayState, State
from shared.bus import keys
from shared.errors import BusError, BusTimeout, RemoteError
from shared.messages import (
    TERMINAL_STATUSES,
    BrainOptions,
    InjectSpec,
    SceneSpec,
    SetupReply,
    SetupRequest,
    TaskCancel,
    TaskEvent,
)

MAX_BODY_BYTES = 64 * 1024
KEEPALIVE_S = 10.0

router = APIRouter()

NOT_BLANK: JsonDict = {"pattern": r"\S"}  # JSON Schema: at least one character that is not white space


class TaskCreate(BaseModel):
    """The body of POST /tasks."""

    model_config = ConfigDict(extra="forbid")
    instruction: str = Field(
        max_length=2000,
        json_schema_extra=NOT_BLANK,  # the document says what _not_blank checks (pattern would check first, tersely)
        description="what the robot should do, e.g. 'pick up the red block'",
    )
    robot: str | None = Field(
        default=None,
        description="robot id; default: the robot allocated to it (an idle one that can do it, else the "
        "one that would finish it soonest)",
    )
    scene: SceneSpec | None = Field(default=None, description="simulator scene to load first, with its seed")
    inject: list[InjectSpec] = Field(
        default_factory=list,
        max_length=16,
        description='anomalies to inject in the simulator, e.g. [{"type": "gripper_slip", "on": "lifted"}]',
    )
    brain: BrainOptions = Field(
        default_factory=BrainOptions,
        description="how the brain runs the task: FrankenBot as built (the default) or a baseline the benchmarks "
        'compare it with, e.g. {"handling": "open_loop"}',
    )

    @field_validator("scene", mode="before")
    @classmethod
    def _whole_seed(cls, v: Any) -> Any:
        """A seed written 2.0 is the integer 2, as JSON Schema's `integer` (and the document) says; 2.5 is not."""
        if isinstance(v, dict) and isinstance(v.get("seed"), float) and v["seed"].is_integer():
            return {**v, "seed": int(v["seed"])}
        return v

    @field_validator("instruction")
    @classmethod
    def _not_blank(cls, v: str) -> str:
        if not v.strip():
            raise ValueError("is empty: say what the robot should do, e.g. 'pick up the red block'")
        return v.strip()


def body_schemas() -> dict[str, Any]:
    """TaskCreate and the models it refers to, as OpenAPI components (the body is read by hand, so FastAPI does
    not add them itself), with the rules the validators check written into the schemas: an injection names exactly
    one of `on` and `at_s` (and never `after`; `count`, `region` and `delay_s` only with `on`); a task with
    injections has a scene."""
    schema = TaskCreate.model_json_schema(ref_template="#/components/schemas/{model}")
    defs = schema.pop("$defs", {})
    schema["anyOf"] = [
        {"properties": {"inject": {"maxItems": 0}}},
        {"required": ["scene"], "properties": {"scene": {"type": "object"}}},
    ]
    none = {"type": "null"}
    defs["InjectSpec"]["anyOf"] = [
        {
            "required": ["at_s"],
            "properties": {
                "at_s": {"type": "number"},
                "on": none,
                "count": none,
                "region": none,
                "delay_s": none,
                "after": none,
            },
        },
        {
            "required": ["on", "region"],
            "properties": {"on": {"const": "region"}, "region": {"type": "object"}, "at_s": none, "after": none},
        },
        {
            "required": ["on"],
            "properties": {
                "on": {"type": "string", "not": {"const": "region"}},
                "region": none,
                "at_s": none,
                "after": none,
            },
        },
    ]
    return {**defs, "TaskCreate": schema}


class TaskAccepted(BaseModel):
    id: str
    status: str


def problem(status: int, error: str, **extra: Any) -> JSONResponse:
    return JSONResponse(status_code=status, content={"error": error, **extra})


def describe_validation(exc: ValidationError) -> tuple[str, list[dict[str, str]]]:
    details = []
    for err in exc.errors():
        where = ".".join(str(p) for p in err["loc"]) or "body"
        msg = err["msg"].removeprefix("Value error, ")
        if err["type"] == "missing":
            msg = "is required" + (": say what the robot should do" if where == "instruction" else "")
        elif err["type"] == "extra_forbidden":
            msg = "is not a field of a task (fields: instruction, robot, scene, inject)"
        details.append({"field": where, "problem": msg})
    return "; ".join(f"{d['field']} {d['problem']}" for d in details), details


async def read_body(request: Request) -> bytes | JSONResponse:
    declared = request.headers.get("content-length")
    if declared is not None and declared.isdigit() and int(declared) > MAX_BODY_BYTES:
        return problem(413, f"the body is {declared} bytes; a task may be at most {MAX_BODY_BYTES} bytes")
    body = bytearray()
    async for part in request.stream():
        body += part
        if len(body) > MAX_BODY_BYTES:
            return problem(413, f"the body is over {MAX_BODY_BYTES} bytes, the most a task may be")
    return bytes(body)


@router.post(
    "/tasks",
    status_code=202,
    response_model=TaskAccepted,
    responses={
        400: {"description": "the body is not JSON"},
        409: {"description": "the simulator refuses the task's scene (a target it does not have, ...)"},
        413: {"description": "the body is over 64 KiB"},
        415: {"description": "the body is not JSON (content type)"},
        422: {"description": "a field is missing or wrong; an unknown robot, scene or anomaly type"},
        503: {"description": "the simulator did not answer the setup"},
    },
    openapi_extra={
        "requestBody": {
            "required": True,
            "content": {"application/json": {"schema": {"$ref": "#/components/schemas/TaskCreate"}}},
        }
    },
)
async def create_task(request: Request, state: State) -> Any:
    body = await read_body(request)
    if isinstance(body, JSONResponse):
        return body
    ctype = request.headers.get("content-type", "application/json").split(";")[0].strip().lower()
    if ctype not in ("application/json", ""):
        return problem(415, f"send the task as JSON (content-type application/json), not {ctype}")
    try:
        data = json.loads(body)
    except (ValueError, UnicodeDecodeError) as exc:
        return problem(400, f"the body is not JSON: {exc}")
    except RecursionError:
        return problem(400, "the body is JSON nested too deeply to be a task")
    if not isinstance(data, dict):
        return problem(422, 'the body must be a JSON object like {"instruction": "pick up the red block"}')
    try:
        task = TaskCreate.model_validate(data)
    except ValidationError as exc:
        summary, details = describe_validation(exc)
        return problem(422, summary, details=details)
    if task.inject and task.scene is None:
        return problem(422, "inject needs a scene: anomalies are scheduled when the scene is loaded")
    if task.robot is not None:
        robot = task.robot
        if await state.robot(robot) is None:
            connected = ", ".join(sorted(state.robots)) or "none"
            return problem(422, f"robot {robot!r} is not connected (connected robots: {connected})")
        allocation = {"robot": robot, "by": "request", "reason": "the task names it", "at": time.time()}
    else:
        await state.any_robot()  # right after start-up, the robots' first announcements
        if task.scene is not None:
            await state.any_sim()  # and their simulators' (the scenes and anomalies they offer)
        chosen, allocation = state.fleet.allocate(task.instruction, task.scene, task.inject)
        if chosen is None:
            return problem(422, str(allocation["reason"]))
        robot = chosen
    task_id = uuid.uuid4().hex[:12]
    if task.scene is not None:
        refused = await set_up(state, robot, task_id, task)
        if refused is not None:
            return refused
    record = TaskRecord(
        id=task_id,
        status="queued",
        instruction=task.instruction,
        robot=robot,
        scene=task.scene,
        inject=task.inject,
        brain=task.brain,
        allocation=allocation,
    )
    state.book.add(record)
    await state.bus.publish(
        keys.task_event(task_id), TaskEvent(task_id=task_id, kind="status", status="queued", message="accepted")
    )
    # To the robot's executor now if it is idle, else when its turn comes (fleet.py). The brain gets the instruction
    # alone: the scene and the anomalies went to the simulator (set_up).
    await state.fleet.dispatch(robot)
    await state.fleet.prompt_idle()  # another robot idle meanwhile (two tasks posted at once) takes one over
    return JSONResponse(status_code=202, content={"id": task_id, "status": "queued"})


async def set_up(state: GatewayState, robot: str, task_id: str, task: TaskCreate) -> JSONResponse | None:
    """Give the simulator the task's scene and anomalies (loaded when the task begins); a problem, or None."""
    assert task.scene is not None
    sim = await state.sim(robot)
    if sim is None:
        return problem(422, f"robot {robot!r} is not simulated: scene and inject apply to a simulator only")
    if task.scene.name not in sim.scenes:
        return problem(422, f"unknown scene {task.scene.name!r} (scenes: {', '.join(sim.scenes)})")
    for spec in task.inject:
        if spec.type not in sim.anomalies:
            known = ", ".join(sim.anomalies) or "none"
            return problem(422, f"robot {robot!r} cannot inject {spec.type!r} (it can inject: {known})")
    setup = SetupRequest(task_id=task_id, scene=task.scene, inject=task.inject, instruction=task.instruction)
    try:
        await state.bus.query(keys.sim_setup(robot), setup, SetupReply, state.settings.query_timeout_s)
    except RemoteError as exc:  # the request is well formed; the simulator's scene cannot take it
        return problem(409, f"the simulator refuses the task: {exc.message}")
    except BusTimeout:
        return problem(
            503, f"robot-sim of {robot!r} did not answer the setup within {state.settings.query_timeout_s:g} s"
        )
    except BusError as exc:
        return problem(503, f"the simulator could not be reached: {exc}")
    return None


@router.delete(
    "/tasks/{task_id}",
    response_model=TaskRecord,
    responses={404: {"description": "no task has that id"}, 409: {"description": "the task has already ended"}},
)
async def cancel_task(task_id: str, state: State) -> Any:
    """Cancel a queued task (it never runs) or a running one: the executor cancels the skill it runs, so the arm
    stops, and the task ends `cancelled`. The record stays; a task that has ended is a 409."""
    book = state.book
    rec, track = book.get(task_id), book.track(task_id)
    if rec is None or track is None:
        return problem(404, f"no task {task_id!r} (GET /tasks lists them)")
    if rec.final:
        return problem(
            409, f"task {task_id} has already ended ({rec.status}): only a queued or running task can be cancelled"
        )
    reason = "cancelled by an operator (DELETE /tasks/{id})"
    await state.bus.publish(keys.task_cancel(task_id), TaskCancel(task_id=task_id, reason=reason))
    if track.picked_up_at is None:
        await book.finish(task_id, "cancelled", reason)  # the executor drops it when it comes to it
    else:
        await confirmed(book, rec, state.settings.query_timeout_s)
        await book.finish(
            task_id, "cancelled", f"{reason}; the executor did not confirm within {state.settings.query_timeout_s:g} s"
        )
    if rec.status != "cancelled":
        return problem(409, f"task {task_id} ended ({rec.status}) before it could be cancelled")
    return rec


async def confirmed(book: TaskBook, rec: TaskRecord, timeout_s: float) -> None:
    """Until the record is final (the executor's result came), or `timeout_s` has passed."""
    deadline = asyncio.get_running_loop().time() + timeout_s
    while not rec.final:
        remaining = deadline - asyncio.get_running_loop().time()
        if remaining <= 0:
            return
        await book.wait_change(remaining)


def task_line(rec: TaskRecord) -> dict[str, Any]:
    """A task in one line, as GET /tasks and GET /events list it."""
    return {"id": rec.id, "status": rec.status, "instruction": rec.instruction}


@router.get("/tasks")
async def list_tasks(state: State) -> list[dict[str, Any]]:
    return [task_line(r) for r in state.book.all()]


@router.get("/tasks/{task_id}", response_model=TaskRecord, responses={404: {}})
async def get_task(task_id: str, state: State) -> Any:
    rec = state.book.get(task_id)
    if rec is None:
        return problem(404, f"no task {task_id!r} (POST /tasks creates one)")
    return rec


def sse(event: str, data: Any, event_id: int) -> str:
    """One Server-Sent Event; the JSON data is on one line, so one data: field carries it."""
    return f"event: {event}\nid: {event_id}\ndata: {json.dumps(data, separators=(',', ':'))}\n\n"


@router.get(
    "/tasks/{task_id}/events",
    response_class=StreamingResponse,
    responses={200: {"content": {"text/event-stream": {}}}, 404: {"description": "no task has that id"}},
)
async def task_events(
    task_id: str,
    state: State,
    last_event_id: Annotated[
        int,
        Header(
            alias="Last-Event-ID",
            ge=0,
            le=MAX_EVENTS_PER_TASK + 1,
            description="the id of the last event received: the stream resumes after it (0: from the first)",
        ),
    ] = 0,
) -> Any:
    """The task's events as they happen (those so far first, numbered from 1), then its result; the stream then
    ends. A stream lasts at most FB_SSE_MAX_S: a client (EventSource) reconnects with Last-Event-ID and resumes
    after it."""
    rec = state.book.get(task_id)
    if rec is None:
        return problem(404, f"no task {task_id!r} (POST /tasks creates one)")
    until = asyncio.get_running_loop().time() + state.settings.sse_max_s

    async def stream() -> AsyncIterator[str]:
        sent = min(last_event_id, len(rec.events))  # events 1..sent have been received
        while True:
            while sent < len(rec.events):
                ev = rec.events[sent]
                sent += 1
                yield sse(str(ev.get("kind", "event")), ev, sent)
            if rec.status in TERMINAL_STATUSES and rec.result is not None:
                yield sse("result", rec.result, sent + 1)
                return
            left = until - asyncio.get_running_loop().time()
            if left <= 0:
                return
            before = len(rec.events)
            await state.book.wait_change(timeout=min(KEEPALIVE_S, left))
            if len(rec.events) == before and rec.result is None:
                yield ": keepalive\n\n"  # proxies close idle streams

    return StreamingResponse(stream(), media_type="text/event-stream", headers={"Cache-Control": "no-cache"})
