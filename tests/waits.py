"""Waiting on a whole cluster from a test: polling what it says (its HTTP API, supervisord) until a condition holds."""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

import httpx


def until(what: str, cond: Callable[[], Any], timeout_s: float = 120.0, log: Callable[[], str] = str) -> Any:
    """Poll `cond` every tenth of a second until it returns something truthy (which is returned); an HTTP error counts
    as not yet. Fails naming `what`, with `log()` (the cluster's log, say)."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        try:
            got = cond()
        except httpx.HTTPError:
            got = None
        if got:
            return got
        time.sleep(0.1)
    raise AssertionError(f"{what}: not within {timeout_s} s\n{log()}")
