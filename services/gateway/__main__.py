"""Gateway service: the FastAPI app served by uvicorn inside the service shell, fed by bus events."""

from __future__ import annotations

import asyncio
import contextlib
import ipaddress
import logging
from collections.abc import Iterator

import uvicorn

from services.gateway.app import create_app
from services.gateway.book import TaskBook
from services.gateway.deps import GatewayState
from services.gateway.feed import subscribe
from services.gateway.lifelines import Lifelines
from services.gateway.presence import Presence
from services.gateway.routes.health import SERVICES
from services.gateway.store import TaskStore
from shared.bus import Bus, Role
from shared.bus.service import run
from shared.errors import ConfigError
from shared.settings import Settings

log = logging.getLogger("fb.gateway")


class _Server(uvicorn.Server):
    @contextlib.contextmanager
    def capture_signals(self) -> Iterator[None]:  # the service shell owns SIGINT/SIGTERM
        yield


def loopback(host: str) -> bool:
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


class GatewayService:
    ROLE = Role.OBSERVER  # the referee's side: it keeps each task's verdict and injections with its record

    def __init__(self, bus: Bus, settings: Settings) -> None:
        if settings.api_key is None and not loopback(settings.http_host):
            raise ConfigError(
                f"FB_HTTP_HOST={settings.http_host} would open the gateway beyond this machine with no key: "
                "set FB_API_KEY (every request that changes something then needs it), or listen on 127.0.0.1"
            )
        book = TaskBook(
            TaskStore(settings.data_dir / "gateway.sqlite3"),
            result_wait_s=settings.task_timeout_s + settings.task_result_grace_s,
            result_wait_is="FB_TASK_TIMEOUT_S + FB_TASK_RESULT_GRACE_S",
        )
        self.state = GatewayState(bus=bus, settings=settings, book=book)
        self.lifelines = Lifelines(self.state)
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
        restored = self.state.book.restore()
        self.presence.watch(self.state.bus)
        subscribe(self.state, self.lifelines)
        await self.lifelines.start()
        self._serving = asyncio.create_task(self.server.serve())
        while not self.server.started:
            if self._serving.done():
                self._serving.result()  # raises why uvicorn could not start
                raise SystemExit(f"gateway could not listen on {self.server.config.host}:{self.server.config.port}")
            await asyncio.sleep(0.05)
        log.info("HTTP on http://%s:%d (%d tasks restored)", self.server.config.host, self.server.config.port, restored)

    async def stop(self) -> None:
        self.server.should_exit = True
        if self._serving is not None:
            await self._serving
        await self.lifelines.stop()
        self.state.book.close()


if __name__ == "__main__":
    run("gateway", GatewayService)
