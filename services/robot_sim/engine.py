"""The brainstem's simulation side: MuJoCo stepped in real time (or as fast as possible), on robot-sim's own thread.

Everything here runs on the one thread of worker.py and is the only code that touches the simulator (physics,
IK, rendering). It keeps the running primitive's goal, the referee, the publishing schedules, the pacing against
the wall clock, and, in the fast mode, the lock-step with the brain (lockstep.py; running a frame ahead: ahead.py);
it hands what it publishes to `emit`. Perception is not here: it is a brain service, fed the camera's frames. It
imports nothing of the bus but keys and messages: core.py turns bus samples and queries into calls of its methods.
"""

from __future__ import annotations

import collections
import logging
import os
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

os.environ.setdefault("MUJOCO_GL", "egl")  # headless rendering; must be set before mujoco is imported

from services.robot_sim.ahead import Done, Emit, Gate
from services.robot_sim.lockstep import Lockstep, Stall
from shared import convert
from shared.arm.frames import ArmFrames
from shared.arm.workspace import MAX_RADIUS
from shared.arm.workspace import WORKSPACE as TOOL_BOX
from shared.bus import keys
from shared.errors import Refused
from shared.jsonable import jsonable_dict
from shared.messages import (
    PRIMITIVE_KINDS,
    AnomalyLabel,
    ArmGoal,
    ArmResult,
    CameraCalibration,
    CameraFrames,
    EStop,
    FoxgloveTime,
    FrameTransform,
    InjectRequest,
    LockstepAck,
    LockstepStall,
    Message,
    ObjectPose,
    RobotInfo,
    RobotState,
    SetupRequest,
    SimInfo,
    SimTruth,
    TaskBegun,
    TaskRefereed,
    Verdict,
    Workspace,
)
from sim import InjectionRefused, SimBrainstem, SkillOutcome, SkillRefused, UnknownScene
from sim.anomalies import anomaly_names
from sim.referee import Judgement, Referee

DEFAULT_SCENE = "block_picking"
FRAME_ID = "overhead_camera"
TRUTH_HZ = 10.0  # ground truth per simulated second, for the recorder and the referee's side
VIZ_HZ = 10.0  # the arm's frames as 3-D (Foxglove) messages, per simulated second
MAX_LAG_S = 0.5  # behind real time by more than this, the sim stops trying to catch up
JUDGED_KEPT = 64  # the latest tasks judged, so none is judged twice (and their verdicts can be asked for)
EARLY_CANCELS_KEPT = 64  # cancels of goals not (yet) running, so a goal its cancel overtook is not started
WORKSPACE = Workspace(x=TOOL_BOX["x"], y=TOOL_BOX["y"], z=TOOL_BOX["z"], max_radius=MAX_RADIUS)

log = logging.getLogger("fb.robot-sim")


@dataclass(frozen=True)
class RobotSimConfig:
    """From the FB_ROBOT_ID and FB_SIM_* settings (their defaults are in shared/settings.py)."""

    robot: str
    width: int  # camera image, pixels
    height: int
    realtime: bool  # False: as fast as the brain allows while a task runs (lock-step, lockstep.py)
    state_hz: float
    camera_hz: float  # JPEG and depth images for people, per simulated second; 0: none
    scene_hz: float  # camera frames for perception per simulated second
    rest_scene_hz: float = 2.0  # camera frames at rest: no task's run going on, no skill moving (see _scene_hz)
    lockstep: bool = True  # in the fast mode: wait for the brain at each frame and result (False: free-running)
    lockstep_timeout_s: float = 10.0  # wall seconds a lock-step member may take to acknowledge a point
    lockstep_ahead: bool = True  # in lock-step: step on to the next frame while the brain works on the last one


@dataclass(frozen=True)
class Announcement:
    """What the robot announces every few seconds, as of the scene loaded now: served from here by the loop,
    so the announcements never wait for the simulation (their timestamps are set when they are sent)."""

    info: RobotInfo
    sim_info: SimInfo
    calibration: CameraCalibration
    camera_pose: dict[str, Any]  # FrameTransform's translation and rotation

    def info_messages(self) -> list[tuple[str, Message]]:
        return [(keys.robot_info(self.info.robot), self.info), (keys.sim_info(self.sim_info.robot), self.sim_info)]

    def camera_messages(self, robot: str, now: float) -> list[tuple[str, Message]]:
        """The camera's intrinsics and its pose, as its driver and the cell's calibration would publish them."""
        stamp = FoxgloveTime.from_seconds(now)
        pose = self.camera_pose
        transform = FrameTransform(timestamp=stamp, parent_frame_id="world", child_frame_id=FRAME_ID, **pose)
        return [
            (keys.camera_calibration(robot), self.calibration.model_copy(update={"timestamp": stamp})),
            (keys.camera_transform(robot), transform),
        ]


class SimEngine:
    """The simulated robot as robot-sim drives it: the controller's primitives as goals with a result, the referee, the
    e-stop, and the streams (state, RGB-D, scene metadata, truth, labels) on the simulated clock."""

    def __init__(self, config: RobotSimConfig, emit: Emit) -> None:
        self.config = config
        self.robot = config.robot
        self._state_seq = 0  # the states reported since start (RobotState.seq)
        self.bs = SimBrainstem(config.width, config.height, perception="none")
        self.goal: ArmGoal | None = None
        self.lockstep = Lockstep(config.lockstep_timeout_s, self._stalled)
        # Running ahead of a frame the brain works on: what is sent meanwhile is held, the brain's commands deferred.
        self.gate = Gate(self.lockstep, emit, config.lockstep_ahead, lambda: self.lockstepping, self._apply)
        self.frames_sent = 0  # camera frames taken for perception (their numbers), captures included
        self.task_id: str | None = None  # the task the current scene was set up for (labels, verdict carry it)
        self.running: str | None = None  # the task whose brain's run is going on here (from begin to its end)
        self.referee = Referee(self.bs)
        self.judged: dict[str, Verdict] = {}  # the latest tasks judged and their verdicts, oldest first
        self.labels: dict[str, list[AnomalyLabel]] = {}  # the latest tasks' injections, oldest first
        self._paced = True
        # A goal and its cancel come on two keys, and the cancel can overtake it (a monitor that fires as the skill
        # starts): the ids of goals cancelled while not running, so that such a goal, when it comes, ends at once.
        self._early_cancels: collections.deque[str] = collections.deque(maxlen=EARLY_CANCELS_KEPT)
        self.bs.reset(DEFAULT_SCENE, 0)
        self.frames = ArmFrames(self.bs.world.model)  # the arm is the same in every scene's model
        self._rebase()
        self.announcement = self._announcement()

    def _rebase(self) -> None:
        """Align the schedules with the sim clock (after start-up and every reset)."""
        t = self.bs.world.time
        self._sim0, self._wall0 = t, time.monotonic()
        self._next_state = t
        self._next_camera = t
        self._next_scene = t
        self._next_truth = t
        self._next_frames = t
        self._idle_until: float | None = None  # the executor waits out a model's latency until then (LockstepAck)
        self._last_state: float | None = None  # the time of the last state sample sent

    def close(self) -> None:
        self.bs.close()

    # ----- pacing and the tick ---------------------------------------------------------------
    @property
    def fast(self) -> bool:
        """FB_SIM_REALTIME=0 and the brain is at work (a task's run, a primitive): the world steps as fast as the
        machine allows, in lock-step with the brain unless FB_SIM_LOCKSTEP=0 (free-running)."""
        return not self.config.realtime and (self.running is not None or self.goal is not None)

    @property
    def lockstepping(self) -> bool:
        """Fast, and every frame and result waits for its acknowledgement (lockstep.py)."""
        return self.config.lockstep and self.fast

    def delay(self) -> float:
        """Seconds of wall time until the next control tick is due; 0 when it is due now."""
        waiting = self.lockstep.remaining()
        self.gate.release()  # once the point it ran ahead of is acknowledged (or given up on: a member stalled)
        if waiting is not None and not self.gate.may_run_ahead():
            return max(waiting, 1e-3)  # an acknowledgement (a command) wakes the thread before
        # The fast mode runs as fast as the brain allows while it is at work (or the referee watches); at rest, the
        # world goes on in real time (objects still fall, injected anomalies still unfold) instead of freezing.
        should_pace = self.config.realtime or (not self.fast and not self.referee.active)
        if should_pace and not self._paced:
            self._sim0, self._wall0 = self.bs.world.time, time.monotonic()
        self._paced = should_pace
        if not should_pace:
            return 0.0
        ahead = (self.bs.world.time - self._sim0) - (time.monotonic() - self._wall0)
        if ahead < -MAX_LAG_S:
            self._sim0, self._wall0 = self.bs.world.time, time.monotonic()
            return 0.0
        return max(ahead, 0.0)

    def tick(self) -> None:
        """One control period: the skill and physics, the referee, labels, and whatever stream is due."""
        self.gate.hold_if_ahead()  # running ahead of an open frame: the brain hears of this tick later
        outcome = self.bs.tick()
        if outcome is not None:
            self._finish(outcome)
        verdict = self.referee.update()
        if verdict is not None:
            self._verdict(verdict)
        for label in self.bs.pop_labels():
            self._emit_label(self._label(label, self.task_id))
        self._publish_due()

    # ----- the controller's primitives (preemptible goals) -------------------------------------
    def start_goal(self, goal: ArmGoal) -> None:
        if goal.goal_id in self._early_cancels:
            self._early_cancels.remove(goal.goal_id)
            self._result(goal, "cancelled", "cancelled before it started (its cancel came first)")
            return
        if self.goal is not None:
            self._result(goal, "refused", f"{self.goal.primitive.kind} is still running; cancel it first")
            return
        try:
            self.bs.start_primitive(goal.primitive)
        except SkillRefused as exc:
            self._result(goal, "refused", exc.reason)
            return
        self.goal = goal
        self._next_scene = min(self._next_scene, self.bs.world.time)  # from rest: a scene at once

    def cancel(self, goal_id: str) -> None:
        if self.goal is not None and self.goal.goal_id == goal_id:
            outcome = self.bs.cancel_skill()
            if outcome is not None:
                self._finish(outcome)
        else:  # not running: it may not have come yet (or it has ended, and its id comes no more)
            self._early_cancels.append(goal_id)

    def estop(self, stop: EStop) -> str | None:
        """Engage or release the emergency stop; returns what changed, for the log ("engaged", "released")."""
        if stop.engaged:
            reason = stop.reason.strip() or "no reason given"
            if self.bs.estopped == reason:
                return None  # already engaged for this (the e-stop goes ahead of the queue and through it)
            outcome = self.bs.estop(reason)
            if outcome is not None:
                self._finish(outcome)
            return "engaged"
        return "released" if self.bs.release_estop() is not None else None

    def _result(self, goal: ArmGoal, status: str, reason: str, outcome: SkillOutcome | None = None) -> None:
        self._point(
            "result",
            keys.arm_result(self.robot),
            ArmResult(
                robot=self.robot,
                goal_id=goal.goal_id,
                kind=goal.primitive.kind,
                status=status,  # type: ignore[arg-type]
                reason=reason,
                peak_force=float(outcome.data.get("peak_force", 0.0)) if outcome else 0.0,
                sim_duration=outcome.sim_duration if outcome else 0.0,
                state=self._robot_state(),
            ),
        )

    # ----- lock-step (lockstep.py; running ahead: ahead.py) ------------------------------------
    def _point(self, kind: str, key: str, msg: ArmResult | CameraFrames) -> None:
        """Send a frame or a result; in lock-step, as a point the simulation waits at until it is acknowledged.
        What the brain sent about the frame before this point (while the simulation ran ahead to here) applies now,
        at this point's tick."""
        self.gate.run_deferred()
        if not self.lockstepping:
            self.emit(key, msg)
            return

        def send(sync: int | None) -> None:
            self.gate.sent(kind, sync)
            self.emit(key, msg.model_copy(update={"sync": sync}))

        self.lockstep.submit(kind, self.bs.world.time, send)

    def emit(self, key: str, msg: Message) -> None:
        self.gate.emit(key, msg)

    def at_point(self, fn: Callable[[], Any], done: Done | None = None) -> None:
        """A command of the brain's: now, or at the next point's tick while the simulation runs ahead (ahead.py)."""
        self.gate.at_point(fn, done)

    def command(self, source: str, fn: Callable[[], None]) -> None:
        """A goal, a cancel or a task's end from `source`, at a point's tick, then counted (LockstepAck.commands)."""
        self.gate.command(source, fn)

    def ack(self, ack: LockstepAck, source: str) -> None:
        """A member's acknowledgement, once the goals and cancels it says it sent before it have come (ahead.py)."""
        self.gate.ack(ack, source)

    def _apply(self, ack: LockstepAck) -> None:
        p = self.lockstep.point
        if ack.member == "executor" and not ack.hold and p is not None and ack.sync >= p.sync:
            # Applied at a point's tick (as a command is), so the frames that follow are the same on any machine: at
            # the rest rate while the executor waits out a model's latency (no monitor looks), one at its end. An
            # acknowledgement of a point gone by (the last episode's) says nothing of now.
            idle = ack.idle_until
            self.at_point(lambda: setattr(self, "_idle_until", idle))
        self.lockstep.ack(ack.member, ack.sync, ack.hold, ack.scene)

    def _stalled(self, stall: Stall) -> None:
        self.emit(
            keys.lockstep_stall(self.robot),
            LockstepStall(
                robot=self.robot,
                member=stall.member,
                sync=stall.sync,
                kind=stall.kind,
                sim_time=stall.sim_time,
                waited_s=stall.waited_s,
            ),
        )

    def _finish(self, outcome: SkillOutcome) -> None:
        goal, self.goal = self.goal, None
        if goal is not None:
            if not goal.watch:  # framed at the rest rate while it moved: the scene it left, ahead of its result
                self._publish_frames(self.bs.render())
                self._next_scene = self.bs.world.time + 1.0 / self._scene_hz()
            self._result(goal, outcome.status, outcome.reason, outcome)

    # ----- tasks: begun (robot), judged (referee) --------------------------------------------
    def judge_last(self, beginning: str) -> str | None:
        """Before another task's scene is loaded, the task of the scene loaded now gets its verdict: the referee
        starts on it (if it has not yet); returns that task's id, None when there is nothing to judge."""
        last = self.task_id
        # Another task begins: the points of the run before are no one's any more (its executor may have died with
        # them unacknowledged, and a new one never saw them); the referee of that run is not kept waiting on them.
        self.lockstep.clear()
        self.gate.release()
        if last is None or last == beginning or last in self.judged:
            return None
        self.running = None  # its run is over (its result never came): the robot is at rest until `beginning` loads
        if not self.referee.active:
            self.referee.begin(last)
        return last

    def load(self, task_id: str, setup: SetupRequest | None) -> TaskBegun:
        """A task begins: the scene set up for it (if any) is loaded. Refused if it cannot be."""
        self.gate.run_deferred()  # the task before's last commands, before its scene goes
        self.gate.release(force=True)  # and what it sent of the scene before, ahead of the new one's
        if setup is None:
            self.task_id = None  # no scene of its own: nothing for the referee to judge
        else:
            if self.goal is not None:
                outcome = self.bs.cancel_skill()
                if outcome is not None:
                    self._finish(outcome)
            try:
                self.bs.reset(
                    setup.scene.name, setup.scene.seed, setup.scene.target, setup.instruction, setup.scene.perturb
                )
                self.bs.schedule_injections([spec.model_dump(exclude_none=True) for spec in setup.inject])
            except (UnknownScene, InjectionRefused) as exc:
                raise Refused(str(exc)) from None
            except (KeyError, ValueError) as exc:
                raise Refused(f"scene {setup.scene.name!r} cannot be loaded: {exc}") from None
            self.task_id = task_id
            self.lockstep.clear()
            self.gate.recount()
            self._rebase()
        self.running = task_id
        self._next_scene = min(self._next_scene, self.bs.world.time)  # from rest: a scene at once
        self.announcement = self._announcement()
        # The calibration too: a perturbed scene's camera reports another one, and perception must have it before
        # the first frame (the announcements repeat it every few seconds, on the wall clock).
        for key, msg in [
            *self.announcement.camera_messages(self.robot, time.time()),
            *self.announcement.info_messages(),
        ]:
            self.emit(key, msg)
        state = self._state_sample()
        return TaskBegun(
            robot=self.robot,
            task_id=task_id,
            sim_time=self.bs.world.time,
            state=state,
            frame=self.frames_sent + 1,
            sync=self.lockstep.begin(self.bs.world.time) if self.lockstepping else None,
        )

    def task_ended(self, task_id: str) -> None:
        """The brain's run of the task set up here has ended: the referee judges the scene now."""
        if task_id == self.running:
            self.running = None
        if task_id == self.task_id and task_id not in self.judged and not self.referee.active:
            self.referee.begin(task_id)

    def _verdict(self, v: Judgement) -> None:
        assert v.task_id is not None
        verdict = Verdict(
            robot=self.robot,
            task_id=v.task_id,
            success=v.success,
            reason=v.reason,
            details=v.details,
            sim_time=v.sim_time,
        )
        self.judged[v.task_id] = verdict
        while len(self.judged) > JUDGED_KEPT:
            self.judged.pop(next(iter(self.judged)))
        self.emit(keys.sim_verdict(self.robot), verdict)

    def refereed(self, task_id: str) -> TaskRefereed:
        """A task's injections and verdict, as published (for a gateway that was down when they were)."""
        return TaskRefereed(task_id=task_id, labels=self.labels.get(task_id, []), verdict=self.judged.get(task_id))

    # ----- queries ---------------------------------------------------------------------------
    def inject(self, req: InjectRequest) -> AnomalyLabel:
        try:
            label = self.bs.inject_now(req.type, dict(req.params))
        except InjectionRefused as exc:
            raise Refused(str(exc)) from None
        self.bs.pop_labels()  # published here, once
        message = self._label(label, req.task_id or self.task_id)
        self._emit_label(message)
        return message

    def _emit_label(self, label: AnomalyLabel) -> None:
        if label.task_id is not None:
            self.labels.setdefault(label.task_id, []).append(label)
            while len(self.labels) > JUDGED_KEPT:
                self.labels.pop(next(iter(self.labels)))
        self.emit(keys.sim_anomaly(self.robot), label)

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

    def capture(self) -> CameraFrames:
        """The camera's next frame, now (a query's: nobody waits on it), after a state sample of its instant. Taken
        at a point's tick (at_point); what was held running ahead to it goes out first, so the frame's state does."""
        frames = self.bs.render()
        self._state_sample()
        self.gate.release(force=True)
        return self._frames_message(frames)

    # ----- streams ---------------------------------------------------------------------------
    def _announcement(self) -> Announcement:
        calibration, pose = self.bs.camera.calibration(0.0, FRAME_ID)
        return Announcement(
            info=RobotInfo(
                robot=self.robot,
                primitives=list(PRIMITIVE_KINDS),
                workspace=WORKSPACE,
                clock="lockstep" if self.config.lockstep and not self.config.realtime else "wall",
            ),
            sim_info=SimInfo(
                robot=self.robot,
                scenes=self.bs.scenes,
                scene=self.bs.scene.name,
                seed=self.bs.seed,
                task_id=self.task_id,
                anomalies=anomaly_names(),
                perturbed=jsonable_dict(self.bs.perturbed),
            ),
            calibration=calibration,
            camera_pose=pose,
        )

    def _publish_due(self) -> None:
        t = self.bs.world.time
        if t >= self._next_state:
            self._next_state += 1.0 / self.config.state_hz
            self._state_sample()
        if t >= self._next_truth:
            self._next_truth += 1.0 / TRUTH_HZ
            self._publish_truth()
        if t >= self._next_frames:
            self._next_frames += 1.0 / VIZ_HZ
            self._publish_arm_frames()
        frames = None
        if t >= self._next_scene:
            self._next_scene += 1.0 / self._scene_hz()
            if self._idle_until is not None and self._idle_until > t:
                self._next_scene = min(self._next_scene, self._idle_until)
            frames = self.bs.render()
            self._publish_frames(frames)
        if self.config.camera_hz > 0 and t >= self._next_camera:
            self._next_camera += 1.0 / self.config.camera_hz
            self._publish_images(frames if frames is not None else self.bs.render())

    def _state_sample(self) -> RobotState:
        """The robot's state now, sent once per instant (the controller's rate, and each frame's instant)."""
        state = self._robot_state()
        if self._last_state != state.sim_time:
            self._last_state = state.sim_time
            self.emit(keys.robot_state(self.robot), state)
        return state

    def _robot_state(self) -> RobotState:
        """The state now, numbered (RobotState.seq: monotonic across scene loads, where the sim clock is not)."""
        self._state_seq += 1
        return self.bs.robot_state(self.robot, seq=self._state_seq)

    def _scene_hz(self) -> float:
        """The camera's frame rate for perception: FB_SIM_SCENE_HZ while a task's run is going on or a watched skill
        moves (monitors look at every scene); at rest, FB_SIM_REST_SCENE_HZ: between tasks, while the referee judges
        one (from the simulator's truth), and while a primitive the brain does not watch moves (ArmGoal.watch false:
        a program without monitors, which reads the scene between skills), nobody acts on what the camera sees, and
        rendering and perception are most of what a simulated second costs."""
        rest = min(self.config.rest_scene_hz, self.config.scene_hz)
        if self._idle_until is not None and self.bs.world.time < self._idle_until - 1e-9:
            return rest  # the executor waits out a model's latency: no monitor looks (LockstepAck.idle_until)
        if self.goal is not None:
            return self.config.scene_hz if self.goal.watch else rest
        return self.config.scene_hz if self.running is not None else rest

    def _publish_arm_frames(self) -> None:
        """The arm's links and tool, posed from its joint readings and finger opening (what its driver reports)."""
        w = self.bs.world
        opening, _, _ = self.bs.gripper_signals()
        stamp = FoxgloveTime.from_seconds(time.time())
        for msg in convert.transforms(self.frames.frames(w.arm_q().tolist(), opening), stamp):
            self.emit(keys.robot_transforms(self.robot), msg)

    def _publish_truth(self) -> None:
        """Where everything really is, on the simulator's keys only: poses, and the same as a 3-D scene."""
        w = self.bs.world
        objects = [
            ObjectPose(name=n, pos=tuple(w.object_pos(n)), quat=tuple(w.object_quat(n)))  # type: ignore[arg-type]
            for n in w.objects
        ]
        self.emit(
            keys.sim_truth(self.robot),
            SimTruth(robot=self.robot, sim_time=w.time, task_id=self.task_id, objects=objects, held=w.welded),
        )
        stamp = FoxgloveTime.from_seconds(time.time())
        self.emit(keys.sim_truth_3d(self.robot), convert.truth_scene(w.shapes(), stamp))

    def _frames_message(self, frames: tuple[np.ndarray, np.ndarray]) -> CameraFrames:
        self.frames_sent += 1
        rgb, depth = frames
        return convert.frames_message(self.robot, self.frames_sent, self.bs.world.time, rgb, depth, FRAME_ID)

    def _publish_frames(self, frames: tuple[np.ndarray, np.ndarray]) -> None:
        """One camera frame for perception, after a state sample of its instant (the self-mask poses the arm's model
        at its joints): in lock-step, a point the simulation waits at until perception and the executor are done."""
        self._state_sample()
        self._point("frame", keys.camera_frames(self.robot), self._frames_message(frames))

    def _publish_images(self, frames: tuple[np.ndarray, np.ndarray]) -> None:
        """The frame as images for people (the dashboard, Foxglove): JPEG colour and 16-bit millimetre depth."""
        rgb, depth = frames
        now = time.time()
        self.emit(keys.camera_rgb(self.robot), convert.rgb_message(self.bs.jpeg(rgb), FRAME_ID, now))
        self.emit(keys.camera_depth(self.robot), convert.depth_message(depth, FRAME_ID, now))
