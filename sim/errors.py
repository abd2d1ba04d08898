"""Exceptions raised by the simulation core; all derive from FrankenBot's one root, FrankenBotError."""

from __future__ import annotations

from shared.errors import FrankenBotError


class SimError(FrankenBotError):
    """Base class for errors the brainstem reports to its caller."""


class UnknownScene(SimError, KeyError):
    """reset() was asked for a scene that is not registered."""

    def __str__(self) -> str:  # KeyError would otherwise repr() the message
        return str(self.args[0]) if self.args else ""


class Refusal(SimError):
    """A request rejected before anything changed; `reason` says why, in words for the caller."""

    def __init__(self, reason: str) -> None:
        super().__init__(reason)
        self.reason = reason


class ParamError(Refusal):
    """Arguments that do not fit their parameter specs (sim.params); skills and anomalies re-raise it as theirs."""


class SkillRefused(Refusal):
    """A skill command was rejected before it started; `reason` says why."""


class InjectionRefused(Refusal):
    """An anomaly injection spec was rejected before anything was scheduled; `reason` says why."""
