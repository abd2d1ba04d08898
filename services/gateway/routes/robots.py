"""GET /robots: each robot as it announces itself (state, skills, scenes, anomaly types); POST /robots/{id}/estop
and /release: the emergency stop, on fb/robot/<id>/estop; GET /robots/{id}/camera.jpg: its latest camera frame, and
GET /robots/{id}/camera: its frames as Server-Sent Events."""

from __future__ import annotations

import asyncio
from collections.abc import AsyncIterator
from typing import Annotated, Any

from fastapi import APIRouter, Body
from fastapi.responses import Response, StreamingResponse
from pydantic import BaseModel, ConfigDict, Field

from services.executor.skills import skill_specs
from services.gateway.deps import GatewayState, State
from services.gateway.fleet import RobotStatus
from services.gateway.routes.tasks import KEEPALIVE_S, problem, sse
from shared.bus import keys
from shared.errors import BusError
from shared.messages import EStop, RobotState, SkillSpec, Workspace

router = APIRouter(prefix="/robots", tags=["robots"])


class Simulator(BaseModel):
    """What a simulated robot's simulator offers."""

    scenes: list[str] = Field(description="the scenes POST /tasks may name")
    anomalies: list[str] = Field(description="the anomaly types POST /tasks may inject")
    scene: str | None = Field(default=None, description="the scene loaded now")
    seed: int | None = None
    task_id: str | None = Field(default=None, description="the task the loaded scene was set up for")


class EStopState(BaseModel):
    engaged: bool = Field(description="whether the last e-stop command on the bus engaged it")
    reason: str = ""


class Robot(BaseModel):
    """One robot, from what it and its simulator announce."""

    id: str
    connected: bool = Field(description="whether the service that announces it is alive now")
    scene: str | None = Field(default=None, description="the simulator's current setup (none: a real robot)")
    skills: list[SkillSpec] = Field(
        default_factory=list, description="the skills the brain runs on it (composed of its primitives)"
    )
    primitives: list[str] = Field(default_factory=list, description="what its controller offers (docs/brainstem.md)")
    workspace: Workspace | None = None
    state: RobotState | None = Field(default=None, description="its latest state: joints, tool, gripper, skill")
    estop: EStopState
    status: RobotStatus = Field(
        description="idle: it takes a task at once; busy: it runs one; estopped: its emergency stop is engaged; lost: "
        "its announcer is gone (tasks allocated to it go to others)"
    )
    task: str | None = Field(default=None, description="the task it runs now")
    queue: list[str] = Field(default_factory=list, description="the tasks waiting for it, oldest first")
    simulator: Simulator | None = Field(default=None, description="none: a real robot")


class EStopBody(BaseModel):
    """The optional body of POST /robots/{id}/estop and /release."""

    model_config = ConfigDict(extra="forbid")
    reason: str = Field(default="", max_length=500, description="why, for the log and the recording")


OptionalReason = Annotated[EStopBody | None, Body()]


def view(state: GatewayState, robot: str) -> Robot:
    info, sim, estop = state.robots[robot], state.sims.get(robot), state.estops.get(robot)
    status, running, queue = state.fleet.glance(robot)
    return Robot(
        id=robot,
        connected=state.robot_connected(robot),
        status=status,
        queue=queue,
        scene=sim.scene if sim else None,
        skills=skill_specs(),
        primitives=info.primitives,
        workspace=info.workspace,
        state=state.states.get(robot),
        estop=EStopState(engaged=estop.engaged, reason=estop.reason) if estop else EStopState(engaged=False),
        task=running,
        simulator=Simulator(
            scenes=sim.scenes, anomalies=sim.anomalies, scene=sim.scene, seed=sim.seed, task_id=sim.task_id
        )
        if sim
        else None,
    )


def unknown_robot(state: GatewayState, robot: str) -> Any:
    known = ", ".join(sorted(state.robots)) or "none"
    return problem(404, f"no robot {robot!r} (robots: {known})")


@router.get("", response_model=list[Robot])
async def list_robots(state: State) -> Any:
    """Every robot that has announced itself, in id order."""
    return [view(state, robot) for robot in sorted(state.robots)]


ESTOP_ERRORS: dict[int | str, dict[str, Any]] = {
    404: {"description": "no robot has that id"},
    503: {"description": "the command could not be published"},
}


async def command(state: GatewayState, robot: str, engaged: bool, body: EStopBody | None) -> Any:
    if robot not in state.robots:
        return unknown_robot(state, robot)
    reason = body.reason if body is not None else ""
    stop = EStop(engaged=engaged, reason=reason or ("engaged" if engaged else "released") + " over HTTP")
    try:
        await state.bus.publish(keys.robot_estop(robot), stop)
    except BusError as exc:
        return problem(503, f"the e-stop command could not be published: {exc}")
    state.estops[robot] = stop  # as the bus will tell us too; at once, so the answer shows it
    if not engaged:  # released: it takes what waits for it, or what it can take over
        await state.fleet.dispatch(robot)
    return view(state, robot)


@router.post("/{robot_id}/estop", response_model=Robot, responses=ESTOP_ERRORS)
async def engage_estop(robot_id: str, state: State, body: OptionalReason = None) -> Any:
    """Engage the robot's emergency stop: every motion halts at once, and every skill is refused until released."""
    return await command(state, robot_id, True, body)


@router.post("/{robot_id}/release", response_model=Robot, responses=ESTOP_ERRORS)
async def release_estop(robot_id: str, state: State, body: OptionalReason = None) -> Any:
    """Release the robot's emergency stop."""
    return await command(state, robot_id, False, body)


@router.get(
    "/{robot_id}/camera.jpg",
    response_class=Response,
    responses={
        200: {"content": {"image/jpeg": {}}, "description": "the latest frame of the robot's camera"},
        404: {"description": "no robot has that id, or its camera has sent no frame yet"},
    },
)
async def camera_frame(robot_id: str, state: State) -> Any:
    """The latest frame of the robot's camera (fb/robot/<id>/camera/rgb), as it came: a JPEG."""
    frame = state.cameras.latest(robot_id)
    if frame is None:
        if robot_id not in state.robots:
            return unknown_robot(state, robot_id)
        return problem(404, f"the camera of {robot_id!r} has sent no frame yet")
    return Response(content=frame.jpeg, media_type="image/jpeg", headers={"Cache-Control": "no-store"})


@router.get(
    "/{robot_id}/camera",
    response_class=StreamingResponse,
    responses={200: {"content": {"text/event-stream": {}}}, 404: {"description": "no robot has that id"}},
)
async def camera_frames(robot_id: str, state: State) -> Any:
    """The robot's camera frames as they come, as Server-Sent Events: `frame` events with `jpeg` (base64), `time`
    (the camera's stamp) and `seq`, at most FB_CAMERA_SSE_HZ a second (the newest frame at each turn; a frame the
    same as the last one sent is left out). A stream lasts at most FB_SSE_MAX_S; EventSource reconnects."""
    if robot_id not in state.robots and state.cameras.latest(robot_id) is None:
        return unknown_robot(state, robot_id)
    period = 1.0 / state.settings.camera_sse_hz
    loop = asyncio.get_running_loop()
    until = loop.time() + state.settings.sse_max_s

    async def stream() -> AsyncIterator[str]:
        seen, last, sent = 0, "", 0
        while (left := until - loop.time()) > 0:
            frame = await state.cameras.newer(robot_id, seen, min(KEEPALIVE_S, left))
            if frame is None:
                yield ": keepalive\n\n"
                continue
            seen = frame.seq
            if frame.data == last:
                continue
            last, sent = frame.data, sent + 1
            yield sse("frame", {"robot": robot_id, "seq": frame.seq, "time": frame.time, "jpeg": frame.data}, sent)
            await asyncio.sleep(min(period, max(0.0, until - loop.time())))  # the rate a viewer gets

    return StreamingResponse(stream(), media_type="text/event-stream", headers={"Cache-Control": "no-cache"})
