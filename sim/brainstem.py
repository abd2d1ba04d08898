"""SimBrainstem: the MuJoCo implementation of the brainstem API (scenes, ticks, skills, state, camera).

Besides the skills it owns the safety layer (sim.safety: limits on every arm command, the
arm-table contact stop, the emergency stop) and anomaly injection (sim.anomalies.injection: scheduled or
direct injections that fire inside tick(), with ground-truth labels).
"""

from __future__ import annotations

from collections.abc import Generator
from dataclasses import dataclass, field

import numpy as np

from services.executor.skills import SKILLS, Arm, Done, skill_specs, validate_params
from services.executor.skills.beliefs import Belief, Grasp
from services.executor.skills.runner import Request, SkillRun
from shared import convert
from shared.arm.kinematics import IKSolver
from shared.arm.poses import rotvec_of
from shared.arm.workspace import WORKSPACE
from shared.jsonable import jsonable_dict
from shared.messages import Perturb, RobotState, SkillSpec
from shared.messages.arm import ArmResult, Primitive
from sim import controller, perturb
from sim import robot_model as rm
from sim.anomalies import anomaly_specs
from sim.anomalies.injection import Injector
from sim.errors import InjectionRefused, SkillRefused
from sim.perception import Camera
from sim.referee import JUDGE_TIMEOUT_S, Judgement, Referee
from sim.safety import TableGuard, limit_command, speed_violation
from sim.scenes import get_scene, scene_names
from sim.scenes.base import HoldTracker, Scene
from sim.world import PHYSICS_DT, World

# The gripper's object detection: a finger faster than this (m/s) is moving; within this (m, half-opening) of its
# command it is at position; stopped further out, something stops it.
FINGER_MOVING = 0.005
FINGER_AT_TARGET = 0.0015
CONTROL_SUBSTEPS = 10  # physics steps per control tick: a skill's generator advances once a tick (20 ms)
CONTROL_DT = CONTROL_SUBSTEPS * PHYSICS_DT


@dataclass
class SkillOutcome:
    name: str
    status: str  # "succeeded" | "failed" | "cancelled"
    reason: str = ""
    data: dict = field(default_factory=dict)
    sim_duration: float = 0.0

    def to_dict(self) -> dict:
        return {
            "name": self.name,
            "status": self.status,
            "reason": self.reason,
            "data": jsonable_dict(self.data),
            "sim_duration": self.sim_duration,
        }


@dataclass
class _Active:
    """The running skill: the brain's skill library driven here, in the same process, against this controller."""

    name: str
    run: SkillRun | None  # None: one primitive of the controller's, asked for on its own
    t0: float
    next: Request | Done  # what the skill asked for last (a primitive not started yet), or how it ended
    primitive: Generator[None, None, controller.Outcome] | None = None  # the controller's, running (a.next's)


class SimBrainstem:
    """Simulated robot: load a scene, tick physics, run one preemptible skill at a time."""

    def __init__(
        self, width: int = 320, height: int = 240, control_substeps: int = CONTROL_SUBSTEPS, perception: str = "rgbd"
    ) -> None:
        self.width, self.height = width, height
        self.perception = perception  # "rgbd": the RGB-D pipeline (services.perception); "oracle": segmentation
        self.substeps = control_substeps
        self.control_dt = control_substeps * PHYSICS_DT
        self.ik = IKSolver()
        self._worlds: dict[str, tuple[World, Camera | None]] = {}
        self._guards: dict[str, TableGuard] = {}
        self._world: World | None = None
        self._scene: Scene | None = None
        self._seed: int | None = None
        self._perturbation: Perturb | None = None
        self.perturbed: dict[str, object] = {}  # what this episode's perturbation drew (sim.perturb)
        self._active: _Active | None = None
        self._tracker = HoldTracker(0.5)
        self.arm = Arm(ik=self.ik)  # what the skills know of the robot: its state, the located objects, the grasp
        self.last_outcome: SkillOutcome | None = None
        self._estop: str | None = None
        self.safety_stop: str | None = None  # the last automatic safety stop this episode
        self.injector = Injector(self)

    # ----- scenes ----------------------------------------------------------------------------
    @property
    def scenes(self) -> list[str]:
        return scene_names()

    def reset(
        self,
        scene: str,
        seed: int,
        target: str | None = None,
        instruction: str | None = None,
        perturbation: Perturb | None = None,
    ) -> dict:
        """Load (or reuse) the scene's world and randomise it from seed. Raises UnknownScene.

        The success predicate is about `target`, else the object the instruction names, else the scene's default.
        perturbation: how the scene differs from its model (sim.perturb); what it drew is in `perturbed`.
        """
        sc = get_scene(scene).for_task(target, instruction)
        if scene not in self._worlds:
            self._worlds[scene] = (World(sc.objects, self.width, self.height), None)
            self._guards[scene] = TableGuard(self._worlds[scene][0])
        self._world, cam = self._worlds[scene]
        if cam is not None:
            cam.reset()  # no noise, no tracks: a new episode
        self._guards[scene].reset()
        self._scene, self._seed = sc, int(seed)
        self._active = None
        self.arm.reset()
        self.last_outcome = None
        self.safety_stop = None
        self.injector.reset(int(seed))  # an episode starts with no injections scheduled
        self._world.reset(sc, np.random.default_rng(int(seed)))
        self._perturbation = perturbation
        self.perturbed = perturb.apply(self._world, perturbation, int(seed))
        if cam is not None:
            self._calibrate(cam)
        self._tracker = HoldTracker(sc.hold_duration)
        self._tracker.update(sc.check(self._world), self._world.time)
        info = sc.info(int(seed))
        info.update(control_dt=self.control_dt, workspace={k: list(v) for k, v in WORKSPACE.items()})
        return info

    @property
    def world(self) -> World:
        if self._world is None:
            raise RuntimeError("no scene loaded: call reset(scene, seed) first")
        return self._world

    @property
    def scene(self) -> Scene:
        if self._scene is None:
            raise RuntimeError("no scene loaded: call reset(scene, seed) first")
        return self._scene

    @property
    def seed(self) -> int | None:
        """The seed the scene was loaded with (None before a reset)."""
        return self._seed

    @property
    def camera(self) -> Camera:
        name = self.scene.name
        w, cam = self._worlds[name]
        if cam is None:  # created lazily and once per world: a Renderer costs ~0.4 s
            cam = Camera(w, self.width, self.height, self.perception)
            self._worlds[name] = (w, cam)
            self._calibrate(cam)
        return cam

    def _calibrate(self, cam: Camera) -> None:
        """The calibration the camera reports this episode (off from the truth under a perturbation)."""
        cam.reported, drawn = perturb.reported_calibration(cam.calib, self._perturbation, self._seed or 0)
        self.perturbed.update(drawn)

    # ----- time ------------------------------------------------------------------------------
    def tick(self) -> SkillOutcome | None:
        """One control period: advance the active skill, then physics. Returns a finished outcome."""
        w = self.world
        outcome = None
        if self._active is not None:
            try:
                done = self._advance(self._active)
            except Exception as e:  # a bug in the controller must not wedge the tick loop of the service
                done = ("failed", f"internal error in the controller: {type(e).__name__}: {e}", {})
            if done is not None:
                outcome = self._finish(*done)
        w.step(self.substeps)
        why = self._guards[self.scene.name].violation() or speed_violation(w)
        if why:  # an arm link on the table, a joint too fast: stop whatever moves it, hold
            self.safety_stop = why
            if self._active is not None:
                self._close(self._active)
                outcome = self._finish("failed", why, {})
            self.hold_arm()
        self.injector.update(w.time)
        self._tracker.update(self.scene.check(w), w.time)
        return outcome

    def _answer(self, run: SkillRun, reply: ArmResult | None) -> Request | Done:
        """Step the skill with this reply, answering its looks at once (perception of this state)."""
        nxt = run.step(reply)
        while isinstance(nxt, Request) and nxt.is_look:
            nxt = run.step(self.perceive())
        return nxt

    def _advance(self, a: _Active) -> Done | None:
        """Run the skill's current primitive one tick; when it ends, the skill's next one starts in the same tick
        (as one generator would). How the skill ended, once it has."""
        while True:
            if a.primitive is None:
                if not isinstance(a.next, Request):
                    return a.next
                a.primitive = controller.run(self, a.next.what)
            try:
                next(a.primitive)
                return None
            except StopIteration as stop:
                out: controller.Outcome = stop.value
            a.primitive = None
            if a.run is None:
                return (out.status, out.reason, {"peak_force": out.peak_force})
            assert isinstance(a.next, Request)  # the request of the primitive that just ended
            result = ArmResult(
                robot="",
                goal_id="",
                kind=a.next.what.kind,
                status=out.status,  # type: ignore[arg-type]
                reason=out.reason,
                peak_force=out.peak_force,
                state=self.robot_state(),
            )
            a.next = self._answer(a.run, result)

    @staticmethod
    def _close(a: _Active) -> None:
        if a.primitive is not None:
            a.primitive.close()
        if a.run is not None:
            a.run.close()

    def _finish(self, status: str, reason: str, data: dict) -> SkillOutcome:
        a = self._active
        assert a is not None
        self._active = None
        out = SkillOutcome(a.name, status, reason, jsonable_dict(data), self.world.time - a.t0)
        self.last_outcome = out
        return out

    # ----- skills ----------------------------------------------------------------------------
    @staticmethod
    def skill_specs() -> list[SkillSpec]:
        return skill_specs()

    @property
    def active_skill(self) -> str | None:
        return None if self._active is None else self._active.name

    def start_skill(self, name: str, params: dict | None = None) -> None:
        """Validate and start a skill; raises SkillRefused(reason) without changing anything."""
        w = self.world
        if self._estop is not None:
            raise SkillRefused(f"emergency stop engaged: {self._estop}; call release_estop() first")
        if self._active is not None:
            raise SkillRefused(f"skill {self._active.name!r} is still running; cancel it first")
        sk = SKILLS.get(name)
        if sk is None:
            raise SkillRefused(f"unknown skill {name!r}; known skills: {', '.join(SKILLS)}")
        if params is None:
            params = {}
        if not isinstance(params, dict):
            raise SkillRefused(f"parameters must be a mapping, got {type(params).__name__}")
        # What a skill may name: what perception can (the known objects, and the unknown ones it has seen).
        args = validate_params(sk, params, self.camera.nameable())
        self.arm.state = self.robot_state()
        run = SkillRun(self.arm, sk, args)  # SkillRefused: refused, nothing changed
        nxt = self._answer(run, None)  # it checks, plans and looks up to its first motion: refused there too
        self._active = _Active(name, run, w.time, nxt)

    def start_primitive(self, primitive: Primitive) -> None:
        """Start one of the controller's primitives (shared.messages.arm); it ends "arrived", "stopped" or
        "failed" (SkillOutcome.status), its data the peak wrist force. SkillRefused while anything runs."""
        w = self.world
        if self._estop is not None:
            raise SkillRefused(f"emergency stop engaged: {self._estop}; release it first")
        if self._active is not None:
            raise SkillRefused(f"{self._active.name} is still running; cancel it first")
        self._active = _Active(primitive.kind, None, w.time, Request(primitive))

    def judge(self, timeout: float = JUDGE_TIMEOUT_S, max_ticks: int = 5000) -> Judgement:
        """Tick until the referee has judged the scene's success predicate (tests and scripts; the robot-sim
        service runs its referee in its own loop)."""
        referee = Referee(self)
        referee.begin(None, timeout)
        for _ in range(max_ticks):
            verdict = referee.update()
            if verdict is not None:
                return verdict
            self.tick()
        raise RuntimeError(f"the referee did not judge within {max_ticks} ticks")

    def run_skill(self, name: str, params: dict | None = None, max_ticks: int = 5000) -> SkillOutcome:
        """Start a skill and tick until it finishes (scripts and tests; the service ticks itself)."""
        self.start_skill(name, params)
        for _ in range(max_ticks):
            out = self.tick()
            if out is not None:
                return out
        self.cancel_skill()
        raise RuntimeError(f"skill {name!r} did not finish within {max_ticks} ticks")

    def cancel_skill(self) -> SkillOutcome | None:
        """Stop the active skill now; the arm holds where it is. None if nothing was running."""
        if self._active is None:
            return None
        self._close(self._active)
        if self.gripper_signals()[2] != "object_detected":
            self.grasped = None  # nothing between the fingers: whatever a grasp took is not held
        self.hold_arm()
        return self._finish("cancelled", "cancelled by request", {})

    def command_arm(self, q: np.ndarray) -> None:
        """Send an arm joint target. Joint and speed limits are enforced here, whatever produced it
        (sim.safety.limit_command)."""
        w = self.world
        w.data.ctrl[w.arm_act] = limit_command(w, q, w.data.ctrl[w.arm_act].copy(), self.control_dt)

    def hold_arm(self) -> None:
        """Command the arm to stay where it is now (always within limits: it only brakes)."""
        w = self.world
        w.data.ctrl[w.arm_act] = w.arm_q()

    # ----- emergency stop --------------------------------------------------------------------
    def estop(self, reason: str = "") -> SkillOutcome | None:
        """Halt at once: fail the active skill ("emergency stop: ..."), hold the arm and fingers
        where they are (a held object stays held), refuse new skills until release_estop()."""
        reason = str(reason).strip() or "no reason given"
        self._estop = reason
        w = self.world
        out = None
        if self._active is not None:
            self._close(self._active)
            out = self._finish("failed", f"emergency stop: {reason}", {})
        self.hold_arm()
        if w.welded is None:  # fingers stop where they are (a weld keeps a held object held)
            w.data.ctrl[w.grip_act] = w.data.qpos[w.finger_qadr]
        return out

    def release_estop(self) -> str | None:
        """Clear the emergency stop; returns the reason it was engaged for (None if it was not)."""
        reason, self._estop = self._estop, None
        return reason

    @property
    def estopped(self) -> str | None:
        return self._estop

    # ----- anomaly injection -----------------------------------------------------------------
    def schedule_injections(self, specs: list[dict]) -> None:
        """Queue injections for this episode (see sim.anomalies.injection); InjectionRefused if any is bad."""
        if self._world is None:
            raise InjectionRefused("no scene loaded: call reset(scene, seed) first")
        self.injector.schedule(specs)

    def inject_now(self, type: str, params: dict | None = None) -> dict:
        """Inject an anomaly at once; returns its label. InjectionRefused if the request is bad."""
        if self._world is None:
            raise InjectionRefused("no scene loaded: call reset(scene, seed) first")
        return self.injector.inject_now(type, params)

    def pop_labels(self) -> list[dict]:
        """Ground-truth labels of the injections fired since the last call."""
        return self.injector.pop_labels()

    @property
    def injected(self) -> list[dict]:
        """Every injection label of this episode."""
        return list(self.injector.injected)

    @staticmethod
    def anomaly_specs() -> list[dict]:
        return anomaly_specs()

    @property
    def beliefs(self) -> dict[str, Belief]:
        """What locate learnt of each object (the skills' Arm keeps it)."""
        return self.arm.beliefs

    @property
    def grasped(self) -> Grasp | None:
        """What grasp learnt about the held object, for placing (the skills' Arm keeps it)."""
        return self.arm.grasped

    @grasped.setter
    def grasped(self, g: Grasp | None) -> None:
        self.arm.grasped = g

    # ----- observation -----------------------------------------------------------------------
    def gripper_signals(self) -> tuple[float, float, str]:
        """What the gripper reports, as a Robotiq 2F-85 does: finger opening (m), the commanded opening (m), and
        its object detection (gOBJ): "moving", "stopped_opening" (stopped by contact while opening),
        "object_detected" (stopped by contact while closing, short of the commanded position) or "at_position".

        From the finger joint alone (its position, speed and command), as a real gripper measures it.
        """
        w = self.world
        q, target = float(w.data.qpos[w.finger_qadr]), float(w.data.ctrl[w.grip_act])
        speed = abs(float(w.data.qvel[w.finger_vadr]))
        if speed > FINGER_MOVING:
            status = "moving"
        elif abs(q - target) <= FINGER_AT_TARGET:
            status = "at_position"
        else:
            status = "object_detected" if q > target else "stopped_opening"
        return 2.0 * q, 2.0 * target, status

    def robot_state(self, robot: str = "", seq: int | None = None) -> RobotState:
        """What the arm's controller, the gripper and the wrist's sensor report (RTDE's and the 2F-85's fields);
        seq: the sample's number (RobotState.seq)."""
        w = self.world
        opening, target, status = self.gripper_signals()
        return RobotState(
            robot=robot,
            sim_time=w.time,
            joints=w.arm_q().tolist(),
            gripper=opening,
            gripper_target=target,
            gripper_status=status,  # type: ignore[arg-type]
            tcp=tuple(w.tcp_pos().tolist()),
            tcp_rotvec=tuple(rotvec_of(w.tcp_mat()).tolist()),
            force=w.external_force(),
            skill=self.active_skill,
            velocities=w.arm_qvel().tolist(),
            estop=self._estop,
            safety="emergency_stop" if self._estop is not None else "normal",
            seq=seq,
        )

    def state(self) -> dict:
        """The robot's state, and (under "objects" and "holding") the simulator's truth beside it."""
        w = self.world
        opening, target, status = self.gripper_signals()
        return {
            "time": w.time,
            "scene": self.scene.name,
            "seed": self._seed,
            "joint_names": list(rm.ARM_JOINTS),
            "joint_positions": w.arm_q().tolist(),
            "joint_velocities": w.arm_qvel().tolist(),
            "gripper_opening": opening,
            "gripper_target": target,
            "gripper_status": status,
            "tcp_position": w.tcp_pos().tolist(),
            "objects": {
                n: {"position": w.object_pos(n).tolist(), "quat": w.object_quat(n).tolist()} for n in w.objects
            },
            "holding": w.holding(),
            "active_skill": self.active_skill,
            "beliefs": jsonable_dict({n: b.to_dict() for n, b in self.beliefs.items()}),
            "estop": self._estop,
            "safety_stop": self.safety_stop,
        }

    def render(self) -> tuple[np.ndarray, np.ndarray]:
        """One frame of the overhead camera, as it delivers it (noise included): RGB uint8 (H, W, 3), depth float32
        metres (H, W)."""
        return self.camera.take()

    def perceive(self, frames: tuple[np.ndarray, np.ndarray] | None = None) -> list[dict]:
        """What the brain's perception makes of a frame taken now (or of `frames`, a render() of this state)."""
        return self.camera.perceive(frames)

    def depth_noise(self) -> float | None:
        """The last perceived frame's quality: RMS residual (m) of the table's points from its plane."""
        return self.camera.depth_noise

    @staticmethod
    def jpeg(rgb: np.ndarray, quality: int = 85) -> bytes:
        return convert.jpeg(rgb, quality)

    def success(self) -> dict:
        t = self.world.time
        r = self._tracker.result(t)
        r["time"] = t
        r["time_limit"] = self.scene.time_limit
        r["time_exceeded"] = t > self.scene.time_limit
        return jsonable_dict(r)

    def close(self) -> None:
        for _, cam in self._worlds.values():
            if cam is not None:
                cam.close()
        self._worlds.clear()
        self._world = None
