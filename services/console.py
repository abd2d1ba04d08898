"""The operator's side of the gateway's HTTP API, for the `frankenbot` command: its requests, a task's event stream
(Server-Sent Events, resumed after the last event with Last-Event-ID) and the live progress of a task."""

from __future__ import annotations

import json
import time
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from typing import Any, TextIO

import httpx

from shared.errors import FrankenBotError
from shared.settings import Settings

# Exit codes of the commands that follow a task (run, watch) and of those that ask the gateway anything.
EXIT_SUCCEEDED = 0
EXIT_FAILED = 1  # the task failed
EXIT_USAGE = 2  # bad arguments (argparse's own code)
EXIT_CANCELLED = 3  # the task was cancelled
EXIT_UNREACHABLE = 4  # no gateway answered, or it went away and did not come back in time
EXIT_REFUSED = 5  # the gateway refused the request (its error says why)
EXIT_INTERRUPTED = 130  # Ctrl-C: the task goes on
STATUS_EXIT = {"succeeded": EXIT_SUCCEEDED, "failed": EXIT_FAILED, "cancelled": EXIT_CANCELLED}
READ_TIMEOUT_S = 30.0  # the gateway sends a keep-alive every 10 s on an event stream


class GatewayError(FrankenBotError):
    """A request the gateway did not answer as asked; `exit_code` is the command's."""

    exit_code = EXIT_REFUSED


class Unreachable(GatewayError):
    exit_code = EXIT_UNREACHABLE


class Refused(GatewayError):
    def __init__(self, status: int, error: str) -> None:
        super().__init__(f"the gateway answered {status}: {error}")
        self.status = status


def gateway_url(settings: Settings) -> str:
    """The gateway's URL from FB_HTTP_HOST and FB_HTTP_PORT (a gateway listening everywhere is asked on loopback)."""
    host = settings.http_host
    if host in ("0.0.0.0", "::", ""):
        host = "127.0.0.1"
    if ":" in host:
        host = f"[{host}]"
    return f"http://{host}:{settings.http_port}"


@dataclass(frozen=True)
class Event:
    """One Server-Sent Event: its name, its id and its JSON data."""

    event: str
    id: int
    data: Any


def parse_sse(lines: Iterable[str]) -> Iterator[Event]:
    """The events of a text/event-stream, given line by line; comments (keep-alives) are skipped."""
    name, ident = "message", 0
    data: list[str] = []
    for line in lines:
        if not line:
            if data:
                yield Event(name, ident, json.loads("\n".join(data)))
            name, data = "message", []
            continue
        if line.startswith(":"):
            continue
        key, _, value = line.partition(":")
        value = value.removeprefix(" ")
        if key == "event":
            name = value
        elif key == "id" and value.isdigit():
            ident = int(value)
        elif key == "data":
            data.append(value)


class Gateway:
    """The gateway at `url`; writes carry the API key as a bearer token when one is given."""

    def __init__(self, url: str, api_key: str | None = None, timeout_s: float = 10.0) -> None:
        self.url = url.rstrip("/")
        headers = {"Authorization": f"Bearer {api_key}"} if api_key else {}
        self.client = httpx.Client(base_url=self.url, headers=headers, timeout=timeout_s)

    def close(self) -> None:
        self.client.close()

    def _unreachable(self, exc: httpx.HTTPError) -> Unreachable:
        return Unreachable(
            f"no gateway answers at {self.url} ({type(exc).__name__}: {exc or 'no answer'}): is the cluster up "
            "(make up)? Another address: --url, or FB_HTTP_HOST and FB_HTTP_PORT"
        )

    def request(self, method: str, path: str, body: Any = None) -> Any:
        """The JSON answer; Refused with the gateway's error for a 4xx or 5xx, Unreachable when none came."""
        try:
            reply = self.client.request(method, path, json=body)
        except httpx.HTTPError as exc:
            raise self._unreachable(exc) from None
        try:
            data = reply.json()
        except ValueError:
            data = None
        if reply.status_code >= 400:
            error = data.get("error") if isinstance(data, dict) else None
            raise Refused(reply.status_code, str(error or data or reply.text[:200] or reply.reason_phrase))
        return data

    def events(self, task_id: str, after: int = 0) -> Iterator[Event]:
        """One event stream of the task, after event `after`; it ends with the result, or when the gateway ends it."""
        timeout = httpx.Timeout(self.client.timeout.connect, read=READ_TIMEOUT_S)
        headers = {"Last-Event-ID": str(after)} if after else {}
        try:
            with self.client.stream("GET", f"/tasks/{task_id}/events", headers=headers, timeout=timeout) as reply:
                if reply.status_code >= 400:
                    reply.read()
                    error = reply.json().get("error", reply.text) if reply.text.startswith("{") else reply.text
                    raise Refused(reply.status_code, str(error))
                yield from parse_sse(reply.iter_lines())
        except httpx.HTTPError as exc:
            raise self._unreachable(exc) from None

    def follow(self, task_id: str, reconnect_s: float = 30.0) -> Iterator[Event]:
        """Every event of the task and then its result, across the streams it takes: a stream the gateway ends
        (FB_SSE_MAX_S) or loses (a restart) is resumed after the last event, for `reconnect_s` at most without one."""
        after, lost_since = 0, None  # no event yet: an unreachable gateway is an error at once
        while True:
            got = False
            try:
                for ev in self.events(task_id, after):
                    got, lost_since = True, None
                    after = max(after, ev.id)
                    yield ev
                    if ev.event == "result":
                        return
            except Unreachable:
                lost_since = lost_since if lost_since is not None else time.monotonic()
                if after == 0 or time.monotonic() - lost_since > reconnect_s:
                    raise
                time.sleep(0.5)  # a gateway that restarts is back in a few seconds
                continue
            if not got:
                time.sleep(0.5)  # a stream that ended with nothing in it: not again at once


@dataclass
class Progress:
    """What is known of a task from its events: its status, the node running now, the anomalies the brain met (by
    tier: a monitor's handler, the anomaly expert, a replan) and the VLM calls so far."""

    task_id: str
    status: str = "queued"
    node: str = ""
    anomalies: dict[int, int] = field(default_factory=dict)
    calls: int = 0
    result: dict[str, Any] | None = None
    started: float = field(default_factory=time.monotonic)

    def update(self, ev: Event) -> str | None:
        """Take one event in; returns a line worth keeping (a status change, an anomaly, a note), or None."""
        d: dict[str, Any] = ev.data if isinstance(ev.data, dict) else {}
        data: dict[str, Any] = d.get("data") or {}
        message = str(d.get("message", ""))
        if ev.event == "result":
            self.result = d
            self.status = str(d.get("status", self.status))
            return None
        if ev.event == "status" and d.get("status"):
            changed = d["status"] != self.status
            self.status = str(d["status"])
            if not (changed or ev.id == 1):
                return None
            return f"{self.status}: {message}" if message and message != self.status else self.status
        if ev.event == "node":
            state = data.get("state", "")
            if state == "handler":
                self._anomaly(1)
                return f"anomaly (tier 1): {message}"
            if state in ("started", "entered"):
                self.node = str(data.get("node", message))
            elif state not in ("then", "else"):
                self.node = f"{data.get('node', '')} {state}".strip()
                if state in ("failed", "refused", "cancelled"):
                    return message
            return None
        if ev.event == "program":
            self.calls = int(data.get("vlm_calls", self.calls))
            if int(data.get("attempt", 1)) > 1:
                self._anomaly(3)
                return f"anomaly (tier 3): the cortex wrote a new program ({message})"
            return f"program: {message}"
        if ev.event == "info" and data.get("tier") == 2:
            self._anomaly(2)
            return f"anomaly (tier 2): {message}"
        return message or None

    def _anomaly(self, tier: int) -> None:
        self.anomalies[tier] = self.anomalies.get(tier, 0) + 1

    def line(self) -> str:
        """The live line: status, node, anomalies, calls and the time since the command began."""
        n = sum(self.anomalies.values())
        tiers = ", ".join(f"tier {t}: {c}" for t, c in sorted(self.anomalies.items()))
        parts = [
            f"[{self.status}]",
            self.node or "-",
            f"anomalies {n}" + (f" ({tiers})" if tiers else ""),
            f"VLM calls {self.calls}",
            f"{time.monotonic() - self.started:.1f} s",
        ]
        return " | ".join(parts)


class Display:
    """Progress on a terminal: the live line redrawn in place, notes above it; elsewhere (a pipe, a log) each note
    and each live line that says something new (not the clock alone) on a line of its own."""

    def __init__(self, out: TextIO) -> None:
        self.out = out
        self.tty = out.isatty()
        self._drawn = False  # a terminal: the live line is on screen, the cursor at its end
        self._last = ""  # elsewhere: the last live line written, without its clock

    def note(self, text: str) -> None:
        if self._drawn:
            self.out.write("\r\x1b[2K")
            self._drawn = False
        self.out.write(f"{text}\n")
        self.out.flush()

    def live(self, line: str) -> None:
        if self.tty:
            self.out.write(f"\r\x1b[2K{line}")
            self._drawn = True
        else:
            key = line.rsplit(" | ", 1)[0]
            if key == self._last:
                return
            self.out.write(f"{line}\n")
            self._last = key
        self.out.flush()

    def end(self) -> None:
        if self._drawn:
            self.out.write("\n")
            self.out.flush()
            self._drawn = False
