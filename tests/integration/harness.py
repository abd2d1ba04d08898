"""The cortex's offline programs run by the real HET runner on the real MuJoCo brainstem, in one process.

No bus here: the runner's skill port ticks SimBrainstem directly, and its world view is the executor's own
(services.executor.world) over the scene metadata and robot state robot-sim would publish. The cluster tests
cover the bus.
"""

from __future__ import annotations

import asyncio
import time
from dataclasses import dataclass, field
from typing import Any

from services.executor.het_runner import HetRunner, RunEnd
from services.executor.postconditions import Grip
from services.executor.run import calls_in
from services.executor.world import Beliefs, world_view
from services.planner import baselines
from services.planner.offline import program_for
from shared import convert
from shared.arm.workspace import MAX_RADIUS, WORKSPACE
from shared.messages import SceneMetadata, SkillResult, Workspace
from shared.program import SceneView, extract_program_text, parse_het
from sim import SimBrainstem
from sim.brainstem import SkillOutcome

MAX_TICKS_PER_SKILL = 10_000
ROBOT = "sim"  # the robot id the in-process messages carry


@dataclass
class Episode:
    end: RunEnd
    success: dict[str, Any]
    skills: list[str] = field(default_factory=list)
    program: str = ""
    detections: int = 0  # monitors that fired


class SimSkills:
    """The executor's view of the brainstem, without the bus: skills, and the executor's world view over perception."""

    def __init__(self, bs: SimBrainstem, cancel_lag_s: float = 0.0) -> None:
        """cancel_lag_s: simulated seconds the motion goes on once the runner cancels a skill, as on a loaded
        machine where the cancel reaches a simulation running faster than real time late."""
        self.bs = bs
        self.cancel_lag_s = cancel_lag_s
        self.beliefs = Beliefs()  # what each locate learnt, as the executor keeps it
        self.grip = Grip()  # what the last grasp closed on, as the executor keeps it
        self._view: tuple[float, SceneView] | None = None
        self.calls: list[str] = []

    async def run_skill(self, skill: str, args: dict[str, Any], label: str) -> SkillResult:
        self.calls.append(skill)
        try:
            self.bs.start_skill(skill, dict(args))
        except Exception as exc:  # SkillRefused: the brainstem's readable reason
            return SkillResult(goal_id=label, skill=skill, status="refused", reason=str(exc))
        try:
            for _ in range(MAX_TICKS_PER_SKILL):
                outcome = self.bs.tick()
                if outcome is not None:
                    return self._ended(skill, args, label, outcome)
                await asyncio.sleep(0)  # monitors run between ticks
        except asyncio.CancelledError:
            until = self.bs.world.time + self.cancel_lag_s
            outcome = None
            while self.bs.world.time < until and outcome is None:
                outcome = self.bs.tick()
            if outcome is not None and outcome.status == "succeeded":
                # It finished before the cancel came: done, as the executor's skill client reports it.
                task = asyncio.current_task()
                if task is not None:
                    task.uncancel()
                return self._ended(skill, args, label, outcome)
            self.bs.cancel_skill()
            raise
        self.bs.cancel_skill()
        return SkillResult(goal_id=label, skill=skill, status="failed", reason="did not finish")

    def _ended(self, skill: str, args: dict[str, Any], label: str, outcome: SkillOutcome) -> SkillResult:
        """The result of a skill that ended, with what the executor learns from it (the grip, a locate's pose)."""
        result = SkillResult(
            goal_id=label, skill=skill, status=outcome.status, reason=outcome.reason, data=outcome.data
        )
        if outcome.status == "succeeded":
            self.grip.to_check(skill, args)
        if skill == "locate" and outcome.status == "succeeded":
            scene = self.scene()
            self.beliefs.learn(skill, args, result, self.bs.world.time, scene)
            self._see(scene)  # this tick's frame, seen with what the locate learnt
        return result

    def scene(self) -> SceneMetadata:
        """The scene metadata robot-sim would publish now: perception of the current state."""
        return SceneMetadata(
            robot=ROBOT,
            sim_time=self.bs.world.time,
            objects=convert.perceived(self.bs.perceive()),
            depth_noise=self.bs.depth_noise(),
        )

    def world(self) -> SceneView:
        """The executor's world view (services.executor.world) over the scene metadata and state of now."""
        if self._view is not None and self._view[0] == self.bs.world.time:
            return self._view[1]  # the monitors of one tick share one frame
        return self._see(self.scene())

    def _see(self, scene: SceneMetadata) -> SceneView:
        state = self.bs.robot_state(ROBOT)
        view = world_view(scene, state, self.beliefs, self.grip.holding(state))
        self._view = (scene.sim_time, view)
        return view


async def _nothing(*_: Any, **__: Any) -> None:
    return None


async def run_instruction(
    bs: SimBrainstem,
    scene: str,
    seed: int,
    instruction: str,
    inject: list[dict[str, Any]] | None = None,
    cancel_lag_s: float = 0.0,
    sim_paced: bool = False,
) -> Episode:
    """One episode of the offline program. inject: the simulator's injections (specs, as POST /tasks takes them);
    cancel_lag_s: see SimSkills. sim_paced: the monitors look every `every` simulated seconds, as the executor's do
    (one look a scene), not every `every` seconds of the wall clock (fewer frames on a fast machine, more on a slow
    one): what they see then does not depend on the machine."""
    info = bs.reset(scene, seed)
    if inject:
        bs.schedule_injections(inject)
    objects = [o["name"] for o in info["objects"]]
    text = extract_program_text(program_for(instruction, objects))
    program = parse_het(text, bs.skill_specs(), objects)
    port = SimSkills(bs, cancel_lag_s)

    async def next_world(every: float) -> None:
        since = bs.world.time
        while bs.world.time < since + every - 1e-9:
            await asyncio.sleep(0)  # the skill port ticks meanwhile

    clock = (lambda: bs.world.time) if sim_paced else time.monotonic
    runner = HetRunner(
        program, port.run_skill, port.world, _nothing, clock=clock, next_world=next_world if sim_paced else None
    )
    end = await runner.run()
    # The brain's run is over: the referee judges the scene (a run that ended in an anomaly fails, whatever it finds).
    verdict = bs.judge() if end.status != "anomaly" else None
    success = {"success": verdict.success, "reason": verdict.reason, **verdict.details} if verdict is not None else {}
    if verdict is None:
        success = {"success": False, "reason": str(end.anomaly)}
    return Episode(end=end, success=success, skills=port.calls, program=text, detections=len(runner.detections))


async def run_stepwise(bs: SimBrainstem, scene: str, seed: int, instruction: str, max_steps: int = 80) -> Episode:
    """One step-wise episode (the baseline's, brain option programs=stepwise): the offline planner's next call for the
    scene as perception sees it now and the calls made so far, each run alone by the HET runner, until it says done;
    then the referee judges."""
    info = bs.reset(scene, seed)
    objects = [o["name"] for o in info["objects"]]
    workspace = Workspace(x=WORKSPACE["x"], y=WORKSPACE["y"], z=WORKSPACE["z"], max_radius=MAX_RADIUS)
    port = SimSkills(bs)
    done: list[str] = []
    for _ in range(max_steps):
        now = port.scene()
        seen = {o.name: o.position for o in now.objects}
        extents = {o.name: o.extent for o in now.objects if o.extent is not None}
        text = extract_program_text(baselines.next_step(instruction, objects, done, seen, workspace, extents))
        if text.strip() == "done()":
            verdict = bs.judge()
            success = {"success": verdict.success, "reason": verdict.reason, **verdict.details}
            return Episode(end=RunEnd("done"), success=success, skills=port.calls, program="\n".join(done))
        program = parse_het(text, bs.skill_specs(), objects)
        end = await HetRunner(program, port.run_skill, port.world, _nothing).run()
        step = calls_in(program)
        why = end.anomaly.reason if end.anomaly is not None else ""
        done.append(step if end.status != "anomaly" else f"{step}{baselines.STEP_FAILED}{why}")
    ended = {"success": False, "reason": f"no end after {max_steps} steps"}
    return Episode(end=RunEnd("anomaly"), success=ended, skills=port.calls, program="\n".join(done))
