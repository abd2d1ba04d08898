"""Raw Zenoh sessions for tests, logged in to the router as a role's user (shared.bus.access), as a bus is."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import zenoh

from shared.bus import Role
from shared.bus.access import Login, login_of
from shared.bus.zenoh_bus import default_credentials, zenoh_config


def raw_session(
    endpoint: str, role: Role = Role.BRAIN, credentials: Path | None = None, password: str | None = None
) -> Any:
    """A client session on the router at `endpoint`, logged in as `role`'s user: its password from `credentials`
    (None: the file the settings name, FB_ZENOH_CREDENTIALS in a test run), or `password` (a wrong one, say).
    zenoh.ZError when the router refuses it."""
    login = login_of(role, credentials or default_credentials()) if password is None else Login(str(role), password)
    return zenoh.open(zenoh_config("client", [endpoint], login=login))
