"""Anomaly-expert service: answers diagnose queries with the rule engine, or a small LLM (FB_EXPERT_BASE_URL)."""

from __future__ import annotations

from services.anomaly_expert.core import diagnose
from services.anomaly_expert.llm import DIAGNOSIS_SCHEMA, EXPERT_SKILLS, LLMExpert
from shared.bus import Bus, Role, keys
from shared.bus.service import run
from shared.llm import OpenAIChat
from shared.messages import DiagnoseRequest, Diagnosis
from shared.settings import Settings, expert_latency


class AnomalyExpertService:
    ROLE = Role.BRAIN

    def __init__(self, bus: Bus, settings: Settings) -> None:
        self.bus = bus
        self.llm: LLMExpert | None = None
        if settings.expert_base_url:
            backend = OpenAIChat(
                settings.expert_base_url,
                settings.expert_model,
                settings.expert_api_key,
                settings.expert_timeout_s,
                settings.expert_max_tokens,
                retries=settings.expert_retries,
                backoff_s=settings.vlm_backoff_s,
                response_format=settings.expert_response_format,
                json_schema=DIAGNOSIS_SCHEMA,
            )
            self.llm = LLMExpert(backend, EXPERT_SKILLS, expert_latency(settings))

    async def start(self) -> None:
        self.bus.serve(keys.expert_diagnose(), DiagnoseRequest, self.on_diagnose)

    async def on_diagnose(self, req: DiagnoseRequest) -> Diagnosis:
        if self.llm is not None:
            return await self.llm.diagnose(req)
        if req.backend == "llm":
            return Diagnosis(
                action="escalate",
                reason="no language model is configured for the anomaly expert (FB_EXPERT_BASE_URL)",
                decided_by="none",
                model_refused="no model configured",
            )
        return diagnose(req)

    async def stop(self) -> None:
        if self.llm is not None:
            await self.llm.aclose()


if __name__ == "__main__":
    run("anomaly-expert", AnomalyExpertService)
