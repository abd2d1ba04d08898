"""What the gateway reads from the bus: robots' announcements, states, e-stops and camera frames, and every task's
samples (its VLM calls included)."""

from __future__ import annotations

from services.gateway.deps import GatewayState
from services.gateway.lifelines import Lifelines
from shared.bus import Envelope, keys
from shared.messages import (
    AnomalyLabel,
    CompressedImage,
    EStop,
    PlanRequest,
    ProgramMessage,
    RobotInfo,
    RobotState,
    SimInfo,
    TaskEvent,
    TaskResult,
    Verdict,
    VLMRequest,
    VLMResponse,
)


def source(env: Envelope) -> str:
    """Who published the sample ('<service>/<instance>'), from its attachment; '' when it has none."""
    return env.meta.source if env.meta is not None else ""


def subscribe(state: GatewayState, lifelines: Lifelines) -> None:
    """Feed the state and its task book from the bus."""
    bus, book = state.bus, state.book

    async def on_robot_info(env: Envelope) -> None:
        info = env.decode(RobotInfo)
        first = info.robot not in state.robots
        state.announce(info, source(env))
        if first:  # it joined: what waits for it, or what it can take over
            await state.fleet.robot_back(info.robot)
        elif info.robot in state.fleet.lost:
            await state.fleet.revive()

    def on_sim_info(env: Envelope) -> None:
        state.announce(env.decode(SimInfo))

    def on_state(env: Envelope) -> None:
        robot_state = env.decode(RobotState)
        state.states[robot_state.robot] = robot_state

    async def on_estop(env: Envelope) -> None:
        robot, stop = env.key.split("/")[2], env.decode(EStop)  # fb/robot/<robot>/estop
        released = not stop.engaged and (was := state.estops.get(robot)) is not None and was.engaged
        state.estops[robot] = stop
        if released:  # (over the bus, from anyone): it takes what waits for it, or what it can take over
            await state.fleet.dispatch(robot)

    # A verdict or a label is taken from the simulator alone: sealed with its key (shared.bus.seal).
    async def on_label(env: Envelope) -> None:
        state.check_sealed(env)
        await book.on_label(env.decode(AnomalyLabel))

    async def on_verdict(env: Envelope) -> None:
        state.check_sealed(env)
        await book.on_verdict(env.decode(Verdict))

    def on_camera(env: Envelope) -> None:
        state.cameras.put(env.key.split("/")[2], env.decode(CompressedImage))  # fb/robot/<robot>/camera/rgb

    async def on_event(env: Envelope) -> None:
        ev = env.decode(TaskEvent)
        rec = book.get(ev.task_id)
        robot_state = state.states.get(rec.robot) if rec is not None else None
        await book.on_event(ev, source(env), robot_state.sim_time if robot_state is not None else None)

    async def on_vlm_request(env: Envelope) -> None:
        await book.on_vlm_request(env.decode(VLMRequest))

    async def on_vlm_response(env: Envelope) -> None:
        await book.on_vlm_response(env.decode(VLMResponse))

    async def on_plan_request(env: Envelope) -> None:
        req = env.decode(PlanRequest)
        await book.on_plan_request(req)
        await lifelines.on_plan_request(req)

    async def on_program(env: Envelope) -> None:
        await book.on_program(env.decode(ProgramMessage))

    async def on_result(env: Envelope) -> None:
        await book.on_result(env.decode(TaskResult))

    bus.subscribe(keys.robot_info(keys.ANY), on_robot_info)
    bus.subscribe(keys.robot_state(keys.ANY), on_state)
    bus.subscribe(keys.robot_estop(keys.ANY), on_estop)
    bus.subscribe(keys.camera_rgb(keys.ANY), on_camera)
    # The simulator's keys: for the task record (a referee's verdict, injections paired with detections).
    bus.subscribe(keys.sim_info(keys.ANY), on_sim_info)
    bus.subscribe(keys.sim_anomaly(keys.ANY), on_label)
    bus.subscribe(keys.sim_verdict(keys.ANY), on_verdict)
    bus.subscribe(keys.task_event(keys.ANY_TASK), on_event)
    bus.subscribe(keys.task_plan_request(keys.ANY_TASK), on_plan_request)
    bus.subscribe(keys.task_program(keys.ANY_TASK), on_program)
    bus.subscribe(keys.task_result(keys.ANY_TASK), on_result)
    bus.subscribe(keys.vlm_request(keys.ANY_TASK), on_vlm_request)
    bus.subscribe(keys.vlm_response(keys.ANY_TASK), on_vlm_response)
