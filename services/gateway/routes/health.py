"""GET /health: every service up, restarting or down, from Zenoh liveliness and the heartbeats (presence.py)."""

from __future__ import annotations

from dataclasses import asdict
from typing import Literal

from fastapi import APIRouter, Request
from pydantic import BaseModel, Field

from services.gateway.deps import State
from services.gateway.presence import Presence
from shared.bus import keys

SERVICES = ("gateway", "planner", "executor", "anomaly-expert", "memory", "perception", "robot-sim", "recorder")

router = APIRouter()


class ServiceHealth(BaseModel):
    status: Literal["up", "restarting", "down"]
    restarts: int = Field(description="new incarnations (process id, start time) seen since the gateway started")
    pid: int | None = Field(description="the process id of its last heartbeat")
    last_seen_s: float | None = Field(description="seconds since it was last seen up (its heartbeat or its token)")


class Health(BaseModel):
    services: dict[str, Literal["up", "restarting", "down"]] = Field(
        description="each service: `up` (its liveliness token is alive), `restarting` (it was up, is gone, and "
        "was seen within FB_HEALTH_RESTARTING_S) or `down` (never seen, or gone for longer)"
    )
    detail: dict[str, ServiceHealth]


def presence(request: Request, state: State) -> Presence:
    """The gateway service watches from its start (services/gateway/__main__.py); an app built alone (in tests)
    starts watching at its first /health."""
    found: Presence | None = getattr(request.app.state, "presence", None)
    if found is None:
        found = Presence(SERVICES, state.settings.health_restarting_s)
        found.watch(state.bus)
        request.app.state.presence = found
    return found


@router.get("/health", response_model=Health)
async def health(request: Request, state: State) -> Health:
    tokens = await state.bus.alive(keys.ALL_SERVICE_TOKENS, timeout=1.0)
    seen = presence(request, state).state(tokens)
    return Health(
        services={name: s.status for name, s in seen.items()},
        detail={name: ServiceHealth(**asdict(s)) for name, s in seen.items()},
    )
