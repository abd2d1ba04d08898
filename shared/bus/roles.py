"""What a service is to the truth boundary, and the boundary itself.

The brain (planner, executor, anomaly expert, memory) never reads or writes the simulator's answer key,
`fb/sim/**`: true poses, contacts, welds, injection labels, verdicts. A service's role is declared by its class
(`ROLE`), not read from its name, so a renamed service, or a new one, is still held to it; the service shell
refuses to start a service whose class declares none. A bus opened with no role (a tool, a test) is a brain's:
whatever is not declared to be on the referee's side is held to the rule.

Whether a key expression reaches the answer key is Zenoh's own decision (`KeyExpr.intersects`), so every
wildcard Zenoh knows is covered: `*`, `**`, and chunk wildcards such as `fb/s$*/**`.
"""

from __future__ import annotations

import enum
from typing import Any

import zenoh

from shared.bus.keys import SIM_ALL, is_sim_key
from shared.errors import BoundaryError


class Role(enum.StrEnum):
    """What a service is: the brain, the simulator (whose answer key fb/sim/** is), or an observer."""

    BRAIN = "brain"  # never subscribes to, queries, serves, publishes or watches anything under fb/sim/**
    SIMULATOR = "simulator"  # owns fb/sim/**: it publishes the truth and serves the simulator's queries
    OBSERVER = "observer"  # the referee's side (gateway, recorder, benches): reads everything, the truth included


def role_of(service_class: Any) -> Role:
    """The role a service's class declares (`ROLE`); a ValueError names the class that declares none."""
    role = getattr(service_class, "ROLE", None)
    if not isinstance(role, Role):
        name = getattr(service_class, "__qualname__", repr(service_class))
        raise ValueError(
            f"{name} declares no role: give its class a ROLE (shared.bus.Role.BRAIN, SIMULATOR or OBSERVER), so "
            "that the bus knows whether it may touch the simulator's answer key fb/sim/**"
        )
    return role


def reaches_sim(key_expr: str) -> bool:
    """Whether `key_expr` shares a key with fb/sim/**, as Zenoh decides it. A BoundaryError says why Zenoh
    refuses a key expression it cannot read (it would refuse to declare it too)."""
    try:
        return is_sim_key(key_expr)
    except zenoh.ZError as exc:
        raise BoundaryError(f"{key_expr!r} is not a key expression Zenoh accepts: {exc}") from None


def check(service: str, role: Role, key_expr: str, what: str) -> None:
    """Refuse, before anything is declared, sent or asked, a brain's touching the simulator's answer key."""
    if role is Role.BRAIN and reaches_sim(key_expr):
        raise BoundaryError(
            f"{service} (a {role} service) may not {what} {key_expr!r}: it intersects {SIM_ALL}, the simulator's "
            "answer key, which the brain never reads or writes"
        )
