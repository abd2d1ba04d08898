"""What the gateway reads from the bus: robots' announcements, states and e-stops, and every task's samples."""

from __future__ import annotations

from services.gateway.deps import GatewayState
from services.gateway.lifelines import Lifelines
from shared.bus import Envelope, keys
from shared.messages import (
    AnomalyLabel,
    EStop,
    PlanRequest,
    ProgramMessage,
    RobotInfo,
    RobotState,
    SimInfo,
    TaskEvent,
    TaskResult,
    Verdict,
)


def source(env: Envelope) -> str:
    """Who published the sample ('<service>/<instance>'), from its attachment; '' when it has none."""
    return env.meta.source if env.meta is not None else ""


def subscribe(state: GatewayState, lifelines: Lifelines) -> None:
    """Feed the state and its task book from the bus."""
    bus, book = state.bus, state.book

    def on_robot_info(env: Envelope) -> None:
        state.announce(env.decode(RobotInfo), source(env))

    def on_sim_info(env: Envelope) -> None:
        state.announce(env.decode(SimInfo))

    def on_state(env: Envelope) -> None:
        robot_state = env.decode(RobotState)
        state.states[robot_state.robot] = robot_state

    def on_estop(env: Envelope) -> None:
        state.estops[env.key.split("/")[2]] = env.decode(EStop)  # fb/robot/<robot>/estop

    async def on_label(env: Envelope) -> None:
        await book.on_label(env.decode(AnomalyLabel))

    async def on_verdict(env: Envelope) -> None:
        await book.on_verdict(env.decode(Verdict))

    async def on_event(env: Envelope) -> None:
        await book.on_event(env.decode(TaskEvent), source(env))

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
    # The simulator's keys: for the task record (a referee's verdict, injections paired with detections).
    bus.subscribe(keys.sim_info(keys.ANY), on_sim_info)
    bus.subscribe(keys.sim_anomaly(keys.ANY), on_label)
    bus.subscribe(keys.sim_verdict(keys.ANY), on_verdict)
    bus.subscribe(keys.task_event(keys.ANY_TASK), on_event)
    bus.subscribe(keys.task_plan_request(keys.ANY_TASK), on_plan_request)
    bus.subscribe(keys.task_program(keys.ANY_TASK), on_program)
    bus.subscribe(keys.task_result(keys.ANY_TASK), on_result)
