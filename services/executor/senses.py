"""What the executor hears of its robot: its info, its state and perception's scene metadata, as they come, and
the waits on them (the next scene for the monitors, the state of a given simulated time for the post-conditions,
the scene a skill left)."""

from __future__ import annotations

import asyncio
import logging
from collections.abc import Callable
from pathlib import Path

from shared import known_objects
from shared.bus import Bus, Envelope, keys
from shared.messages import RobotInfo, RobotState, SceneMetadata
from shared.program.predicates import NOISY_FRAME

log = logging.getLogger("fb.executor")

STATE_OF_FRAME_S = 1.0  # how long a frame's scene waits for the state of its instant (sent just before the frame)


async def until(arrived: asyncio.Condition, ready: Callable[[], bool], timeout_s: float) -> bool:
    """Wait on `arrived` (notified at each message of its stream) until `ready()`; False if not within `timeout_s`
    of wall time."""
    try:
        async with arrived:
            await asyncio.wait_for(arrived.wait_for(ready), timeout_s)
    except TimeoutError:
        return False
    return True


class Senses:
    """One robot's streams, the latest of each."""

    def __init__(self, bus: Bus, robot: str, known: Path | None = None) -> None:
        self.bus = bus
        self.robot = robot
        self.known = known  # the known-objects file (None: shared/known_objects.json)
        self.info: RobotInfo | None = None
        self.info_seen = asyncio.Event()
        self.scene: SceneMetadata | None = None
        self.state: RobotState | None = None
        self.seen: dict[str, None] = {}  # every name perception has reported since the task began, in order
        self.scene_arrived = asyncio.Condition()  # every monitor wakes on each new scene metadata
        self.state_arrived = asyncio.Condition()  # in lock-step: at each point (see point())
        self._sample = asyncio.Condition()  # in lock-step: each state sample as it comes
        # Told each lock-step point once whoever waits on it has been woken (the executor's Lockstep.saw).
        self.on_point: Callable[[int | None], None] = lambda sync: None
        self.idle_until: float | None = None  # while it waits out a model's modelled latency (think), until when
        self._since_seq: int | None = None  # the state the task began with (forget())
        self._since_sync: int | None = None  # the lock-step point it began at
        self._since_frame: int | None = None  # the number of the camera's first frame of the task

    def start(self) -> None:
        self.bus.subscribe(keys.robot_info(self.robot), self._on_info)
        self.bus.subscribe(keys.perception_scene(self.robot), self._on_scene)
        self.bus.subscribe(keys.robot_state(self.robot), self._on_state)

    def forget(self, state: RobotState | None = None, sync: int | None = None, frame: int | None = None) -> None:
        """What the robot said before a task is not about it (a simulator's clock starts again at a reset): from its
        state as the task began (TaskBegun.state), if it said. What it said before and comes after the beginning's
        answer (a subscription's queue can be behind a query's reply) is left out: a state numbered before the
        beginning's (RobotState.seq), a scene of a lock-step point before the beginning's (`sync`) or of a camera
        frame before the beginning's next one (`frame`)."""
        self.scene, self.state = None, state
        self.seen.clear()
        self._since_seq = state.seq if state is not None else None
        self._since_sync = sync
        self._since_frame = frame

    def _before(self, state: RobotState) -> bool:
        return self._since_seq is not None and state.seq is not None and state.seq < self._since_seq

    def _on_info(self, env: Envelope) -> None:
        self.info = env.decode(RobotInfo)
        self.info_seen.set()

    @property
    def lockstep(self) -> bool:
        """The robot runs in lock-step with the brain (RobotInfo.clock): it waits at each frame and result."""
        return self.info is not None and self.info.clock == "lockstep"

    async def _on_scene(self, env: Envelope) -> None:
        scene = env.decode(SceneMetadata)
        if self._since_sync is not None and scene.sync is not None and scene.sync < self._since_sync:
            return  # a frame of before the task began (forget())
        if self._since_frame is not None and scene.frame is not None and scene.frame < self._since_frame:
            return  # the same, seen by its number (a frame at rest has no lock-step point)
        if scene.sync is not None:
            # The robot sent the state of the frame's instant just before the frame; it travels on its own key, and
            # the monitors must see the two together, on every run alike.
            await self._state_of(scene.sim_time)
        self.scene = scene
        self.seen.update(dict.fromkeys(o.name for o in scene.objects))
        async with self.scene_arrived:
            self.scene_arrived.notify_all()
        await self.point(scene.sync)

    async def _state_of(self, sim_time: float) -> None:
        def come() -> bool:
            return self.state is None or self.state.sim_time >= sim_time - 1e-9

        if not come():
            try:
                async with self._sample:
                    await asyncio.wait_for(self._sample.wait_for(come), STATE_OF_FRAME_S)
            except TimeoutError:
                log.warning("no state of the frame's instant t=%.3f s: the monitors look without it", sim_time)

    async def _on_state(self, env: Envelope) -> None:
        state = env.decode(RobotState)
        if self._before(state):
            return  # of before the task began (forget())
        if self.state is not None and state.sim_time < self.state.sim_time and self.lockstep:
            return  # one a point already brought (a primitive's result carries the state it ended with)
        self.state = state
        arrived = self._sample if self.lockstep else self.state_arrived
        async with arrived:
            arrived.notify_all()

    async def point(self, sync: int | None, state: RobotState | None = None) -> None:
        """A lock-step point came (a frame's scene, a primitive's result with the state it ended with): a wait on
        the robot's state is decided here, at a point, never at whichever state sample arrives first in between
        (the robot does not wait there: what the executor does next would fall on a tick the load decides)."""
        if (
            state is not None
            and not self._before(state)
            and (self.state is None or state.sim_time >= self.state.sim_time)
        ):
            self.state = state
        if sync is not None:
            async with self.state_arrived:
                self.state_arrived.notify_all()
        self.on_point(sync)

    async def robot_info(self, timeout_s: float) -> RobotInfo | None:
        """Its info, once it has come (None: not within `timeout_s`)."""
        if self.info is None:
            try:
                await asyncio.wait_for(self.info_seen.wait(), timeout_s)
            except TimeoutError:
                return None
        return self.info

    def sim_time(self) -> float:
        """The robot's simulated clock: the latest time it reported, in its state or its scene metadata (0 before
        either). Both streams come from its clock, each on its own: a monitor that fires on a frame stamps its
        detection no earlier than that frame, though the state of the same instant may not have arrived yet."""
        return max((m.sim_time for m in (self.state, self.scene) if m is not None), default=0.0)

    def latest_scene(self) -> SceneMetadata:
        """The latest scene metadata (an empty scene before the first)."""
        return self.scene or SceneMetadata(robot=self.robot, sim_time=0.0, objects=[])

    def nameable(self) -> list[str]:
        """What a skill may be given: the known objects, and every unknown one perception has reported since the task
        began (one the arm hides now keeps its name: perception's tracks keep it where it was)."""
        names = list(known_objects.load(self.known).names())
        return names + [n for n in self.seen if n not in names]

    async def next_scene(self, every: float) -> None:
        """Monitors look at each new scene metadata, at most once every `every` simulated seconds.

        A clock that went back is a new episode (the scene was reset): its first metadata is new, whatever its time.
        """
        since = self.scene.sim_time if self.scene is not None else -1.0

        def due() -> bool:
            t = self.scene.sim_time if self.scene is not None else None
            return t is not None and (t >= since + every - 1e-6 or t < since - 1e-6)

        async with self.scene_arrived:
            await self.scene_arrived.wait_for(due)

    async def think(self, seconds: float, since: float) -> bool:
        """In lock-step, let the simulated world go on until `seconds` after `since` (a model's modelled latency, from
        when it was asked): the brain acts on its answer then, as it would have once a real model had answered.
        On the wall clock the world went on by itself: nothing to wait for. True if it waited."""
        if not self.lockstep or seconds <= 0:
            return False
        until_t = since + seconds
        # Set before the first await: the acknowledgement of the point the answer came at already says it (and the
        # robot frames at its rest rate meanwhile, and once at until_t, the point that ends this wait).
        self.idle_until = until_t
        try:
            if not await until(
                self.state_arrived, lambda: self.sim_time() >= until_t - 1e-9, max(10.0, 10.0 * seconds)
            ):
                log.warning(
                    "the robot's clock did not reach t=%.2f s: the brain goes on at t=%.2f s", until_t, self.sim_time()
                )
        finally:
            self.idle_until = None
        return True

    async def clean_view(self, within_s: float) -> bool:
        """While perception's latest scene is of a noisy frame (its depth noise at or above NOISY_FRAME), wait, for at
        most `within_s` of the robot's time: the cortex is shown the scene through a working camera. False if the
        frames stayed noisy (the cortex then sees them as they are). No scene, or a frame whose quality perception
        could not tell, is not waited on."""
        give_up = self.sim_time() + within_s

        def clean() -> bool:
            s = self.scene
            return s is None or s.depth_noise is None or s.depth_noise < NOISY_FRAME

        await until(self.scene_arrived, lambda: clean() or self.sim_time() >= give_up, max(10.0, 10.0 * within_s))
        return clean()

    async def current_state(self) -> RobotState | None:
        """The robot's latest state; after a task's beginning, the first that comes (None: none within 2 s)."""
        return self.state or await self.state_after(0.0)

    async def state_after(self, sim_time: float, timeout_s: float = 2.0) -> RobotState | None:
        """The first robot state at or after `sim_time` (None if none comes within `timeout_s` of wall time)."""
        if not await until(
            self.state_arrived, lambda: self.state is not None and self.state.sim_time >= sim_time, timeout_s
        ):
            log.warning("no robot state after t=%.2f s", sim_time)
            return None
        return self.state

    async def settled_state(self, sim_time: float, settle_s: float) -> RobotState | None:
        """The first state at or after `sim_time` whose fingers have stopped moving (a slipping object lets them
        close: they settle on nothing a few tenths of a second later), or the one `settle_s` later."""
        give_up = sim_time + settle_s
        state = await self.state_after(sim_time)
        while state is not None and state.gripper_status == "moving" and state.sim_time < give_up:
            state = await self.state_after(state.sim_time + 1e-6)
        return state

    async def scene_after(self, sim_time: float, timeout_s: float = 1.0) -> None:
        """Until the scene metadata of `sim_time` or later has come. A skill nobody watched is perceived at the rest
        rate while it moves, and the scene it left is sent just ahead of its result; but it travels on a key of its
        own, and may be handled after the result: the program's next check must not see the scene of before."""
        # (None: the episode was reset meanwhile)
        if not await until(
            self.scene_arrived, lambda: self.scene is None or self.scene.sim_time >= sim_time - 1e-9, timeout_s
        ):
            log.warning(
                "no scene metadata after t=%.2f s: the program goes on with the one of t=%.2f s",
                sim_time,
                self.scene.sim_time if self.scene is not None else -1.0,
            )
