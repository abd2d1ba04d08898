"""What every service says about itself: heartbeats, problems it saw in what it received, served queries."""

from __future__ import annotations

import time
from typing import Any, Literal

from pydantic import Field

from shared.messages.base import Message


class Heartbeat(Message):
    SCHEMA = "fb.Heartbeat"
    service: str
    instance: str
    pid: int
    started_at: float
    uptime_s: float
    counters: dict[str, int] = Field(default_factory=dict, description="totals: published, received, malformed, ...")
    malformed: dict[str, int] = Field(
        default_factory=dict, description="malformed samples and queries dropped, by the key expression they came on"
    )
    dropped: dict[str, int] = Field(default_factory=dict, description="samples dropped from full inboxes, by key")
    subscribed: list[str] = Field(default_factory=list, description="every key expression it subscribed to")
    queried: list[str] = Field(default_factory=list, description="every key it queried")
    served: list[str] = Field(default_factory=list, description="every key it answers queries on")


class LogEntry(Message):
    """A problem a service saw in what it received; never a traceback."""

    SCHEMA = "fb.LogEntry"
    service: str
    instance: str
    level: Literal["info", "warning", "error"]
    message: str
    key: str | None = None
    time: float = Field(default_factory=time.time)


class ErrorReply(Message):
    """The reply to a query that could not be served."""

    SCHEMA = "fb.ErrorReply"
    code: str
    message: str


class QueryLog(Message):
    """A request/reply pair served by a queryable, published so recordings hold it."""

    SCHEMA = "fb.QueryLog"
    key: str
    request_schema: str
    request: dict[str, Any]
    reply_schema: str
    reply: dict[str, Any]
    latency_s: float
