"""The bus over Zenoh: client sessions connected to the router, with callbacks handed to the asyncio loop.

Callbacks here only copy the sample's bytes and hand them to the event loop (`Subscription.feed_threadsafe`);
they never block and never call Zenoh. Puts and query replies go out from a sender thread (shared/bus/sender.py),
so a put blocked by congestion never blocks the loop. Sessions are opened after start-up, never at import time.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import logging
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import zenoh

from shared.bus.access import HUB_ID, Login, NoCredentials, access_control, credentials_file, login_of
from shared.bus.base import Answer, Bus, Envelope, Meta, Subscription
from shared.bus.limits import BusLimits
from shared.bus.roles import Role
from shared.bus.sender import Sender
from shared.errors import BusError

log = logging.getLogger("fb.bus")
LEASE_MS = 2000  # a router's lease: the silence after which a peer's link is taken for gone


def zenoh_config(mode: str, endpoints: list[str], retry_max_s: float | None = None, login: Login | None = None) -> Any:
    """A Zenoh config: routers listen on `endpoints`, clients connect to them; multicast scouting off.

    A client whose router went away reconnects by itself, trying its endpoints again at growing intervals: at most
    `retry_max_s` apart (None: the FB_ZENOH_RETRY_MAX_S setting), so that a restarted router has every session
    back within about that time of its return. With Zenoh's own cap (4 s), a router back 3.9 s after it died had
    its clients back at 7 s. Subscriptions, queryables and liveliness tokens are declared again on reconnect.
    A client logs in to the router as `login`'s user (shared.bus.access); the router refuses one without a login.
    """
    conf = zenoh.Config()
    conf.insert_json5("mode", json.dumps(mode))
    conf.insert_json5("listen/endpoints" if mode == "router" else "connect/endpoints", json.dumps(endpoints))
    conf.insert_json5("scouting/multicast/enabled", "false")
    if mode == "client":
        if retry_max_s is None:
            from shared.settings import load_settings  # here, not at import: shared.settings imports shared.bus

            retry_max_s = load_settings().zenoh_retry_max_s
        max_ms = max(1, round(retry_max_s * 1000))
        retry = {"period_init_ms": min(1000, max_ms), "period_max_ms": max_ms, "period_increase_factor": 2}
        conf.insert_json5("connect/retry", json.dumps(retry))
    if login is not None:
        conf.insert_json5("transport/auth/usrpwd/user", json.dumps(login.user))
        conf.insert_json5("transport/auth/usrpwd/password", json.dumps(login.password))
    return conf


def router_config(
    endpoints: list[str], credentials: Path, uplink: list[str] | None = None, hub_id: str = HUB_ID
) -> Any:
    """The router's config: it listens on `endpoints`, takes only sessions that log in as a user of the
    `credentials` file, and holds the brain's user off fb/sim/** (shared.bus.access). With no `uplink` it is the
    hub, with the Zenoh id `hub_id`; with one, it joins the hub there (trying again every second while it is not
    there, for ever), logged in as the observer's user, and takes the hub's link (by `hub_id`) as the referee's side."""
    conf = zenoh_config("router", endpoints)
    conf.insert_json5("transport/auth/usrpwd/dictionary_file", json.dumps(str(credentials.resolve())))
    if uplink:
        # Its lease is short, so the hub gives up its link in ~2 s once it is silent (a cut cable), not Zenoh's 10 s:
        # its robots are lost that soon. (A router on one host keeps Zenoh's lease: a busy machine's pauses are no cut.)
        conf.insert_json5("transport/link/tx/lease", str(LEASE_MS))
        conf.insert_json5("transport/link/tx/keep_alive", "4")
        conf.insert_json5("connect/endpoints", json.dumps(uplink))
        conf.insert_json5("connect/timeout_ms", "-1")
        retry = {"period_init_ms": 250, "period_max_ms": 1000, "period_increase_factor": 2}
        conf.insert_json5("connect/retry", json.dumps(retry))
        login = login_of(Role.OBSERVER, credentials)
        conf.insert_json5("transport/auth/usrpwd/user", json.dumps(login.user))
        conf.insert_json5("transport/auth/usrpwd/password", json.dumps(login.password))
        conf.insert_json5("access_control", json.dumps(access_control(hub=hub_id)))
    else:
        conf.insert_json5("id", json.dumps(hub_id))
        conf.insert_json5("access_control", json.dumps(access_control()))
    return conf


def default_credentials() -> Path:
    """The credentials file the settings name: FB_ZENOH_CREDENTIALS, or FB_DATA_DIR's (shared.bus.access)."""
    from shared.settings import load_settings  # here, not at import: shared.settings imports shared.bus

    settings = load_settings()
    return credentials_file(settings.zenoh_credentials, settings.data_dir)


async def open_zenoh(
    mode: str,
    endpoints: list[str],
    timeout_s: float,
    retry_max_s: float | None = None,
    role: Role = Role.BRAIN,
    credentials: Path | None = None,
) -> Any:
    """Open a Zenoh session logged in as `role`'s user, its password from `credentials` (None: the file the
    settings name), retrying while the router is not up yet, or has not yet written the credentials file."""
    path = default_credentials() if credentials is None else credentials
    deadline = time.monotonic() + timeout_s
    while True:
        try:
            return await asyncio.to_thread(zenoh.open, zenoh_config(mode, endpoints, retry_max_s, login_of(role, path)))
        except (zenoh.ZError, NoCredentials) as exc:
            if time.monotonic() > deadline:
                if isinstance(exc, NoCredentials):
                    raise BusError(f"cannot log in to the Zenoh router at {', '.join(endpoints)}: {exc}") from None
                raise BusError(
                    f"cannot reach the Zenoh router at {', '.join(endpoints)}, or it refused the {role} user's "
                    f"password from {path} (is it another router's file?): {exc}"
                ) from None
            await asyncio.sleep(0.2)


class ZenohBus(Bus):
    """The bus over a Zenoh session (client mode, connected to the router)."""

    FLUSH_S = 2.0  # on close, how long what was published may take to leave

    def __init__(
        self,
        session: Any,
        service: str,
        instance: str | None = None,
        limits: BusLimits | None = None,
        clock: Callable[[], float] | None = None,
        role: Role = Role.BRAIN,
    ) -> None:
        super().__init__(service, instance, limits, clock, role)
        self._session = session
        self._loop = asyncio.get_running_loop()
        self._publishers: dict[str, Any] = {}  # used by the sender thread alone
        self._entities: list[Any] = []
        self._tasks: set[asyncio.Task[None]] = set()
        self._sender = Sender(self._loop, self.limits.outbox, name=f"zenoh-send:{self.service}")

    @classmethod
    async def connect(
        cls,
        service: str,
        endpoints: list[str],
        timeout_s: float = 20.0,
        instance: str | None = None,
        limits: BusLimits | None = None,
        clock: Callable[[], float] | None = None,
        retry_max_s: float | None = None,
        role: Role = Role.BRAIN,
        credentials: Path | None = None,
    ) -> ZenohBus:
        """A bus on a new client session, logged in to the router as `role`'s user (its password from
        `credentials`, None: the file the settings name, shared.bus.access)."""
        session = await open_zenoh("client", endpoints, timeout_s, retry_max_s, role, credentials)
        return cls(session, service, instance, limits, clock, role)

    async def _put(self, key: str, payload: bytes, meta: Meta) -> None:
        attachment = meta.to_bytes()

        def put() -> None:  # on the sender thread
            pub = self._publishers.get(key)
            if pub is None:
                # BLOCK: what the recorder must keep is never dropped under congestion.
                pub = self._session.declare_publisher(
                    key,
                    encoding=zenoh.Encoding.APPLICATION_JSON,
                    congestion_control=zenoh.CongestionControl.BLOCK,
                )
                self._publishers[key] = pub
            pub.put(payload, attachment=attachment)

        await self._sender.send(put)

    def _declare_subscriber(self, sub: Subscription) -> None:
        def on_sample(sample: Any) -> None:
            att = sample.attachment
            env = Envelope.received(
                str(sample.key_expr), sample.payload.to_bytes(), att.to_bytes() if att is not None else None
            )
            sub.feed_threadsafe(env)

        sub.native = self._session.declare_subscriber(sub.key_expr, on_sample)
        self._entities.append(sub.native)

    async def _get(self, key: str, payload: bytes, meta: Meta, timeout: float) -> tuple[bytes, bytes | None] | None:
        def blocking_get() -> tuple[bytes, bytes | None] | None:
            for reply in self._session.get(key, payload=payload, attachment=meta.to_bytes(), timeout=timeout):
                if reply.ok is not None:
                    att = reply.ok.attachment
                    return reply.ok.payload.to_bytes(), att.to_bytes() if att is not None else None
                # Our queryables answer errors as ErrorReply samples; an error reply is Zenoh's own, e.g.
                # "Timeout" when the queryable did not answer in time: that is a BusTimeout, not a bad reply.
                log.debug("error reply from %s: %r", key, reply.err.payload.to_bytes()[:200])
            return None

        if self._sender.pending:  # what this bus published before asking goes out before the query does
            await self._sender.flush(timeout)
        return await asyncio.to_thread(blocking_get)

    def _declare_queryable(self, key: str, answer: Answer) -> None:
        loop = self._loop

        async def respond(query: Any, payload: bytes, attachment: bytes | None) -> None:
            try:
                body, meta = await answer(payload, attachment)
            except asyncio.CancelledError:
                query.drop()  # the bus is closing: the asker stops waiting
                raise
            except Exception as exc:  # answer() replies to every error itself; this is the last resort
                log.exception("answering a query on %s failed", key)
                body, meta = self.error_reply(key, "internal", f"{type(exc).__name__}: {exc}")

            def reply() -> None:  # on the sender thread
                try:
                    query.reply(key, body, attachment=meta.to_bytes())
                finally:
                    query.drop()  # finalizes the query: the asker stops waiting

            await self._sender.send(reply)

        def spawn(query: Any, payload: bytes, attachment: bytes | None) -> None:
            task = loop.create_task(respond(query, payload, attachment))
            self._tasks.add(task)
            task.add_done_callback(self._tasks.discard)

        def on_query(query: Any) -> None:
            payload = query.payload.to_bytes() if query.payload is not None else b""
            attachment = query.attachment.to_bytes() if query.attachment is not None else None
            loop.call_soon_threadsafe(spawn, query, payload, attachment)

        self._entities.append(self._session.declare_queryable(key, on_query))

    def _declare_token(self, key: str) -> None:
        self._entities.append(self._session.liveliness().declare_token(key))

    def _watch_alive(
        self, key_expr: str, on_change: Callable[[str, bool], None], on_unseen: Callable[[str], None]
    ) -> None:

        def on_sample(sample: Any) -> None:  # on Zenoh's thread: whether the link is there is asked here, at once
            key = str(sample.key_expr)
            if sample.kind == zenoh.SampleKind.PUT:
                self._loop.call_soon_threadsafe(on_change, key, True)
            elif not self.linked():  # the session's router went (with it, every token of other sessions)
                self._loop.call_soon_threadsafe(on_unseen, key)
            else:
                self._loop.call_soon_threadsafe(on_change, key, False)

        self._entities.append(self._session.liveliness().declare_subscriber(key_expr, on_sample, history=True))

    def linked(self) -> bool:
        """Whether the session has a router now. Zenoh withdraws the tokens of every other session once its router's
        link closes; most often the router is already out of `session.info.routers_zid()` when the first withdrawal
        is reported, not always (checked on zenoh 1.10): a watcher that must tell the two apart looks again a moment
        later (the gateway's lifelines)."""
        return bool(list(self._session.info.routers_zid()))

    async def _alive(self, key_expr: str, timeout: float) -> list[str]:
        def blocking() -> list[str]:
            return [str(r.ok.key_expr) for r in self._session.liveliness().get(key_expr, timeout=timeout) if r.ok]

        return await asyncio.to_thread(blocking)

    async def _flush(self) -> None:
        if not await self._sender.flush(self.FLUSH_S):
            log.warning("what %s published did not leave within %.1f s of closing", self.service, self.FLUSH_S)

    def _close(self) -> None:
        self._sender.stop()
        for entity in reversed(self._entities):
            with contextlib.suppress(Exception):  # already undeclared by a closing session
                entity.undeclare()
        self._entities.clear()
        for pub in self._publishers.values():
            with contextlib.suppress(Exception):
                pub.undeclare()
        self._publishers.clear()
        self._session.close()
