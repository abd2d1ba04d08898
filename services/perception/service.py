"""Perception as a brain service: the camera's frames in, scene metadata out.

Fed only what a real workcell gives it: the camera's aligned colour and depth frames (CameraFrames), the camera's
calibration as its driver and the cell's extrinsic calibration publish them, and the arm's joint state (for the
self-mask: the arm's own model posed at the joints of the frame's instant). For each frame it publishes the scene
metadata s_t the executor's monitors watch, and at VIZ_HZ the same objects as boxes for a 3-D view. It answers
`observe` (the planner's image, a skill's look) with the camera's next frame perceived now.

In lock-step (the frame carries a `sync`), it acknowledges each frame once its scene is out; a frame it cannot
perceive (no calibration yet, a malformed one) is acknowledged as one without a scene, so nobody waits for it.
All MuJoCo rendering (the self-mask) and the pipeline run on one thread of their own, in arrival order: the
event loop stays free for the bus.
"""

from __future__ import annotations

import asyncio
import collections
import concurrent.futures
import contextlib
import logging
import os
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

os.environ.setdefault("MUJOCO_GL", "egl")  # headless rendering of the self-mask; before mujoco is imported

from services.perception.calibration import Calibration
from services.perception.catalogue import Entry, known_catalogue
from services.perception.pipeline import RGBDPerception
from services.perception.self_mask import SelfMask
from shared import convert, known_objects
from shared.bus import Bus, Envelope, Role, keys
from shared.errors import BadMessage, BusError, Refused
from shared.messages import (
    CameraCalibration,
    CameraFrames,
    CaptureRequest,
    FoxgloveTime,
    FrameTransform,
    LockstepAck,
    Observation,
    ObserveRequest,
    RobotState,
    SceneMetadata,
)

log = logging.getLogger("fb.perception")

VIZ_HZ = 10.0  # perceived objects as 3-D boxes, per simulated second
STATE_WAIT_S = 0.5  # how long a frame waits for the arm's state of its instant (it comes just before it)
STATES_KEPT = 64
MEMBER = "perception"


@dataclass(frozen=True)
class PerceptionConfig:
    robot: str
    known_objects: Path | None = None
    query_timeout_s: float = 10.0


def calibration_from(info: CameraCalibration, pose: FrameTransform) -> Calibration:
    """The pipeline's calibration from the camera driver's intrinsics and the optical frame's calibrated pose."""
    K = info.K
    q = pose.rotation
    x, y, z, w = q.x, q.y, q.z, q.w
    n = (x * x + y * y + z * z + w * w) ** 0.5
    if not n > 0:
        raise ValueError("the camera's rotation is not a quaternion (zero length)")
    x, y, z, w = x / n, y / n, z / n, w / n
    R = np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )
    t = pose.translation
    return Calibration(info.width, info.height, K[0], K[4], K[2], K[5], R, np.array([t.x, t.y, t.z]))


class Perceiver:
    """The pipeline and the self-mask for one calibration; built, and always used, on perception's own thread."""

    def __init__(self, calib: Calibration, catalogue: list[Entry], table_rgb: tuple[float, float, float]) -> None:
        self.calib = calib
        self.catalogue = catalogue
        self.vision = RGBDPerception(calib, table_rgb)
        self.mask = SelfMask(calib)
        self.last_time = -1.0

    def perceive(self, rgb: np.ndarray, depth: np.ndarray, state: RobotState, sim_time: float) -> list[dict]:
        if sim_time < self.last_time:  # the robot's clock went back: a new episode, no track carries over
            self.vision.reset()
        self.last_time = sim_time
        robot = self.mask.mask(state.joints, state.gripper, depth)
        robot |= ~np.isfinite(depth)  # no depth return: not seen, like the arm's own pixels
        return self.vision.perceive(rgb, depth, robot, self.catalogue)

    def close(self) -> None:
        self.mask.close()


class PerceptionService:
    """One robot's perception on the bus."""

    ROLE = Role.BRAIN

    def __init__(self, bus: Bus, config: PerceptionConfig) -> None:
        self.bus = bus
        self.config = config
        self.robot = config.robot
        known = known_objects.load(config.known_objects)
        self.catalogue = known_catalogue(config.known_objects)
        self.table_rgb = known.table.rgb
        self._thread = concurrent.futures.ThreadPoolExecutor(max_workers=1, thread_name_prefix="perception")
        self._lock = asyncio.Lock()  # one frame at a time through the pipeline, streamed or asked for
        self._intrinsics: CameraCalibration | None = None
        self._pose: FrameTransform | None = None
        self._perceiver: Perceiver | None = None
        self._calib_key: tuple[Any, ...] | None = None
        self._calibrated = asyncio.Event()  # both halves of the calibration have come (they come every few seconds)
        self._states: list[RobotState] = []
        self._state_arrived = asyncio.Condition()
        self._next_3d = -1.0
        self._inbox: collections.deque[Envelope] = collections.deque()
        self._arrived = asyncio.Event()
        self._worker: asyncio.Task[None] | None = None
        self._stopping = False
        self._unperceived_logged = 0.0
        self.frames = 0  # frames perceived
        self.skipped = 0  # frames that could not be (no calibration yet, malformed)
        self.stale = 0  # frames nobody waited for, left for a newer one that had come
        self.cpu_s = 0.0  # the pipeline's thread time, over the frames perceived

    async def start(self) -> None:
        self.bus.subscribe(keys.camera_calibration(self.robot), self._on_intrinsics)
        self.bus.subscribe(keys.camera_transform(self.robot), self._on_pose)
        self.bus.subscribe(keys.robot_state(self.robot), self._on_state)
        self.bus.subscribe(keys.camera_frames(self.robot), self._on_frames)
        self._worker = asyncio.create_task(self._work(), name="perception")
        self.bus.serve(keys.perception_observe(self.robot), ObserveRequest, self.on_observe)
        log.info("perception of robot %s: %d known objects", self.robot, len(self.catalogue))

    async def stop(self) -> None:
        self._stopping = True
        if self._worker is not None:
            self._worker.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await self._worker
        async with self._lock:  # after the frame in the pipeline, if any
            perceiver, self._perceiver = self._perceiver, None
            if perceiver is not None:
                await self._run(perceiver.close)
        self._thread.shutdown(wait=True)

    async def _run(self, fn: Any, *args: Any) -> Any:
        return await asyncio.get_running_loop().run_in_executor(self._thread, fn, *args)

    # -- what the camera and the arm report
    def _on_intrinsics(self, env: Envelope) -> None:
        self._intrinsics = env.decode(CameraCalibration)
        if self._pose is not None:
            self._calibrated.set()

    def _on_pose(self, env: Envelope) -> None:
        self._pose = env.decode(FrameTransform)
        if self._intrinsics is not None:
            self._calibrated.set()

    async def _on_state(self, env: Envelope) -> None:
        state = env.decode(RobotState)
        if self._states and state.sim_time < self._states[-1].sim_time:
            self._states.clear()  # its clock went back: a new episode
        self._states = [*self._states[-(STATES_KEPT - 1) :], state]
        async with self._state_arrived:
            self._state_arrived.notify_all()

    async def _state_at(self, sim_time: float) -> RobotState | None:
        """The arm's state at a frame's instant (the latest at or before it); it is sent just before the frame, on
        another key, so it may be a moment behind."""

        def have() -> bool:
            return bool(self._states) and self._states[-1].sim_time >= sim_time - 1e-9

        if not have():
            try:
                async with self._state_arrived:
                    await asyncio.wait_for(self._state_arrived.wait_for(have), STATE_WAIT_S)
            except TimeoutError:
                pass
        at = [s for s in self._states if s.sim_time <= sim_time + 1e-9]
        return at[-1] if at else (self._states[-1] if self._states else None)

    async def _ready(self) -> Perceiver | str:
        """The pipeline for the latest calibration (rebuilt when it changes), or why there is none yet."""
        if self._stopping:
            return "perception is stopping"
        info, pose = self._intrinsics, self._pose
        if info is None or pose is None:
            return "no camera calibration yet (camera/calibration and camera/transform)"
        key = (info.width, info.height, tuple(info.K), pose.translation, pose.rotation)
        if self._perceiver is None or key != self._calib_key:
            try:
                calib = calibration_from(info, pose)
            except ValueError as exc:
                return f"the camera's calibration is unusable: {exc}"
            old = self._perceiver
            self._perceiver = await self._run(Perceiver, calib, self.catalogue, self.table_rgb)
            self._calib_key = key
            if old is not None:
                await self._run(old.close)
        return self._perceiver

    async def _perceive(
        self, frames: CameraFrames, arrays: tuple[np.ndarray, np.ndarray] | None = None
    ) -> list[dict] | str:
        """The objects of one frame (`arrays`: its images, if already decoded), or why it could not be perceived."""
        perceiver = await self._ready()
        if isinstance(perceiver, str):
            return perceiver
        if (frames.width, frames.height) != (perceiver.calib.width, perceiver.calib.height):
            return f"frame {frames.seq} is {frames.width} x {frames.height}, the calibration's camera is not"
        try:
            rgb, depth = arrays if arrays is not None else convert.frames_arrays(frames)
        except convert.BadFrame as exc:
            return str(exc)
        state = await self._state_at(frames.sim_time)
        if state is None:
            return "no state of the arm yet (robot/state): its own pixels cannot be masked"

        def work() -> tuple[list[dict], float]:
            t0 = time.thread_time()  # on perception's thread: its own CPU time
            seen = perceiver.perceive(rgb, depth, state, frames.sim_time)
            return seen, time.thread_time() - t0

        seen, cpu = await self._run(work)
        self.frames += 1
        self.cpu_s += cpu
        return seen

    # -- the stream
    def _on_frames(self, env: Envelope) -> None:
        self._inbox.append(env)
        self._arrived.set()

    async def _work(self) -> None:
        """Each frame in turn; one nobody waits for (no `sync`) is left when a newer one has come, so perception always
        works on the latest frame and a backlog never builds up (a restart amid a fast run, a slow machine). A frame
        with a `sync` is always perceived: the simulation waits for it."""
        while True:
            await self._arrived.wait()
            self._arrived.clear()
            while self._inbox:
                env = self._inbox.popleft()
                if self._inbox and not _synced(env):
                    self.stale += 1
                    continue
                try:
                    frames = env.decode(CameraFrames)
                except BadMessage as exc:  # counted and logged by the bus's rules, never the loop's end
                    await self.bus.problem("malformed", keys.camera_frames(self.robot), str(exc), key=env.key)
                    continue
                try:
                    await self._frame(frames)
                except asyncio.CancelledError:
                    raise
                except Exception:
                    log.exception("frame %d could not be perceived", frames.seq)

    async def _frame(self, frames: CameraFrames) -> None:
        async with self._lock:
            seen = await self._perceive(frames)
        published = not isinstance(seen, str)
        if isinstance(seen, str):
            self.skipped += 1
            now = time.monotonic()
            if now - self._unperceived_logged > 10.0:
                self._unperceived_logged = now
                log.warning("frame %d (t=%.2f s) not perceived: %s", frames.seq, frames.sim_time, seen)
        else:
            await self._publish_scene(frames, seen)
        if frames.sync is not None:
            await self.bus.publish(
                keys.lockstep_ack(self.robot),
                LockstepAck(robot=self.robot, member=MEMBER, sync=frames.sync, scene=published),
            )

    async def _publish_scene(self, frames: CameraFrames, seen: list[dict]) -> None:
        objects = convert.perceived(seen)
        perceiver = self._perceiver
        await self.bus.publish(
            keys.perception_scene(self.robot),
            SceneMetadata(
                robot=self.robot,
                sim_time=frames.sim_time,
                objects=objects,
                depth_noise=perceiver.vision.depth_noise if perceiver is not None else None,
                frame=frames.seq,
                sync=frames.sync,
            ),
        )
        if frames.sim_time < self._next_3d - 1.0 / VIZ_HZ:  # a new episode
            self._next_3d = -1.0
        if frames.sim_time >= self._next_3d:
            self._next_3d = frames.sim_time + 1.0 / VIZ_HZ
            stamp = FoxgloveTime.from_seconds(time.time())
            await self.bus.publish(keys.perception_scene_3d(self.robot), convert.perceived_scene(objects, stamp))

    # -- a look now
    async def on_observe(self, req: ObserveRequest) -> Observation:
        """The camera's next frame, perceived now: the objects, and the image if asked for. Just started, perception
        waits for the camera's calibration (announced every few seconds) before it answers."""
        try:
            await asyncio.wait_for(self._calibrated.wait(), self.config.query_timeout_s)
        except TimeoutError:
            raise Refused(f"no camera calibration within {self.config.query_timeout_s:g} s") from None
        try:
            frames = await self.bus.query(
                keys.camera_capture(self.robot),
                CaptureRequest(reason="observe"),
                CameraFrames,
                self.config.query_timeout_s,
            )
        except BusError as exc:
            raise Refused(f"the camera gave no frame: {exc}") from None
        try:
            arrays = convert.frames_arrays(frames)  # decoded once: for perception and the image
        except convert.BadFrame as exc:
            raise Refused(f"the camera's frame is malformed: {exc}") from None
        async with self._lock:
            seen = await self._perceive(frames, arrays)
        if isinstance(seen, str):
            raise Refused(f"perception could not see the frame: {seen}")
        image = convert.jpeg_b64(arrays[0]) if req.image else None
        return Observation(
            robot=self.robot,
            sim_time=frames.sim_time,
            objects=convert.perceived(seen),
            image_jpeg_b64=image,
            width=frames.width,
            height=frames.height,
        )


def _synced(env: Envelope) -> bool:
    """Whether a frame carries a lock-step point, read without decoding its images (the field's name in the JSON)."""
    return b'"sync":null' not in env.payload
