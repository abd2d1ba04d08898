"""Helpers the simulation-core tests share."""

from __future__ import annotations

from sim import SimBrainstem, SkillOutcome


def run_program(
    bs: SimBrainstem, program: list[tuple[str, dict]], upto: str | None = None, max_ticks: int = 20000
) -> list[SkillOutcome]:
    """Run skills in order, stopping at the first that does not succeed; with upto, after the first so named."""
    outs = []
    for name, params in program:
        outs.append(bs.run_skill(name, params, max_ticks=max_ticks))
        if outs[-1].status != "succeeded" or name == upto:
            break
    return outs


def cancel_after(bs: SimBrainstem, skill: str, params: dict, ticks: int) -> SkillOutcome:
    """Start the skill, let it run `ticks` control periods without finishing, cancel it: its outcome."""
    bs.start_skill(skill, params)
    for _ in range(ticks):
        assert bs.tick() is None
    out = bs.cancel_skill()
    assert out is not None and out.status == "cancelled"
    return out


def assert_arm_stops(bs: SimBrainstem) -> None:
    """Within 25 control periods every arm joint is still."""
    for _ in range(25):
        bs.tick()
    assert max(abs(v) for v in bs.state()["joint_velocities"]) < 0.01
