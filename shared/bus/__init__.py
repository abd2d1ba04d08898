"""The bus FrankenBot services speak, over Eclipse Zenoh.

- `base`: the asyncio interface (`Bus`), a received sample (`Envelope`) and its attachment (`Meta`);
- `zenoh_bus`: the Zenoh implementation (client sessions connected to the router);
- `memory`: its in-memory twin for fast unit tests (several buses share one `MemoryHub`);
- `limits`: the bus's bounds (`BusLimits`: inbox, outbox, largest payload) and the once-per-period problem log;
- `sender`: the thread a Zenoh bus puts from, so a put blocked by congestion never blocks the event loop;
- `keys`: every key expression, built by functions, and Zenoh-style key matching;
- `roles`: what a service is to the truth boundary (`Role`: brain, simulator, observer) and the boundary's check;
- `service`: the shell every service process runs in (settings, session, liveliness, heartbeat, signals).
"""

from shared.bus import keys
from shared.bus.base import Bus, BusStats, Envelope, Meta, Subscription
from shared.bus.limits import BusLimits
from shared.bus.memory import MemoryBus, MemoryHub
from shared.bus.roles import Role
from shared.bus.zenoh_bus import ZenohBus

__all__ = [
    "Bus",
    "BusLimits",
    "BusStats",
    "Envelope",
    "MemoryBus",
    "MemoryHub",
    "Meta",
    "Role",
    "Subscription",
    "ZenohBus",
    "keys",
]
