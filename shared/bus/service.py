"""The shell every service runs in: settings, bus session, liveliness token, heartbeat, its log lines on the bus,
clean shutdown on signals."""

from __future__ import annotations

import asyncio
import logging
import os
import signal
import sys
import time
from collections.abc import Awaitable, Callable
from typing import Protocol

from shared.bus import keys
from shared.bus.access import credentials_file
from shared.bus.base import Bus
from shared.bus.limits import BusLimits
from shared.bus.logs import BusLogHandler
from shared.bus.roles import Role, role_of
from shared.bus.seal import Seal, referee_key
from shared.bus.zenoh_bus import ZenohBus
from shared.errors import ConfigError, FrankenBotError
from shared.messages import Heartbeat
from shared.settings import Settings, load_settings

log = logging.getLogger("fb.service")


class Core(Protocol):
    """What a service hands the shell: started once the bus is up, stopped before it closes. Its class declares
    its `ROLE` (shared.bus.roles), which its bus is opened with."""

    async def start(self) -> None: ...

    async def stop(self) -> None: ...


CoreFactory = Callable[[Bus, Settings], Awaitable[Core] | Core]


def setup_logging(settings: Settings, service: str) -> None:
    logging.basicConfig(
        level=settings.log_level.upper(),
        format=f"%(asctime)s {service} %(levelname)s %(name)s: %(message)s",
        stream=sys.stderr,
    )


async def heartbeat_loop(bus: Bus, period_s: float) -> None:
    """Publish the service's heartbeat: it says the service is alive and how much it has handled."""
    started = time.time()
    key = keys.heartbeat(bus.service, bus.instance)
    while True:
        await bus.publish(
            key,
            Heartbeat(
                service=bus.service,
                instance=bus.instance,
                pid=os.getpid(),
                started_at=started,
                uptime_s=time.time() - started,
                counters=bus.counters(),
                malformed=dict(bus.malformed),
                dropped=bus.dropped(),
                subscribed=list(bus.subscribed),
                queried=list(bus.queried),
                served=list(bus.served),
            ),
        )
        await asyncio.sleep(period_s)


def bus_limits(settings: Settings) -> BusLimits:
    """The bus's bounds, from the FB_BUS_* settings."""
    return BusLimits(
        inbox=settings.bus_inbox,
        inbox_bytes=settings.bus_inbox_bytes,
        outbox=settings.bus_outbox,
        max_payload_bytes=settings.bus_max_payload_bytes,
        problem_log_s=settings.bus_problem_log_s,
    )


async def connect(service: str, role: Role, settings: Settings) -> ZenohBus:
    """The bus a service process runs on, with its role, logged in to the router as that role's user (its password
    from the credentials file the settings name, shared.bus.access); the simulator's seals what it sends under
    fb/sim/** (shared.bus.seal), for the gateway to know it is the simulator's."""
    sealer = Seal(referee_key(settings.referee_key, settings.data_dir)) if role is Role.SIMULATOR else None
    bus = await ZenohBus.connect(
        service,
        settings.endpoints("connect"),
        settings.zenoh_open_timeout_s,
        instance=settings.instance or None,
        limits=bus_limits(settings),
        role=role,
        credentials=credentials_file(settings.zenoh_credentials, settings.data_dir),
    )
    bus.sealer = sealer
    return bus


async def serve_forever(
    service: str, factory: CoreFactory, settings: Settings, stop: asyncio.Event, role: Role | None = None
) -> None:
    """Open the bus with the service's role, start the core, declare liveliness, and run until `stop` is set.

    The role is `role`, or else the factory's (a service class's ROLE); a factory that declares none is refused
    (a ConfigError) before the bus is opened: guessing would either hold the simulator to the brain's rule or
    free a brain from it.
    """
    if role is None:
        try:
            role = role_of(factory)
        except ValueError as exc:
            raise ConfigError(f"{service}: {exc}") from None
    bus = await connect(service, role, settings)
    core: Core | None = None
    beat: asyncio.Task[None] | None = None
    logs = BusLogHandler(bus, settings.log_bus_rate) if settings.log_bus_rate > 0 else None
    if logs is not None:
        logging.getLogger().addHandler(logs)  # the service's log lines go on fb/log/<service> too
    try:
        made = factory(bus, settings)
        core = await made if asyncio.iscoroutine(made) else made  # type: ignore[assignment]
        assert core is not None
        await core.start()
        bus.declare_token(keys.service_token(bus.service, bus.instance))
        beat = asyncio.create_task(heartbeat_loop(bus, settings.heartbeat_s))
        log.info("%s up (a %s, instance %s, router %s)", service, role, bus.instance, settings.zenoh_connect)
        await stop.wait()
    finally:
        log.info("%s stopping", service)  # still on the bus (and in a recording: the recorder stops last)
        if beat is not None:
            beat.cancel()
        if core is not None:
            await core.stop()
        if logs is not None:
            logging.getLogger().removeHandler(logs)
            await logs.stop()
        await bus.close()
        log.info("%s stopped", service)


def run(service: str, factory: CoreFactory, role: Role | None = None) -> None:
    """Entry point of a service process: exits 2 on bad settings, 1 when the bus cannot be reached or the
    service declares no role. `role`: for a factory that is a function, the role of the class it makes."""
    try:
        settings = load_settings()
    except FrankenBotError as exc:
        print(f"{service}: {exc}", file=sys.stderr)
        sys.exit(2)
    setup_logging(settings, service)

    async def main() -> None:
        stop = asyncio.Event()
        loop = asyncio.get_running_loop()
        for sig in (signal.SIGINT, signal.SIGTERM):
            loop.add_signal_handler(sig, stop.set)
        await serve_forever(service, factory, settings, stop, role)

    try:
        asyncio.run(main())
    except FrankenBotError as exc:
        log.error("%s", exc)
        sys.exit(1)
