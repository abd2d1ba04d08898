"""The simulator's seal: how the gateway knows that a verdict or an injection label came from the simulator.

Zenoh says nothing a receiver can trust about who published a sample. Checked against eclipse-zenoh 1.10: a
sample's `source_info` is None unless the publisher sets one, and then it is whatever the publisher set (a
session may copy the one on a sample it received: the zid of robot-sim's session, say); a reply's `replier_id`
is the replier's word too; a liveliness token can be declared on any key by anyone. Our attachment's source
("robot-sim/<instance>") is text anyone can write. So the simulator seals what it publishes and answers under
fb/sim/**: an HMAC-SHA256 of the key, the schema and the payload, in the attachment (`Meta.seal`), with a key
that never travels on the bus. A session without the key (a raw Zenoh session, a tool, a brain's bus, which
may not publish there anyway) cannot make a seal that checks.

The key is FB_REFEREE_KEY where set (robot-sim and the gateway on different machines set the same one);
otherwise the file `referee.key` in FB_DATA_DIR, which the first of robot-sim and the gateway to start writes
(mode 0600) and the other reads: on one machine under `make up` or services.cluster they share that folder, and
a new data folder (each cluster a test starts) has a new key.
"""

from __future__ import annotations

import hashlib
import hmac
import secrets
from pathlib import Path
from typing import TYPE_CHECKING

from shared.bus.secretfile import write_once

if TYPE_CHECKING:
    from shared.bus.base import Envelope

KEY_FILE = "referee.key"


class Seal:
    """Seals (HMAC-SHA256) samples with a key, and checks the seal on a received one."""

    def __init__(self, key: bytes) -> None:
        if not key:
            raise ValueError("a seal needs a key")
        self._key = key

    def sign(self, key_expr: str, schema: str, payload: bytes) -> str:
        mac = hmac.new(self._key, digestmod=hashlib.sha256)
        for part in (key_expr.encode(), schema.encode(), payload):
            mac.update(len(part).to_bytes(8, "big"))  # lengths first: no two (key, schema, payload) read alike
            mac.update(part)
        return mac.hexdigest()

    def problem(self, env: Envelope) -> str:
        """Why `env` is not sealed with this key ('' when it is)."""
        if env.meta is None:
            return "it has no FrankenBot attachment, so no seal"
        if not env.meta.seal:
            return f"it is not sealed (its attachment says it is from {env.meta.source!r})"
        if not hmac.compare_digest(env.meta.seal, self.sign(env.key, env.meta.schema, env.payload)):
            return (
                f"its seal does not check (its attachment says it is from {env.meta.source!r}): it was not sealed "
                f"by the simulator, or with another key (do robot-sim and the gateway share FB_REFEREE_KEY, or "
                f"FB_DATA_DIR/{KEY_FILE}?)"
            )
        return ""


def referee_key(configured: str | None, data_dir: Path) -> bytes:
    """The seal's key: `configured` (FB_REFEREE_KEY), or else the one in `data_dir`/referee.key, written now
    (atomically, mode 0600) when no service has written it yet."""
    if configured:
        return configured.encode()
    path = data_dir / KEY_FILE
    write_once(path, secrets.token_hex(32))
    key = path.read_bytes().strip()
    if not key:
        raise ValueError(f"{path} is empty: delete it, and robot-sim or the gateway writes a new key")
    return key
