"""Gateway service: the FastAPI app served by uvicorn inside the service shell, fed by bus events."""

from __future__ import annotations

import asyncio
import contextlib
import logging
from collections.abc import Iterator

import uvicorn

from services.gateway.app import create_app
from services.gateway.deps import GatewayState
from services.gateway.presence import Presence
from services.gateway.routes.health import SERVICES
from shared.bus import Bus, Envelope, keys
from shared.bus.service import run
from shared.messages import AnomalyLabel, ProgramMessage, RobotInfo, SimInfo, TaskEvent, TaskResult, Verdict
from shared.settings import Settings

log = logging.getLogger("fb.gateway")


class _Server(uvicorn.Server):
    @contextlib.contextmanager
    def capture_signals(self) -> Iterator[None]:  # the service shell owns SIGINT/SIGTERM
        yield


class GatewayService:
    def __init__(self, bus: Bus, settings: Settings) -> None:
        self.state = GatewayState(bus=bus, settings=settings)
        app = create_app(self.state)
        # /health's memory of each service (restarts, who was up): from the start, not from the first /health.
        self.presence = app.state.presence = Presence(SERVICES, settings.health_restarting_s)
        config = uvicorn.Config(
            app,
            host=settings.http_host,
            port=settings.http_port,
            log_level="warning",
            lifespan="off",
        )
        self.server = _Server(config)
        self._serving: asyncio.Task[None] | None = None

    async def start(self) -> None:
        bus = self.state.bus
        self.presence.watch(bus)
        bus.subscribe(keys.robot_info(keys.ANY), self.on_robot_info)
        # The simulator's keys: for the task record (a referee's verdict, injections paired with detections).
        bus.subscribe(keys.sim_info(keys.ANY), self.on_sim_info)
        bus.subscribe(keys.sim_anomaly(keys.ANY), self.on_label)
        bus.subscribe(keys.sim_verdict(keys.ANY), self.on_verdict)
        bus.subscribe(keys.task_event(keys.ANY_TASK), self.on_event)
        bus.subscribe(keys.task_program(keys.ANY_TASK), self.on_program)
        bus.subscribe(keys.task_result(keys.ANY_TASK), self.on_result)
        self._serving = asyncio.create_task(self.server.serve())
        while not self.server.started:
            if self._serving.done():
                self._serving.result()  # raises why uvicorn could not start
                raise SystemExit(f"gateway could not listen on {self.server.config.host}:{self.server.config.port}")
            await asyncio.sleep(0.05)
        log.info("HTTP on http://%s:%d", self.server.config.host, self.server.config.port)

    def on_robot_info(self, env: Envelope) -> None:
        self.state.announce(env.decode(RobotInfo))

    def on_sim_info(self, env: Envelope) -> None:
        self.state.announce(env.decode(SimInfo))

    async def on_label(self, env: Envelope) -> None:
        await self.state.book.on_label(env.decode(AnomalyLabel))

    async def on_verdict(self, env: Envelope) -> None:
        await self.state.book.on_verdict(env.decode(Verdict))

    async def on_event(self, env: Envelope) -> None:
        await self.state.book.on_event(env.decode(TaskEvent))

    async def on_program(self, env: Envelope) -> None:
        await self.state.book.on_program(env.decode(ProgramMessage))

    async def on_result(self, env: Envelope) -> None:
        await self.state.book.on_result(env.decode(TaskResult))

    async def stop(self) -> None:
        self.server.should_exit = True
        if self._serving is not None:
            await self._serving


if __name__ == "__main__":
    run("gateway", GatewayService)
