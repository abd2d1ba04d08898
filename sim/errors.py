"""Exceptions raised by the simulation core; all derive from FrankenBot's one root, FrankenBotError."""

from __future__ import annotations

from shared.errors import FrankenBotError, ParamError, Refusal, SkillRefused

__all__ = ["InjectionRefused", "ParamError", "Refusal", "SimError", "SkillRefused", "UnknownScene"]


class SimError(FrankenBotError):
    """Base class for errors the brainstem reports to its caller."""


class UnknownScene(SimError, KeyError):
    """reset() was asked for a scene that is not registered."""

    def __str__(self) -> str:  # KeyError would otherwise repr() the message
        return str(self.args[0]) if self.args else ""


class InjectionRefused(Refusal, SimError):
    """An anomaly injection spec was rejected before anything was scheduled; `reason` says why."""
