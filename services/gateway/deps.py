"""Dependencies of the HTTP routes: the bus, the task book and what robots have announced."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Annotated

from fastapi import Depends, Request

from services.gateway.book import TaskBook
from shared.bus import Bus
from shared.messages import RobotInfo
from shared.settings import Settings


@dataclass
class GatewayState:
    bus: Bus
    settings: Settings
    book: TaskBook = field(default_factory=TaskBook)
    robots: dict[str, RobotInfo] = field(default_factory=dict)


def get_state(request: Request) -> GatewayState:
    return request.app.state.gateway  # type: ignore[no-any-return]


State = Annotated[GatewayState, Depends(get_state)]
