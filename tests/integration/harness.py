"""The cortex's offline programs run by the real HET runner on the real MuJoCo brainstem, in one process.

No bus here: the runner's skill port ticks SimBrainstem directly and its world view comes from perception,
as the executor's does from robot-sim's scene metadata. The cluster tests cover the bus.
"""

from __future__ import annotations

import asyncio
from dataclasses import dataclass, field
from typing import Any

from services.executor.core import MIN_VISIBLE_FRACTION
from services.executor.het_runner import HetRunner, RunEnd
from services.planner.offline import program_for
from shared.messages import SkillResult
from shared.program import SceneView, extract_program_text, parse_het
from sim import SimBrainstem

MAX_TICKS_PER_SKILL = 10_000


@dataclass
class Episode:
    end: RunEnd
    success: dict[str, Any]
    skills: list[str] = field(default_factory=list)
    program: str = ""
    detections: int = 0  # monitors that fired


class SimSkills:
    """The executor's view of the brainstem, without the bus: skills, perception, the expected poses."""

    def __init__(self, brain: SimBrainstem) -> None:
        self.brain = brain
        self.expected: dict[str, tuple[float, float, float]] = {}
        self.located_scene: dict[str, dict[str, tuple[float, float, float]]] = {}
        self.located_pixels: dict[str, int] = {}
        self._view: tuple[float, SceneView] | None = None
        self.calls: list[str] = []

    async def run_skill(self, skill: str, args: dict[str, Any], label: str) -> SkillResult:
        self.calls.append(skill)
        try:
            self.brain.start_skill(skill, dict(args))
        except Exception as exc:  # SkillRefused: the brainstem's readable reason
            return SkillResult(goal_id=label, skill=skill, status="refused", reason=str(exc))
        try:
            for _ in range(MAX_TICKS_PER_SKILL):
                outcome = self.brain.tick()
                if outcome is not None:
                    if skill == "locate" and outcome.status == "succeeded":
                        p = outcome.data["position"]
                        self.expected[str(args["object"])] = (p[0], p[1], p[2])
                        self.located_pixels[str(args["object"])] = int(outcome.data.get("pixels", 0))
                        self._view = None
                        self.located_scene[str(args["object"])] = dict(self.world().positions)
                    return SkillResult(
                        goal_id=label, skill=skill, status=outcome.status, reason=outcome.reason, data=outcome.data
                    )
                await asyncio.sleep(0)  # monitors run between ticks
        except asyncio.CancelledError:
            self.brain.cancel_skill()
            raise
        self.brain.cancel_skill()
        return SkillResult(goal_id=label, skill=skill, status="failed", reason="did not finish")

    def world(self) -> SceneView:
        """As the executor's world view: an object seen with far fewer pixels than at its locate is not trusted."""
        t = self.brain.world.time
        if self._view is not None and self._view[0] == t:
            return self._view[1]  # the monitors of one tick share one frame
        positions = {
            o["name"]: tuple(o["position"])
            for o in self.brain.perceive()
            if o["pixels"] >= MIN_VISIBLE_FRACTION * self.located_pixels.get(o["name"], 0)
        }
        state = self.brain.state()
        view = SceneView(
            positions=positions,  # type: ignore[arg-type]
            holding=state["holding"],
            gripper=state["gripper_opening"],
            tcp=tuple(state["tcp_position"]),  # type: ignore[arg-type]
            expected=dict(self.expected),
            located_scene=dict(self.located_scene),
            depth_noise=self.brain.depth_noise(),
        )
        self._view = (t, view)
        return view


async def _nothing(*_: Any, **__: Any) -> None:
    return None


async def run_instruction(brain: SimBrainstem, scene: str, seed: int, instruction: str) -> Episode:
    info = brain.reset(scene, seed)
    objects = [o["name"] for o in info["objects"]]
    specs = [s for s in brain.skill_specs() if s.name != "evaluate"]
    text = extract_program_text(program_for(instruction, objects))
    program = parse_het(text, specs, objects)
    port = SimSkills(brain)
    runner = HetRunner(program, port.run_skill, port.world, _nothing)
    end = await runner.run()
    verdict = await port.run_skill("evaluate", {}, "evaluate") if end.status != "anomaly" else None
    success = dict(verdict.data) if verdict is not None else {"success": False, "reason": str(end.anomaly)}
    if verdict is not None and verdict.status != "succeeded":
        success = {"success": False, "reason": verdict.reason, **verdict.data}
    return Episode(end=end, success=success, skills=port.calls, program=text, detections=len(runner.detections))
