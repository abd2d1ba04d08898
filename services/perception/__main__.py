"""Perception service: the camera's frames in, scene metadata out (service.py)."""

from __future__ import annotations

from services.perception.service import PerceptionConfig, PerceptionService
from shared.bus import Bus
from shared.bus.service import run
from shared.settings import Settings


def make(bus: Bus, settings: Settings) -> PerceptionService:
    return PerceptionService(
        bus,
        PerceptionConfig(
            robot=settings.robot_id, known_objects=settings.known_objects, query_timeout_s=settings.query_timeout_s
        ),
    )


if __name__ == "__main__":
    run("perception", make, PerceptionService.ROLE)
