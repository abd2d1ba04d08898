"""The brainstem's service core: steps MuJoCo in real time (or as fast as possible) and speaks the robot's keys.

As the robot (fb/robot/<r>/...), what a real UR5e, its gripper and camera would: state, RGB-D frames, scene
metadata from perception, each skill goal as a preemptible action with feedback and a result, the e-stop, and
the beginning of each task. As the simulator (fb/sim/<r>/..., which the brain never reads): the scene and
anomalies set up for a task (loaded when the task begins), anomaly injection and its labels, the true poses, and
the referee's verdict on each task once the brain's run has ended.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import os
import time
from dataclasses import dataclass
from typing import Any

import numpy as np

os.environ.setdefault("MUJOCO_GL", "egl")  # headless rendering; must be set before mujoco is imported

from services.robot_sim import convert
from shared.bus import Bus, Envelope, keys
from shared.errors import Refused
from shared.messages import (
    AnomalyLabel,
    BeginTask,
    EStop,
    FoxgloveTime,
    FrameTransform,
    InjectRequest,
    ObjectPose,
    Observation,
    ObserveRequest,
    RobotInfo,
    SceneMetadata,
    SetupReply,
    SetupRequest,
    SimInfo,
    SimTruth,
    SkillCancel,
    SkillFeedback,
    SkillGoal,
    SkillResult,
    TaskBegun,
    TaskResult,
    Verdict,
    Workspace,
)
from sim import SKILLS, InjectionRefused, SimBrainstem, SkillOutcome, SkillRefused, UnknownScene
from sim.anomalies import anomaly_names
from sim.motion import MAX_RADIUS
from sim.motion import WORKSPACE as TOOL_BOX
from sim.referee import Judgement, Referee
from sim.scenes import get_scene

log = logging.getLogger("fb.robot-sim")

DEFAULT_SCENE = "block_picking"
FRAME_ID = "overhead_camera"
FEEDBACK_PERIOD_S = 0.25
INFO_PERIOD_S = 2.0
TRUTH_HZ = 10.0  # ground truth per simulated second, for the recorder and the referee's side
MAX_LAG_S = 0.5  # behind real time by more than this, the sim stops trying to catch up
MAX_PENDING_SETUPS = 256  # scenes set up for tasks that have not begun yet
WORKSPACE = Workspace(x=TOOL_BOX["x"], y=TOOL_BOX["y"], z=TOOL_BOX["z"], max_radius=MAX_RADIUS)


@dataclass(frozen=True)
class RobotSimConfig:
    """From the FB_ROBOT_ID and FB_SIM_* settings (their defaults are in shared/settings.py)."""

    robot: str
    width: int  # camera image, pixels
    height: int
    realtime: bool  # False: physics as fast as possible while a skill runs
    state_hz: float
    camera_hz: float  # RGB-D frames per simulated second; 0: none
    scene_hz: float  # scene metadata (perception) per simulated second
    perception: str = "rgbd"  # "rgbd": the RGB-D pipeline (sim.vision); "oracle": the segmentation render


class RobotSim:
    """The brainstem on the bus: MuJoCo paced against the wall clock, skills as preemptible goals."""

    def __init__(self, bus: Bus, config: RobotSimConfig) -> None:
        self.bus = bus
        self.config = config
        self.robot = config.robot
        self.bs = SimBrainstem(config.width, config.height, perception=config.perception)
        self.skills = self.bs.skill_specs()
        self.goal: SkillGoal | None = None
        self.task_id: str | None = None  # the task the current scene was set up for (labels, verdict carry it)
        self.setups: dict[str, SetupRequest] = {}  # set up, not begun yet, by task id
        self.referee = Referee(self.bs)
        self.judged: list[str] = []  # the tasks already judged (the latest few)
        self._judged = asyncio.Event()
        self._goal_wall = 0.0
        self._wake = asyncio.Event()
        self._tasks: list[asyncio.Task[None]] = []
        self._rebase()

    def _rebase(self) -> None:
        """Align the schedules with the sim clock (after start-up and every reset)."""
        t = self.bs.world.time if self.bs._world is not None else 0.0
        self._sim0, self._wall0 = t, time.monotonic()
        self._next_state = t
        self._next_camera = t
        self._next_scene = t
        self._next_truth = t
        self._next_feedback = t + FEEDBACK_PERIOD_S

    async def start(self) -> None:
        self.bs.reset(DEFAULT_SCENE, 0)
        self._rebase()
        self.bus.subscribe(keys.skill_goal(self.robot), self.on_goal)
        self.bus.subscribe(keys.skill_cancel(self.robot), self.on_cancel)
        self.bus.subscribe(keys.robot_estop(self.robot), self.on_estop)
        self.bus.subscribe(keys.task_result(keys.ANY_TASK), self.on_task_result)
        self.bus.serve(keys.robot_begin(self.robot), BeginTask, self.on_begin)
        self.bus.serve(keys.robot_observe(self.robot), ObserveRequest, self.on_observe)
        self.bus.serve(keys.sim_setup(self.robot), SetupRequest, self.on_setup)
        self.bus.serve(keys.sim_inject(self.robot), InjectRequest, self.on_inject)
        self._tasks = [asyncio.create_task(self.physics_loop()), asyncio.create_task(self.info_loop())]
        log.info(
            "robot %s: scene %s, %s",
            self.robot,
            DEFAULT_SCENE,
            "real time" if self.config.realtime else "as fast as possible",
        )

    async def stop(self) -> None:
        for t in self._tasks:
            t.cancel()
        self.bs.close()

    # -- skills (preemptible actions)
    async def on_goal(self, env: Envelope) -> None:
        goal = env.decode(SkillGoal)
        if self.goal is not None:
            await self._result(goal, "refused", f"skill {self.goal.skill!r} is still running; cancel it first")
            return
        try:
            self.bs.start_skill(goal.skill, dict(goal.params))
        except SkillRefused as exc:
            await self._result(goal, "refused", exc.reason)
            return
        self.goal, self._goal_wall = goal, time.perf_counter()
        self._next_feedback = self.bs.world.time + FEEDBACK_PERIOD_S
        self._wake.set()

    async def on_cancel(self, env: Envelope) -> None:
        cancel = env.decode(SkillCancel)
        if self.goal is not None and self.goal.goal_id == cancel.goal_id:
            outcome = self.bs.cancel_skill()
            if outcome is not None:
                await self._finish(outcome)

    async def _result(self, goal: SkillGoal, status: str, reason: str, outcome: SkillOutcome | None = None) -> None:
        await self.bus.publish(
            keys.skill_result(self.robot),
            SkillResult(
                goal_id=goal.goal_id,
                skill=goal.skill,
                status=status,  # type: ignore[arg-type]
                reason=reason,
                data=outcome.data if outcome else {},
                sim_duration=outcome.sim_duration if outcome else 0.0,
                wall_duration=time.perf_counter() - self._goal_wall if outcome else 0.0,
                sim_time=self.bs.world.time,
            ),
        )

    async def _finish(self, outcome: SkillOutcome) -> None:
        goal, self.goal = self.goal, None
        if goal is not None:
            await self._result(goal, outcome.status, outcome.reason, outcome)

    # -- tasks: set up (simulator), begun (robot), judged (referee)
    async def on_setup(self, req: SetupRequest) -> SetupReply:
        """Keep a task's scene and anomalies until the task begins; refuse what cannot be loaded, now."""
        try:
            scene = get_scene(req.scene.name).for_task(req.scene.target, req.instruction)
        except UnknownScene as exc:
            raise Refused(str(exc)) from None
        except (KeyError, ValueError) as exc:  # e.g. a target the scene does not have
            raise Refused(f"scene {req.scene.name!r} cannot be loaded: {exc}") from None
        known = anomaly_names()
        for i, spec in enumerate(req.inject):
            if spec.type not in known:
                raise Refused(f"injection {i}: unknown anomaly type {spec.type!r} (types: {', '.join(known)})")
            if spec.after is not None and spec.after not in SKILLS:
                raise Refused(f"injection {i}: 'after' must name a skill, got {spec.after!r}")
        while len(self.setups) >= MAX_PENDING_SETUPS:
            self.setups.pop(next(iter(self.setups)))  # the oldest never began (its executor was gone)
        self.setups[req.task_id] = req
        return SetupReply(
            robot=self.robot,
            task_id=req.task_id,
            scene=req.scene.name,
            seed=req.scene.seed,
            objects=[o.name for o in scene.objects if getattr(o, "entity", True)],
            time_limit_s=float(scene.time_limit),
        )

    async def on_begin(self, req: BeginTask) -> TaskBegun:
        """A task begins: the last one is judged first, then the scene set up for this one (if any) is loaded."""
        await self._judge_last(req.task_id)
        setup = self.setups.pop(req.task_id, None)
        time_limit: float | None = None
        if setup is None:
            self.task_id = None  # no scene of its own: nothing for the referee to judge
        else:
            if self.goal is not None:
                outcome = self.bs.cancel_skill()
                if outcome is not None:
                    await self._finish(outcome)
            try:
                info = self.bs.reset(setup.scene.name, setup.scene.seed, setup.scene.target, setup.instruction)
                self.bs.schedule_injections([spec.model_dump(exclude_none=True) for spec in setup.inject])
            except (UnknownScene, InjectionRefused) as exc:
                raise Refused(str(exc)) from None
            except (KeyError, ValueError) as exc:
                raise Refused(f"scene {setup.scene.name!r} cannot be loaded: {exc}") from None
            self.task_id = req.task_id
            time_limit = float(info["time_limit"])
            self._rebase()
        await self.publish_info()
        return TaskBegun(
            robot=self.robot,
            task_id=req.task_id,
            objects=list(self.bs.world.objects),
            scene=self.bs.scene.name,
            time_limit_s=time_limit,
        )

    async def _judge_last(self, beginning: str) -> None:
        """Before another task's scene is loaded, the task of the scene loaded now gets its verdict."""
        last = self.task_id
        if last is None or last == beginning or last in self.judged:
            return
        if not self.referee.active:
            self.referee.begin(last)
            self._wake.set()
        while self.referee.active:
            self._judged.clear()
            await self._judged.wait()

    async def on_task_result(self, env: Envelope) -> None:
        """The brain's run of the task set up here has ended: the referee judges the scene now."""
        result = env.decode(TaskResult)
        if result.task_id == self.task_id and result.task_id not in self.judged and not self.referee.active:
            self.referee.begin(result.task_id)
            self._wake.set()

    async def _publish_verdict(self, v: Judgement) -> None:
        assert v.task_id is not None
        self.judged = [*self.judged[-63:], v.task_id]
        await self.bus.publish(
            keys.sim_verdict(self.robot),
            Verdict(
                robot=self.robot,
                task_id=v.task_id,
                success=v.success,
                reason=v.reason,
                details=v.details,
                sim_time=v.sim_time,
            ),
        )
        self._judged.set()

    # -- queries
    async def on_inject(self, req: InjectRequest) -> AnomalyLabel:
        try:
            label = self.bs.inject_now(req.type, dict(req.params))
        except InjectionRefused as exc:
            raise Refused(str(exc)) from None
        self.bs.pop_labels()  # published here, once
        message = self._label(label, req.task_id or self.task_id)
        await self.bus.publish(keys.sim_anomaly(self.robot), message)
        return message

    def _label(self, label: dict[str, Any], task_id: str | None) -> AnomalyLabel:
        return AnomalyLabel(
            robot=self.robot,
            task_id=task_id,
            type=label["type"],
            cls=label["class"],
            sim_time=float(label["sim_time"]),
            object=label.get("object"),
            objects=list(label.get("objects", [])),
            applied=bool(label.get("applied", True)),
            trigger=dict(label.get("trigger", {})),
            details=label.get("details", {}),
        )

    async def _publish_labels(self) -> None:
        for label in self.bs.pop_labels():
            await self.bus.publish(keys.sim_anomaly(self.robot), self._label(label, self.task_id))

    async def on_estop(self, env: Envelope) -> None:
        stop = env.decode(EStop)
        if stop.engaged:
            outcome = self.bs.estop(stop.reason)
            log.warning("emergency stop: %s", stop.reason or "no reason given")
            if outcome is not None:
                await self._finish(outcome)
        elif self.bs.release_estop() is not None:
            log.info("emergency stop released")

    async def on_observe(self, req: ObserveRequest) -> Observation:
        image, depth = None, None
        if req.image:
            rgb, depth = self.bs.render()
            image = convert.rgb_message(self.bs.jpeg(rgb), FRAME_ID).data
        return Observation(
            robot=self.robot,
            sim_time=self.bs.world.time,
            scene=self.bs.scene.name,
            objects=convert.perceived(self.bs.perceive(depth)),
            image_jpeg_b64=image,
            width=self.config.width,
            height=self.config.height,
        )

    # -- streams
    async def publish_info(self) -> None:
        await self.bus.publish(
            keys.robot_info(self.robot),
            RobotInfo(
                robot=self.robot,
                skills=self.skills,
                objects=list(self.bs.world.objects),
                scene=self.bs.scene.name,
                workspace=WORKSPACE,
            ),
        )
        await self.bus.publish(
            keys.sim_info(self.robot),
            SimInfo(
                robot=self.robot,
                scenes=self.bs.scenes,
                scene=self.bs.scene.name,
                seed=self.bs.seed,
                task_id=self.task_id,
                anomalies=anomaly_names(),
            ),
        )

    async def publish_calibration(self) -> None:
        """The camera's intrinsics and its pose, as its driver and the cell's calibration would publish them."""
        now = time.time()
        calibration, pose = self.bs.camera.calibration(now, FRAME_ID)
        await self.bus.publish(keys.camera_calibration(self.robot), calibration)
        transform = FrameTransform(
            timestamp=FoxgloveTime.from_seconds(now), parent_frame_id="world", child_frame_id=FRAME_ID, **pose
        )
        await self.bus.publish(keys.camera_transform(self.robot), transform)

    async def info_loop(self) -> None:
        while True:
            await self.publish_calibration()
            await self.publish_info()
            await asyncio.sleep(INFO_PERIOD_S)

    async def _publish_due(self) -> None:
        t = self.bs.world.time
        if t >= self._next_state:
            self._next_state += 1.0 / self.config.state_hz
            await self.bus.publish(keys.robot_state(self.robot), convert.robot_state(self.robot, self.bs.state()))
        if t >= self._next_truth:
            self._next_truth += 1.0 / TRUTH_HZ
            await self.publish_truth()
        depth = None
        if self.config.camera_hz > 0 and t >= self._next_camera:
            self._next_camera += 1.0 / self.config.camera_hz
            depth = await self.publish_camera()
        if t >= self._next_scene:
            self._next_scene += 1.0 / self.config.scene_hz
            await self.publish_scene(depth)  # a camera frame of this tick lends its depth to perception
        if self.goal is not None and t >= self._next_feedback:
            self._next_feedback += FEEDBACK_PERIOD_S
            await self.bus.publish(
                keys.skill_feedback(self.robot),
                SkillFeedback(
                    goal_id=self.goal.goal_id,
                    skill=self.goal.skill,
                    sim_time=t,
                    elapsed_s=time.perf_counter() - self._goal_wall,
                ),
            )

    async def publish_truth(self) -> None:
        """Where everything really is, on the simulator's keys only."""
        w = self.bs.world
        objects = [
            ObjectPose(name=n, pos=tuple(w.object_pos(n)), quat=tuple(w.object_quat(n)))  # type: ignore[arg-type]
            for n in w.objects
        ]
        await self.bus.publish(
            keys.sim_truth(self.robot),
            SimTruth(robot=self.robot, sim_time=w.time, task_id=self.task_id, objects=objects, held=w.welded),
        )

    async def publish_camera(self) -> np.ndarray:
        """Publish one RGB-D frame; returns its depth, which perception of the same state may reuse."""
        rgb, depth = self.bs.render()
        now = time.time()
        await self.bus.publish(keys.camera_rgb(self.robot), convert.rgb_message(self.bs.jpeg(rgb), FRAME_ID, now))
        await self.bus.publish(keys.camera_depth(self.robot), convert.depth_message(depth, FRAME_ID, now))
        return depth

    async def publish_scene(self, depth: np.ndarray | None = None) -> None:
        """Scene metadata s_t from perception over the frames: what the executor's monitors watch."""
        await self.bus.publish(
            keys.robot_scene(self.robot),
            SceneMetadata(
                robot=self.robot,
                sim_time=self.bs.world.time,
                scene=self.bs.scene.name,
                objects=convert.perceived(self.bs.perceive(depth)),
                depth_noise=self.bs.depth_noise(),
            ),
        )

    async def physics_loop(self) -> None:
        paced = True
        while True:
            # FB_SIM_REALTIME=0 runs as fast as possible while a skill runs; in between, the world goes on in
            # real time (objects still fall, injected anomalies still unfold) instead of freezing.
            should_pace = self.config.realtime or (self.goal is None and not self.referee.active)
            if should_pace and not paced:
                self._sim0, self._wall0 = self.bs.world.time, time.monotonic()
            paced = should_pace
            outcome = self.bs.tick()
            if outcome is not None:
                await self._finish(outcome)
            verdict = self.referee.update()
            if verdict is not None:
                await self._publish_verdict(verdict)
            await self._publish_labels()
            await self._publish_due()
            if paced:
                ahead = (self.bs.world.time - self._sim0) - (time.monotonic() - self._wall0)
                if ahead < -MAX_LAG_S:
                    self._sim0, self._wall0 = self.bs.world.time, time.monotonic()
                await self._sleep_or_wake(max(ahead, 0.0))
            else:
                await asyncio.sleep(0)  # let the bus's callbacks in between ticks

    async def _sleep_or_wake(self, seconds: float) -> None:
        """Sleep until the next tick is due, or until a goal arrives (fast mode starts it at once)."""
        self._wake.clear()
        with contextlib.suppress(TimeoutError):
            await asyncio.wait_for(self._wake.wait(), seconds)
