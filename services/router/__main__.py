"""Run a Zenoh router in this process (there is no zenohd on PyPI; Python can be the router).

It takes only sessions that log in as a user of the credentials file (FB_ZENOH_CREDENTIALS, or FB_DATA_DIR's
zenoh-credentials, which it writes at its first start), and holds the brain's user off fb/sim/**
(shared.bus.access). With FB_ZENOH_UPLINK it joins the hub router there (a robot host's joins the brain host's);
without, it is the hub.
"""

from __future__ import annotations

import logging
import signal
import sys
import threading

import zenoh

from shared.bus.access import credentials_file, router_credentials
from shared.bus.secretfile import readable_by_others
from shared.bus.service import setup_logging
from shared.bus.zenoh_bus import router_config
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
    credentials = credentials_file(settings.zenoh_credentials, settings.data_dir)
    if settings.endpoints("uplink") and not credentials.exists():  # new passwords here could never log in to the hub
        log.error(
            "%s is not there: a router that joins the hub (FB_ZENOH_UPLINK) needs a copy of the hub's credentials "
            "file (FB_ZENOH_CREDENTIALS names it)",
            credentials,
        )
        sys.exit(2)
    try:
        users = router_credentials(credentials)
    except (FrankenBotError, OSError) as exc:
        log.error("no credentials for the bus's users: %s", exc)
        sys.exit(2)
    if readable_by_others(credentials):
        log.warning("%s holds the bus's passwords and others may read it: chmod 600 it", credentials)
    try:
        uplink = settings.endpoints("uplink")
        session = zenoh.open(router_config(endpoints, credentials, uplink, settings.zenoh_hub_id))
    except zenoh.ZError as exc:
        log.error("cannot listen on %s: %s (is another router running?)", ", ".join(endpoints), exc)
        sys.exit(1)
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    log.info(
        "router listening on %s%s; users %s (passwords in %s); the brain's may not touch fb/sim/**",
        ", ".join(endpoints),
        f", joining the hub at {', '.join(uplink)}" if uplink else " (the hub)",
        ", ".join(sorted(users)),
        credentials,
    )
    stop.wait()
    session.close()
    log.info("router stopped")


if __name__ == "__main__":
    main()
