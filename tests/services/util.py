"""Helpers for the service-core tests: a bus probe, a polling wait, the skill registry of a pick robot, a fake HTTP
server for the OpenAI-compatible endpoints, and the brain's skills on a robot's primitives."""

from __future__ import annotations

import asyncio
import threading
import time
from collections.abc import Callable
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from typing import Any, TypeVar

from shared import known_objects
from shared.bus import Bus, Envelope, MemoryBus, MemoryHub, Role, ZenohBus, keys
from shared.bus.seal import Seal
from shared.messages import Message, ParamSpec, RobotState, SceneMetadata, SkillResult, SkillSpec

M = TypeVar("M", bound=Message)

ROBOT = "ur5e-1"
SEAL = Seal(b"the tests' referee key")  # the simulator's seal, shared by the tests' gateways and simulators


def simulator(hub: MemoryHub, instance: str | None = None) -> MemoryBus:
    """A robot-sim's bus, sealed as the service shell seals it (shared.bus.seal), so a gateway takes its verdicts."""
    bus = MemoryBus(hub, "robot-sim", instance, role=Role.SIMULATOR)
    bus.sealer = SEAL
    return bus


OBJECTS = ["red_block", "green_block", "blue_block"]


def _obj(description: str, name: str) -> SkillSpec:
    return SkillSpec(name=name, description=description, params=[ParamSpec(name="object", type="object")])


SKILLS = [
    _obj("find an object in the camera image", "locate"),
    _obj("move the open gripper above an object", "move_above"),
    _obj("lower, close the gripper on an object", "grasp"),
    SkillSpec(
        name="lift",
        description="lift what the gripper holds",
        params=[ParamSpec(name="height", type="float", required=False, default=0.15)],
    ),
    SkillSpec(name="open_gripper", description="open the gripper"),
    SkillSpec(name="home", description="move the arm to its home pose, out of the camera's view of the table"),
    SkillSpec(
        name="wait",
        description="hold still",
        params=[ParamSpec(name="seconds", type="float", required=False, default=0.5)],
    ),
    _obj("locate, move above, grasp and lift an object", "pick"),
]


async def eventually(cond: Callable[[], object], timeout: float = 2.0, what: str = "condition") -> None:
    """Poll `cond` until it is truthy, or fail after `timeout` seconds."""
    deadline = time.monotonic() + timeout
    while not cond():
        if time.monotonic() > deadline:
            raise AssertionError(f"{what} not reached within {timeout} s")
        await asyncio.sleep(0.005)


class Probe:
    """A MemoryBus on the hub that keeps every sample matching its key expression."""

    def __init__(self, hub: MemoryHub, key_expr: str = "fb/**") -> None:
        self.bus = MemoryBus(hub, "probe", role=Role.OBSERVER)
        self.samples: list[Envelope] = []
        self.bus.subscribe(key_expr, self.samples.append)

    def of(self, model: type[M], key: str | None = None) -> list[M]:
        """Decoded samples of one message type (by the schema in their attachment), optionally on one key."""
        return [
            env.decode(model)
            for env in self.samples
            if env.meta is not None and env.meta.schema == model.schema_id() and (key is None or env.key == key)
        ]

    def keys(self) -> list[str]:
        return [env.key for env in self.samples]


# What a fake endpoint answers a POST (path, headers, body) with: status, payload, and headers beside content-length.
Answer = Callable[[str, dict[str, str], bytes], tuple[int, bytes, dict[str, str]]]


class FakeHTTP:
    """A threaded HTTP server on 127.0.0.1 whose POSTs `answer` answers; `url` is its /v1 base."""

    def __init__(self, answer: Answer) -> None:
        class Handler(BaseHTTPRequestHandler):
            def log_message(self, *args: Any) -> None:
                pass

            def do_POST(self) -> None:
                body = self.rfile.read(int(self.headers.get("content-length", 0)))
                status, payload, headers = answer(self.path, dict(self.headers), body)
                try:
                    self.send_response(status)
                    for name, value in headers.items():
                        self.send_header(name, value)
                    self.send_header("content-length", str(len(payload)))
                    self.end_headers()
                    self.wfile.write(payload)
                except OSError:  # the client gave up (a slow answer)
                    pass

        self.server = ThreadingHTTPServer(("127.0.0.1", 0), Handler)
        self.server.daemon_threads = True
        self.server.block_on_close = False  # type: ignore[attr-defined]
        self.thread = threading.Thread(target=self.server.serve_forever, daemon=True)
        self.thread.start()
        self.url = f"http://127.0.0.1:{self.server.server_address[1]}/v1"

    def close(self) -> None:
        self.server.shutdown()
        self.server.server_close()


async def wait_alive(bus: ZenohBus, services: set[str], timeout_s: float) -> None:
    """Until every one of `services` has its liveliness token on the router (or fail after `timeout_s`)."""
    deadline = asyncio.get_running_loop().time() + timeout_s
    while True:
        up = {keys.service_name_from_token(k) for k in await bus.alive(keys.ALL_SERVICE_TOKENS)}
        if services <= up:
            return
        assert asyncio.get_running_loop().time() < deadline, f"services not up: {services - up}"
        await asyncio.sleep(0.3)


class BrainSkills:
    """The executor's skill runner on a test's brain bus: the skill library on the robot's primitives
    (services.executor.actions.ArmSkills), with the robot's latest state and what perception names."""

    def __init__(self, bus: Bus, robot: str, query_timeout_s: float = 30.0, lockstep: bool = False) -> None:
        """lockstep: acknowledge the robot's lock-step points as the executor does (services.executor.lockstep)."""
        from services.executor.actions import ArmSkills  # the skill library imports the arm's model (mink)
        from services.executor.lockstep import Lockstep

        self.state: RobotState | None = None
        self.scene: SceneMetadata | None = None
        self.gate = Lockstep(bus, robot) if lockstep else None
        bus.subscribe(keys.robot_state(robot), self._on_state)
        bus.subscribe(keys.perception_scene(robot), self._on_scene)
        on_point = (lambda r: self.gate.saw(r.sync)) if self.gate is not None else None
        self.runner = ArmSkills(bus, robot, self._current, self._nameable, query_timeout_s, on_point=on_point)
        self.runner.start()

    def _on_state(self, env: Envelope) -> None:
        self.state = env.decode(RobotState)

    def _on_scene(self, env: Envelope) -> None:
        self.scene = env.decode(SceneMetadata)
        if self.gate is not None:
            self.gate.saw(self.scene.sync)

    async def _current(self) -> RobotState | None:
        await eventually(lambda: self.state is not None, 30.0, "a state of the robot")
        return self.state

    def _nameable(self) -> list[str]:
        names = known_objects.load().names()
        return names + [o.name for o in (self.scene.objects if self.scene else []) if o.name not in names]

    async def run(
        self, skill: str, params: dict[str, Any] | None = None, timeout_s: float = 60.0, watch: bool = True
    ) -> SkillResult:
        return await self.runner.run(skill, params or {}, None, timeout_s, watch)


class BrainPerception:
    """The brain's perception service (services.perception) on a test's hub, fed by the robot's camera."""

    def __init__(self, hub: MemoryHub, robot: str) -> None:
        from services.perception.service import PerceptionConfig, PerceptionService  # MuJoCo for the self-mask

        self.bus = MemoryBus(hub, "perception")
        self.service = PerceptionService(self.bus, PerceptionConfig(robot, query_timeout_s=30.0))
        self.stopped = False

    async def stop(self) -> None:
        if not self.stopped:
            self.stopped = True
            await self.bus.close()
            await self.service.stop()


async def brain_perception(hub: MemoryHub, robot: str) -> BrainPerception:
    perception = BrainPerception(hub, robot)
    await perception.service.start()
    return perception
