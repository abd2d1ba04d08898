"""GET /health: every service up or down, from Zenoh liveliness."""

from __future__ import annotations

from fastapi import APIRouter

from services.gateway.deps import State
from shared.bus import keys

SERVICES = ("gateway", "planner", "executor", "anomaly-expert", "memory", "robot-sim", "recorder")

router = APIRouter()


@router.get("/health")
async def health(state: State) -> dict[str, dict[str, str]]:
    tokens = await state.bus.alive(keys.ALL_SERVICE_TOKENS, timeout=1.0)
    up = {keys.service_name_from_token(t) for t in tokens}
    return {"services": {name: "up" if name in up else "down" for name in SERVICES}}
