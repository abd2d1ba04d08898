"""Exceptions raised by the simulation core."""

from __future__ import annotations


class SimError(Exception):
    """Base class for errors the brainstem reports to its caller."""


class UnknownScene(SimError, KeyError):
    """reset() was asked for a scene that is not registered."""

    def __str__(self) -> str:  # KeyError would otherwise repr() the message
        return str(self.args[0]) if self.args else ""


class SkillRefused(SimError):
    """A skill command was rejected before it started; `reason` says why."""

    def __init__(self, reason: str) -> None:
        super().__init__(reason)
        self.reason = reason


class InjectionRefused(SimError):
    """An anomaly injection spec was rejected before anything was scheduled; `reason` says why."""

    def __init__(self, reason: str) -> None:
        super().__init__(reason)
        self.reason = reason
