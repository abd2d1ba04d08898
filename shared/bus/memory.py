"""An in-memory bus with the same interface as ZenohBus, for fast unit tests of service cores.

Several MemoryBus instances share one MemoryHub, as several Zenoh sessions share one router.
"""

from __future__ import annotations

import asyncio
from collections.abc import Callable
from dataclasses import dataclass

from shared.bus.base import Answer, Bus, Envelope, Meta, Subscription
from shared.bus.keys import key_matches
from shared.bus.limits import BusLimits
from shared.bus.roles import Role


class MemoryHub:
    """What the router is to Zenoh sessions: who subscribes, who answers, which tokens are alive."""

    def __init__(self) -> None:
        self.subscriptions: list[Subscription] = []
        self.queryables: dict[str, Answer] = {}
        self.tokens: dict[str, int] = {}
        self.watchers: list[Watch] = []
        self.cut: list[MemoryBus] = []  # buses whose link is cut: nothing reaches them, nothing of theirs answers

    def _reaches(self, sub: Subscription) -> bool:
        return not any(sub in bus._subs for bus in self.cut)

    def _answers(self, answer: Answer) -> bool:
        return not any(answer is a for bus in self.cut for _, a in bus._queryables)

    def _changed(self, key: str, alive: bool) -> None:
        loop = asyncio.get_running_loop()
        for watch in list(self.watchers):
            if not watch.bus.cut and key_matches(watch.key_expr, key):
                loop.call_soon(watch.on_change, key, alive)

    def put_raw(self, key: str, payload: bytes, attachment: bytes | None = None) -> None:
        """What a foreign publisher puts on `key`: any bytes, any attachment or none (tests of bad input)."""
        for sub in list(self.subscriptions):
            if key_matches(sub.key_expr, key):
                sub.feed(Envelope.received(key, payload, attachment))

    async def ask_raw(self, key: str, payload: bytes, attachment: bytes | None = None) -> Envelope | None:
        """What a foreign querier asking `key` gets back (None: no queryable there)."""
        answer = next((a for k, a in self.queryables.items() if key_matches(k, key)), None)
        if answer is None:
            return None
        body, meta = await answer(payload, attachment)
        return Envelope.received(key, body, meta.to_bytes())


@dataclass(frozen=True)
class Watch:
    bus: MemoryBus
    key_expr: str
    on_change: Callable[[str, bool], None]
    on_unseen: Callable[[str], None]


class MemoryBus(Bus):
    def __init__(
        self,
        hub: MemoryHub,
        service: str,
        instance: str | None = None,
        limits: BusLimits | None = None,
        clock: Callable[[], float] | None = None,
        role: Role = Role.BRAIN,
    ) -> None:
        super().__init__(service, instance or "mem", limits, clock, role)
        self._hub = hub
        self._tokens: list[str] = []
        self._watches: list[Watch] = []
        self.cut = False  # its link to the hub is cut (tests: `lose_link`, `relink`)
        self._queryables: list[tuple[str, Answer]] = []

    async def _put(self, key: str, payload: bytes, meta: Meta) -> None:
        if self.cut:
            return
        for sub in list(self._hub.subscriptions):
            if key_matches(sub.key_expr, key) and self._hub._reaches(sub):
                sub.feed(Envelope(key=key, payload=payload, meta=meta))

    def _declare_subscriber(self, sub: Subscription) -> None:
        self._hub.subscriptions.append(sub)

    async def _get(self, key: str, payload: bytes, meta: Meta, timeout: float) -> tuple[bytes, bytes | None] | None:
        answer = next((a for k, a in self._hub.queryables.items() if key_matches(k, key)), None)
        if answer is None or self.cut or not self._hub._answers(answer):
            return None
        try:
            body, reply_meta = await asyncio.wait_for(answer(payload, meta.to_bytes()), timeout)
        except TimeoutError:
            return None
        return body, reply_meta.to_bytes()

    def _declare_queryable(self, key: str, answer: Answer) -> None:
        self._hub.queryables[key] = answer
        self._queryables.append((key, answer))

    def _declare_token(self, key: str) -> None:
        self._hub.tokens[key] = self._hub.tokens.get(key, 0) + 1
        self._tokens.append(key)
        if self._hub.tokens[key] == 1:
            self._hub._changed(key, True)

    def _watch_alive(
        self, key_expr: str, on_change: Callable[[str, bool], None], on_unseen: Callable[[str], None]
    ) -> None:
        """As ZenohBus's: the tokens alive now, then each change, delivered on the loop."""
        self._watches.append(Watch(self, key_expr, on_change, on_unseen))
        self._hub.watchers.append(self._watches[-1])
        for key in [k for k, n in self._hub.tokens.items() if n > 0 and key_matches(key_expr, k)]:
            asyncio.get_running_loop().call_soon(on_change, key, True)

    def linked(self) -> bool:
        return not self.cut

    def _others_tokens(self, watch: Watch) -> list[str]:
        mine = set(self._tokens)
        return [k for k, n in self._hub.tokens.items() if n > 0 and k not in mine and key_matches(watch.key_expr, k)]

    def lose_link(self) -> None:
        """As a Zenoh session whose router died: every other session's token is withdrawn from its watches (as
        unseen), and what it publishes reaches no one until `relink`."""
        self.cut = True
        self._hub.cut.append(self)
        loop = asyncio.get_running_loop()
        for watch in self._watches:
            for key in self._others_tokens(watch):
                loop.call_soon(watch.on_unseen, key)

    def relink(self) -> None:
        """The link is back: the tokens alive now come to its watches again."""
        self.cut = False
        self._hub.cut.remove(self)
        loop = asyncio.get_running_loop()
        for watch in self._watches:
            for key in self._others_tokens(watch):
                loop.call_soon(watch.on_change, key, True)

    async def _alive(self, key_expr: str, timeout: float) -> list[str]:
        return sorted(k for k, n in self._hub.tokens.items() if n > 0 and key_matches(key_expr, k))

    async def _flush(self) -> None:
        """Nothing to wait for: a put is delivered before it returns."""

    def _close(self) -> None:
        for key in self._tokens:
            self._hub.tokens[key] -= 1
            if self._hub.tokens[key] == 0:
                self._hub._changed(key, False)
        self._tokens.clear()
        self._hub.watchers = [w for w in self._hub.watchers if all(w is not mine for mine in self._watches)]
        for key, answer in self._queryables:
            # Only our own: another bus may have declared a queryable on the same key since.
            if self._hub.queryables.get(key) is answer:
                del self._hub.queryables[key]
        self._queryables.clear()
        mine = set(id(s) for s in self._subs)
        self._hub.subscriptions = [s for s in self._hub.subscriptions if id(s) not in mine]
