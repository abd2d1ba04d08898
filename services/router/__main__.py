"""Run a Zenoh router in this process (there is no zenohd on PyPI; Python can be the router)."""

from __future__ import annotations

import logging
import signal
import sys
import threading

import zenoh

from shared.bus.service import setup_logging
from shared.bus.zenoh_bus import zenoh_config
from shared.errors import FrankenBotError
from shared.settings import load_settings

log = logging.getLogger("fb.router")


def main() -> None:
    try:
        settings = load_settings()
    except FrankenBotError as exc:
        print(f"router: {exc}", file=sys.stderr)
        sys.exit(2)
    setup_logging(settings, "router")
    endpoints = settings.endpoints("listen")
    try:
        session = zenoh.open(zenoh_config("router", endpoints))
    except zenoh.ZError as exc:
        log.error("cannot listen on %s: %s (is another router running?)", ", ".join(endpoints), exc)
        sys.exit(1)
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    log.info("router listening on %s", ", ".join(endpoints))
    stop.wait()
    session.close()
    log.info("router stopped")


if __name__ == "__main__":
    main()
