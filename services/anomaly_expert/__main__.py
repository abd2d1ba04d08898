"""Anomaly-expert service: answers diagnose queries with the rule engine."""

from __future__ import annotations

from services.anomaly_expert.core import diagnose
from shared import keys
from shared.bus import Bus
from shared.messages import DiagnoseRequest, Diagnosis
from shared.service import run
from shared.settings import Settings


class AnomalyExpertService:
    def __init__(self, bus: Bus, settings: Settings) -> None:
        self.bus = bus

    async def start(self) -> None:
        self.bus.serve(keys.expert_diagnose(), DiagnoseRequest, self.on_diagnose)

    async def on_diagnose(self, req: DiagnoseRequest) -> Diagnosis:
        return diagnose(req)

    async def stop(self) -> None:
        pass


if __name__ == "__main__":
    run("anomaly-expert", AnomalyExpertService)
