"""GET /events: the latest tasks' lines and every robot's state, live, as Server-Sent Events (what the dashboard's
task list and e-stop show)."""

from __future__ import annotations

import asyncio
from collections.abc import AsyncIterator
from typing import Any

from fastapi import APIRouter
from fastapi.responses import StreamingResponse

from services.gateway.deps import GatewayState, State
from services.gateway.routes.tasks import KEEPALIVE_S, sse, task_line

router = APIRouter()

LIVE_TASKS = 100  # the tasks submitted last: the ones the stream follows
ROBOT_CHECK_S = 1.0  # robots' states and e-stops are looked at again at least this often


def robot_line(state: GatewayState, robot: str) -> dict[str, Any]:
    """What a viewer of the robot wants at a glance: connected, its status, its e-stop, the task and the skill it runs,
    how many tasks wait for it."""
    estop, robot_state = state.estops.get(robot), state.states.get(robot)
    status, task, queue = state.fleet.glance(robot)
    return {
        "id": robot,
        "connected": state.robot_connected(robot),
        "estop": {"engaged": estop.engaged, "reason": estop.reason} if estop else {"engaged": False, "reason": ""},
        "status": status,
        "task": task,
        "queued": len(queue),
        "skill": robot_state.skill if robot_state is not None else None,
    }


@router.get(
    "/events",
    response_class=StreamingResponse,
    responses={200: {"content": {"text/event-stream": {}}}},
)
async def live(state: State) -> Any:
    """Server-Sent Events: a `task` event with each of the 100 latest tasks' line (id, status, instruction), then
    one each time a task is added or its status changes; a `robot` event with each robot's line (connected, status,
    e-stop, task, skill, how many are queued), then one each time it changes. A stream lasts at most FB_SSE_MAX_S;
    EventSource reconnects and gets every line again."""
    loop = asyncio.get_running_loop()
    until = loop.time() + state.settings.sse_max_s

    async def stream() -> AsyncIterator[str]:
        tasks: dict[str, str] = {}  # id -> the status sent
        robots: dict[str, dict[str, Any]] = {}
        sent = 0
        idle_since = loop.time()
        while True:
            for rec in state.book.latest(LIVE_TASKS):
                if tasks.get(rec.id) != rec.status:
                    tasks[rec.id], sent, idle_since = rec.status, sent + 1, loop.time()
                    yield sse("task", task_line(rec), sent)
            for robot in sorted(state.robots):
                line = robot_line(state, robot)
                if robots.get(robot) != line:
                    robots[robot], sent, idle_since = line, sent + 1, loop.time()
                    yield sse("robot", line, sent)
            left = until - loop.time()
            if left <= 0:
                return
            if loop.time() - idle_since >= KEEPALIVE_S:
                idle_since = loop.time()
                yield ": keepalive\n\n"  # proxies close idle streams
            await state.book.wait_change(timeout=min(ROBOT_CHECK_S, left))

    return StreamingResponse(stream(), media_type="text/event-stream", headers={"Cache-Control": "no-cache"})
