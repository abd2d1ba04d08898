"""Helpers the simulation-core tests share."""

from __future__ import annotations

from sim import SimBrainstem, SkillOutcome

JUDGE = "judge"  # a step of a test program: the referee's verdict on the scene (not a skill of the robot)


def referee(bs: SimBrainstem, timeout: float = 3.0) -> SkillOutcome:
    """The referee's verdict (SimBrainstem.judge) as an outcome: succeeded when the success predicate held."""
    t0 = bs.world.time
    v = bs.judge(timeout)
    status = "succeeded" if v.success else "failed"
    return SkillOutcome(JUDGE, status, "" if v.success else v.reason, dict(v.details), bs.world.time - t0)


def step(bs: SimBrainstem, name: str, params: dict, max_ticks: int = 20000) -> SkillOutcome:
    """One step of a test program: a skill, or (JUDGE) the referee."""
    return referee(bs, **params) if name == JUDGE else bs.run_skill(name, params, max_ticks=max_ticks)


def run_program(
    bs: SimBrainstem, program: list[tuple[str, dict]], upto: str | None = None, max_ticks: int = 20000
) -> list[SkillOutcome]:
    """Run skills in order, stopping at the first that does not succeed; with upto, after the first so named.

    A JUDGE step asks the referee (its params: the timeout)."""
    outs = []
    for name, params in program:
        outs.append(step(bs, name, params, max_ticks))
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
