"""The brainstem's service core: speaks the robot's keys, and hands the simulation to its own thread.

As the robot (fb/robot/<r>/...), what a real UR5e, its gripper and camera would: state, RGB-D frames (streamed,
and the next one on request), each of the controller's primitives as a preemptible goal with a result, the
e-stop, and the beginning of each task; in the fast mode, the lock-step acknowledgements (lockstep.py). As the
simulator (fb/sim/<r>/..., which the brain never reads): the scene and anomalies set up for a task (loaded when the
task begins), anomaly injection and its labels, the true poses, and the referee's verdict on each task once the
brain's run has ended.

Physics, IK and rendering run on one thread (worker.py drives engine.py); this loop only routes:
a goal, a cancel or a query becomes a command to that thread, an e-stop goes ahead of every queued command,
and the announcements are sent from what the engine last said of its scene, without waiting for it.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import os
import time

# the engine comes first: it sets MUJOCO_GL before MuJoCo is imported
from services.robot_sim.engine import DEFAULT_SCENE, RobotSimConfig, SimEngine
from services.robot_sim.lockstep import MEMBERS
from services.robot_sim.worker import SimWorker
from shared.bus import Bus, Envelope, Role, keys
from shared.errors import Refused
from shared.messages import (
    AnomalyLabel,
    ArmCancel,
    ArmGoal,
    BeginTask,
    CameraFrames,
    CaptureRequest,
    EStop,
    InjectRequest,
    LockstepAck,
    Message,
    SetupReply,
    SetupRequest,
    TaskBegun,
    TaskQuery,
    TaskRefereed,
    TaskResult,
    Verdict,
)
from sim import UnknownScene
from sim.anomalies import anomaly_names
from sim.scenes import get_scene

__all__ = ["RobotSim", "RobotSimConfig"]

log = logging.getLogger("fb.robot-sim")

INFO_PERIOD_S = 2.0
MAX_PENDING_SETUPS = 256  # scenes set up for tasks that have not begun yet


class RobotSim:
    """The brainstem on the bus: MuJoCo on its own thread, the controller's primitives as preemptible goals."""

    ROLE = Role.SIMULATOR  # fb/sim/** is its own

    def __init__(self, bus: Bus, config: RobotSimConfig) -> None:
        self.bus = bus
        self.config = config
        self.robot = config.robot
        self.worker: SimWorker[SimEngine] = SimWorker(self._publish, on_error=self._simulation_failed)
        self.setups: dict[str, SetupRequest] = {}  # set up, not begun yet, by task id
        self.verdicts: list[str] = []  # the tasks whose verdict has been published (the latest few)
        self._verdict = asyncio.Event()
        self._engine: SimEngine | None = None
        self._tasks: list[asyncio.Task[None]] = []
        self._members: dict[str, set[str]] = {}  # lock-step members' processes alive, by their liveliness tokens

    @staticmethod
    def _simulation_failed(why: str) -> None:
        """The simulation thread died: a robot-sim that answers nothing must not look alive. The process ends at
        once (its liveliness token goes with it, so tasks on it fail naming robot-sim) and the supervisor
        starts a fresh one."""
        log.critical("the simulation thread stopped (%s): robot-sim exits to be restarted", why)
        logging.shutdown()
        os._exit(70)  # EX_SOFTWARE

    @property
    def engine(self) -> SimEngine:
        if self._engine is None:
            raise RuntimeError("robot-sim has not started")
        return self._engine

    @property
    def task_id(self) -> str | None:
        """The task the scene loaded now was set up for (None: a scene of no task's own)."""
        return self.engine.task_id

    async def start(self) -> None:
        config = self.config
        self._engine = await self.worker.start(lambda emit: SimEngine(config, emit))
        self.bus.subscribe(keys.arm_goal(self.robot), self.on_goal)
        self.bus.subscribe(keys.arm_cancel(self.robot), self.on_cancel)
        self.bus.subscribe(keys.robot_estop(self.robot), self.on_estop)
        self.bus.subscribe(keys.lockstep_ack(self.robot), self.on_ack)
        self.bus.subscribe(keys.task_result(keys.ANY_TASK), self.on_task_result)
        self.bus.serve(keys.robot_begin(self.robot), BeginTask, self.on_begin)
        self.bus.serve(keys.camera_capture(self.robot), CaptureRequest, self.on_capture)
        self.bus.serve(keys.sim_setup(self.robot), SetupRequest, self.on_setup)
        self.bus.serve(keys.sim_inject(self.robot), InjectRequest, self.on_inject)
        self.bus.serve(keys.sim_refereed(self.robot), TaskQuery, self.on_refereed_query)
        self.bus.watch_alive(keys.ALL_SERVICE_TOKENS, self._on_token)
        self._tasks = [asyncio.create_task(self.info_loop())]
        log.info(
            "robot %s: scene %s, %s",
            self.robot,
            DEFAULT_SCENE,
            "real time" if self.config.realtime else "as fast as possible",
        )

    async def stop(self) -> None:
        for t in self._tasks:
            t.cancel()
        for t in self._tasks:
            with contextlib.suppress(asyncio.CancelledError):
                await t
        await self.worker.stop()

    async def _publish(self, key: str, msg: Message) -> None:
        """Everything the engine sends goes out here, in the order it was sent."""
        await self.bus.publish(key, msg)
        if isinstance(msg, Verdict):
            self.verdicts = [*self.verdicts[-63:], msg.task_id]
            self._verdict.set()

    # -- the controller's primitives (preemptible goals) and the e-stop
    async def on_goal(self, env: Envelope) -> None:
        goal = env.decode(ArmGoal)
        source = _source(env)
        # At a point's tick (SimEngine.at_point); counted once applied (LockstepAck.commands)
        self.worker.post(lambda e: e.command(source, lambda: e.start_goal(goal)))

    async def on_ack(self, env: Envelope) -> None:
        ack = env.decode(LockstepAck)
        source = _source(env)
        self.worker.post(lambda e: e.ack(ack, source))

    def _on_token(self, key: str, alive: bool) -> None:
        """A service's liveliness token came or went: a lock-step member none of whose processes is left is given up
        on at once (a fleet's other robots' executors keep it waited for, and its timeout then applies)."""
        parts = key.split("/")
        if len(parts) != 4 or parts[2] not in MEMBERS:
            return
        member, instance = parts[2], parts[3]
        instances = self._members.setdefault(member, set())
        had = bool(instances)
        (instances.add if alive else instances.discard)(instance)
        if had and not instances:
            self.worker.post(lambda e: e.lockstep.gone(member))
        elif instances and not had:
            self.worker.post(lambda e: e.lockstep.back(member))

    async def on_cancel(self, env: Envelope) -> None:
        cancel = env.decode(ArmCancel)
        source = _source(env)
        self.worker.post(lambda e: e.command(source, lambda: e.cancel(cancel.goal_id)))

    async def on_estop(self, env: Envelope) -> None:
        stop = env.decode(EStop)

        def apply(e: SimEngine) -> None:
            changed = e.estop(stop)
            if changed == "engaged":
                log.warning("emergency stop: %s", stop.reason or "no reason given")
            elif changed == "released":
                log.info("emergency stop released")

        if stop.engaged:
            self.worker.halt(apply)  # before the next tick, whatever waits in the queue
        self.worker.post(apply)  # and in order with the goals and releases around it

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
            for axis, (lo, hi) in (spec.region or {}).items():
                if not lo <= hi:
                    raise Refused(
                        f"injection {i}: region {axis} must be [lo, hi] with lo <= hi (metres), got {[lo, hi]}"
                    )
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
        last = await self.worker.call(lambda e: e.judge_last(req.task_id))
        while last is not None and last not in self.verdicts:
            self._verdict.clear()
            await self._verdict.wait()
        setup = self.setups.pop(req.task_id, None)
        return await self.worker.call(lambda e: e.load(req.task_id, setup))

    async def on_task_result(self, env: Envelope) -> None:
        """The brain's run of the task set up here has ended: the referee judges the scene now."""
        result = env.decode(TaskResult)
        source = _source(env)
        # Counted as a goal is (LockstepAck.commands), and applied at a point's tick as one is
        self.worker.post(lambda e: e.command(source, lambda: e.task_ended(result.task_id)))

    # -- queries
    async def on_inject(self, req: InjectRequest) -> AnomalyLabel:
        return await self.worker.call(lambda e: e.inject(req))

    async def on_capture(self, req: CaptureRequest) -> CameraFrames:
        log.debug("a frame is asked for%s", f": {req.reason}" if req.reason else "")
        return await self.worker.call_at_point(lambda e: e.capture())

    async def on_refereed_query(self, query: TaskQuery) -> TaskRefereed:
        return await self.worker.call(lambda e: e.refereed(query.task_id))

    # -- announcements
    async def info_loop(self) -> None:
        """The camera's calibration and the robot's info every few seconds, from what the engine last said of its
        scene: they never wait for the simulation thread."""
        while True:
            a = self.engine.announcement
            for key, msg in [*a.camera_messages(self.robot, time.time()), *a.info_messages()]:
                await self.bus.publish(key, msg)
            await asyncio.sleep(INFO_PERIOD_S)


def _source(env: Envelope) -> str:
    """Who sent a sample (its attachment's "service/instance"): a lock-step member's goals and acknowledgements come
    from one session."""
    return env.meta.source if env.meta is not None else ""
