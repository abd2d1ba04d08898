"""One root error for FrankenBot and the specific errors that travel between its parts."""

from __future__ import annotations


class FrankenBotError(Exception):
    """Root of every error FrankenBot raises on purpose."""


class ConfigError(FrankenBotError):
    """A setting is invalid; the service refuses to start."""


class BusError(FrankenBotError):
    """The bus could not carry a message."""


class BusTimeout(BusError):
    """A query got no answer within its timeout."""


class RemoteError(BusError):
    """The service that answered a query reported an error (carried as an ErrorReply)."""

    def __init__(self, code: str, message: str) -> None:
        super().__init__(f"{code}: {message}")
        self.code = code
        self.message = message


class BoundaryError(BusError):
    """A brain service tried to touch the simulator's answer key (a key expression that intersects fb/sim/**)."""


class BadMessage(BusError):
    """A payload did not validate against its message model."""


class ProgramParseError(FrankenBotError):
    """A program text is not a valid FrankenBot program; carries the line and column."""

    def __init__(self, message: str, line: int = 0, col: int = 0) -> None:
        where = f"line {line}, column {col}: " if line else ""
        super().__init__(f"{where}{message}")
        self.message = message
        self.line = line
        self.col = col


class VLMError(FrankenBotError):
    """The VLM backend could not produce an answer (network, protocol, or refusal)."""


class PlannerRefused(VLMError):
    """The planner backend understood the request but cannot plan it (e.g. offline planner)."""


class Refused(FrankenBotError):
    """A request was understood and refused, with the reason (unknown scene, bad parameter, ...)."""


class IntentError(FrankenBotError):
    """An instruction not read as one known task in the scene: not understood (`understood` False: no known
    phrasing, or one that may mean something else; `why` says which, where it can), or understood and impossible
    in this scene (an object missing, a block on itself)."""

    def __init__(self, message: str, understood: bool = False, why: str = "") -> None:
        super().__init__(message)
        self.understood = understood
        self.why = why


class LessonNotFound(Refused):
    """No lesson has the id asked for."""


class TransitionRefused(Refused):
    """A lesson cannot go from its status to the one asked for (approving a retired lesson, say)."""


class Refusal(FrankenBotError):
    """A request rejected before anything changed; `reason` says why, in words for the caller."""

    def __init__(self, reason: str) -> None:
        super().__init__(reason)
        self.reason = reason


class ParamError(Refusal):
    """Arguments that do not fit their parameter specs (shared.params); skills and anomalies re-raise it as theirs."""


class SkillRefused(Refusal):
    """A skill was refused before it started, or a stage of it found its target out of reach; `reason` says why."""
