"""Dependencies of the HTTP routes: the bus, the task book, what robots have announced and which services are alive."""

from __future__ import annotations

import asyncio
import contextlib
from dataclasses import dataclass, field
from typing import Annotated, Any

from fastapi import Depends, Request

from services.gateway.book import TaskBook
from services.gateway.camera import Cameras
from services.gateway.fleet import Fleet
from shared.bus import Bus, Envelope
from shared.bus.seal import Seal, referee_key
from shared.errors import BadMessage
from shared.messages import EStop, RobotInfo, RobotState, SimInfo
from shared.settings import Settings

ROBOT_INFO_WAIT_S = 3.0  # robot-sim announces itself every 2 s


@dataclass
class GatewayState:
    bus: Bus
    settings: Settings
    book: TaskBook = field(default_factory=TaskBook)
    robots: dict[str, RobotInfo] = field(default_factory=dict)
    sims: dict[str, SimInfo] = field(default_factory=dict)  # what each simulated robot's simulator offers
    sources: dict[str, str] = field(default_factory=dict)  # robot -> who announces it ("robot-sim/<instance>")
    states: dict[str, RobotState] = field(default_factory=dict)  # each robot's latest state
    estops: dict[str, EStop] = field(default_factory=dict)  # the latest e-stop command seen for each robot
    alive: set[str] = field(default_factory=set)  # the services alive now, "<service>/<instance>", from liveliness
    cameras: Cameras = field(default_factory=Cameras)  # each robot's latest camera frame
    robot_wait_s: float = ROBOT_INFO_WAIT_S
    seal: Seal | None = None  # the simulator's seal (None: from the settings, when first needed)
    unsealed: dict[str, int] = field(default_factory=dict)  # verdicts and labels refused, by key
    _announced: asyncio.Event = field(default_factory=asyncio.Event)
    fleet: Fleet = field(init=False)  # which robot runs each task, and each robot's queue

    def __post_init__(self) -> None:
        self.fleet = Fleet(self)

    def announce(self, info: RobotInfo | SimInfo, source: str = "") -> None:
        if isinstance(info, RobotInfo):
            self.robots[info.robot] = info
            if source:
                self.sources[info.robot] = source
        else:
            self.sims[info.robot] = info
        self._announced.set()
        self._announced = asyncio.Event()

    async def robot(self, robot: str) -> RobotInfo | None:
        """The robot's latest announcement, waiting a little when none has come yet (right after start-up)."""
        return await self._latest(self.robots, robot)

    async def sim(self, robot: str) -> SimInfo | None:
        """What the robot's simulator announced (None: the robot is not simulated, or not announced yet)."""
        return await self._latest(self.sims, robot)

    async def any_robot(self) -> None:
        """Until some robot has announced itself, waiting a little when none has (right after start-up)."""
        await self._any(self.robots)

    async def any_sim(self) -> None:
        """Until some robot's simulator has announced itself, waiting a little when none has."""
        await self._any(self.sims)

    async def _any(self, seen: dict[str, Any]) -> None:
        deadline = asyncio.get_running_loop().time() + self.robot_wait_s
        while not seen:
            remaining = deadline - asyncio.get_running_loop().time()
            if remaining <= 0:
                return
            with contextlib.suppress(TimeoutError):
                await asyncio.wait_for(self._announced.wait(), remaining)

    async def _latest(self, seen: dict[str, Any], robot: str) -> Any:
        deadline = asyncio.get_running_loop().time() + self.robot_wait_s
        while robot not in seen:
            if seen:  # others have announced themselves: this id is not one of them
                return None
            remaining = deadline - asyncio.get_running_loop().time()
            if remaining <= 0:
                return None
            with contextlib.suppress(TimeoutError):
                await asyncio.wait_for(self._announced.wait(), remaining)
        return seen[robot]

    def check_sealed(self, env: Envelope) -> None:
        """Take a verdict or an injection label only from the simulator: one its seal does not check is counted
        (`unsealed`, on /metrics) and refused with a BadMessage, which the bus counts and logs as malformed."""
        if self.seal is None:
            self.seal = Seal(referee_key(self.settings.referee_key, self.settings.data_dir))
        why = self.seal.problem(env)
        if why:
            self.unsealed[env.key] = self.unsealed.get(env.key, 0) + 1
            raise BadMessage(f"{env.key}: refused, not the simulator's: {why}")

    def is_alive(self, service: str) -> bool:
        """Whether some instance of `service` holds its liveliness token now."""
        return any(s.split("/", 1)[0] == service for s in self.alive)

    def robot_connected(self, robot: str) -> bool:
        """Whether the service that announces `robot` is alive now."""
        return self.sources.get(robot, "") in self.alive


def get_state(request: Request) -> GatewayState:
    return request.app.state.gateway  # type: ignore[no-any-return]


State = Annotated[GatewayState, Depends(get_state)]
