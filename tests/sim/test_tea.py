"""tea_pouring: the tea beads (in the world, never an entity), the success predicate and the pour skill."""

from __future__ import annotations

from typing import Any, cast

import numpy as np
import pytest

from sim import SimBrainstem, SkillRefused
from sim.scenes.base import GroundTruth
from sim.scenes.tea_pouring import CUP, HALF_H, TEA, TeaPouring
from tests.sim.scripts import SCRIPTS
from tests.sim.util import referee, step

HELD = SCRIPTS["tea_pouring"][:4]  # locate both, grasp the teapot, lift it


def _run(bs: SimBrainstem, steps: list[tuple[str, dict]]) -> None:
    for name, params in steps:
        out = step(bs, name, params)
        assert out.status == "succeeded", (name, out.reason)


def _in_cup(bs: SimBrainstem) -> np.ndarray:
    """Per bead, from the simulator state: its centre inside the cup's inner box."""
    d = bs.world.particle_positions(TEA.name) - bs.world.object_pos(CUP.name)
    return (np.abs(d[:, :2]) < CUP.inner_half).all(axis=1) & (d[:, 2] > 0) & (d[:, 2] < CUP.height)


def _put_beads(bs: SimBrainstem, which: np.ndarray, positions: np.ndarray) -> None:
    """Move beads by hand, at rest."""
    w = bs.world
    for i, p in zip(which, positions, strict=True):
        b = TEA.bodies()[i]
        w.data.qpos[w.loose_qadr[b] : w.loose_qadr[b] + 3] = p
        v = w.loose_vadr[TEA.name][i]
        w.data.qvel[v : v + 3] = 0.0
    w.forward()


def test_the_tea_starts_in_the_teapot_and_is_no_entity(bs) -> None:
    info = bs.reset("tea_pouring", 0)
    assert [o["name"] for o in info["objects"]] == ["teapot", "cup"]
    assert set(bs.state()["objects"]) == {"teapot", "cup"}
    assert {o["name"] for o in bs.perceive()} == {"teapot", "cup"}
    r = bs.success()
    assert r["success"] is False and r["reason"].startswith("0 of 20 beads of tea in the cup")
    assert r["tea_in_teapot"] == 20 and r["tea_spilled"] == 0
    # Settled: one layer on the teapot's floor, no two beads touching; they stay put.
    p = bs.world.particle_positions(TEA.name)
    gaps = np.linalg.norm(p[:, None] - p[None], axis=2) + np.eye(len(p))
    assert gaps.min() > 2 * TEA.radius
    for _ in range(25):
        bs.tick()
    assert np.abs(bs.world.particle_positions(TEA.name) - p).max() < 0.001
    assert bs.success()["tea_in_teapot"] == 20


def test_the_bead_layout_is_seeded() -> None:
    def beads(seed: int) -> np.ndarray:
        poses = TeaPouring().sample_poses(np.random.default_rng(seed))
        return np.array([poses[b][0] for b in TEA.bodies()])

    assert np.array_equal(beads(4), beads(4))
    assert not np.allclose(beads(4), beads(5))


def test_the_scripted_pour_fills_the_cup_and_the_predicate_counts_beads(bs) -> None:
    bs.reset("tea_pouring", 1)
    outs = [step(bs, n, p) for n, p in SCRIPTS["tea_pouring"]]
    assert all(o.status == "succeeded" for o in outs), [(o.name, o.reason) for o in outs]
    pour = outs[-2]
    assert pour.name == "pour" and np.hypot(*pour.data["direction"]) == pytest.approx(1.0)
    assert bs.state()["holding"] == "teapot"  # poured, levelled, still in the gripper
    inside = _in_cup(bs)
    assert inside.sum() >= 16 and bs.success()["tea_in_cup"] == inside.sum()
    assert bs.success()["success"] is True

    # Take beads out by hand until only 15 are left in the cup: spilled on the table, they count against.
    out = np.flatnonzero(inside)[: int(inside.sum()) - 15]
    c = bs.world.object_pos(CUP.name)
    spots = np.array([[c[0] - 0.12, c[1] - 0.1 + 0.015 * k, TEA.radius] for k in range(len(out))])
    _put_beads(bs, out, spots)
    for _ in range(25):
        bs.tick()
    r = bs.success()
    assert _in_cup(bs).sum() == 15
    assert r["success"] is False and r["reason"].startswith("15 of 20 beads of tea in the cup, needs 16")
    assert r["tea_spilled"] == len(out)

    # Dropped back in (below the held teapot), they count again: the predicate reads the state now.
    back = np.array([[c[0] - 0.04 + 0.02 * (k % 5), c[1] - 0.02 + 0.02 * (k // 5), 0.095] for k in range(len(out))])
    _put_beads(bs, out, back)
    verdict = referee(bs, 3.0)
    assert verdict.status == "succeeded", verdict.reason
    assert _in_cup(bs).sum() == 15 + len(out)


def test_beads_dropped_from_20_cm_stay_in_the_cup(bs) -> None:
    # Stiff bead contacts: with MuJoCo's default solref a bead falling 20 cm went through the cup's floor.
    bs.reset("tea_pouring", 3)
    c = bs.world.object_pos(CUP.name)
    drop = np.array([[c[0] - 0.04 + 0.02 * (k % 5), c[1] - 0.03 + 0.02 * (k // 5), 0.2] for k in range(20)])
    _put_beads(bs, np.arange(20), drop)
    for _ in range(75):
        bs.tick()
    assert _in_cup(bs).all()
    z = bs.world.particle_positions(TEA.name)[:, 2] - c[2]
    assert z.min() > CUP.floor + TEA.radius - 0.002  # resting on the floor, not sunk into it


class _Truth:
    """Ground truth made up for the predicate: the cup at the origin of its frame, beads and teapot as given."""

    def __init__(self, beads: np.ndarray, teapot: tuple[float, float, float], speed: float = 0.0) -> None:
        self.beads, self.teapot, self.speed = beads, np.array(teapot), speed
        self.cup = np.array([0.2, 0.6, 0.0])

    def particle_positions(self, name: str) -> np.ndarray:
        return self.beads

    def particle_speeds(self, name: str) -> np.ndarray:
        return np.full(len(self.beads), self.speed)

    def object_pos(self, name: str) -> np.ndarray:
        return self.cup if name == "cup" else self.teapot

    def object_xmat(self, name: str) -> np.ndarray:
        return np.eye(3)

    def object_bottom_z(self, name: str) -> float:
        return float(self.teapot[2] - HALF_H)

    def object_speed(self, name: str) -> float:
        return 0.0


def _beads_in_cup(n_out: int) -> np.ndarray:
    grid = np.array([[0.2 - 0.04 + 0.02 * (k % 5), 0.6 - 0.03 + 0.02 * (k // 5), 0.011] for k in range(20)])
    grid[:n_out] = [0.45, 0.3, TEA.radius]  # on the table, far from the cup
    return grid


@pytest.mark.parametrize(
    ("n_out", "teapot", "speed", "ok", "reason"),
    [
        (0, (0.1, 0.6, 0.14), 0.0, True, "20 of 20 beads of tea poured into the cup"),
        (4, (0.1, 0.6, 0.14), 0.0, True, "16 of 20 beads"),  # 80 % exactly
        (5, (0.1, 0.6, 0.14), 0.0, False, "15 of 20 beads of tea in the cup, needs 16"),
        (0, (0.2, 0.6, 0.045), 0.0, False, "so is the teapot"),
        (0, (0.1, 0.6, 0.14), 0.05, False, "still move"),
    ],
)
def test_the_predicate(n_out: int, teapot: tuple, speed: float, ok: bool, reason: str) -> None:
    check = TeaPouring().check(cast(GroundTruth, _Truth(_beads_in_cup(n_out), teapot, speed)))
    assert check.ok is ok and reason in check.reason
    assert check.details["tea_in_cup"] == 20 - n_out and check.details["tea_spilled"] == n_out


def test_pour_refusals(bs) -> None:
    bs.reset("tea_pouring", 2)
    _run(bs, HELD[:2])
    with pytest.raises(SkillRefused, match="not holding teapot"):
        bs.start_skill("pour", {"object": "teapot", "target": "cup"})
    _run(bs, HELD[2:])
    bad: list[tuple[dict[str, Any], str]] = [
        ({"angle": 3.0}, "out of range"),
        ({"angle": 0.5}, "out of range"),
        ({"angle": float("nan")}, "finite"),
        ({"target": "teapot"}, "into itself"),
        ({"target": "saucer"}, "unknown object 'saucer'"),
    ]
    for params, why in bad:
        with pytest.raises(SkillRefused, match=why):
            bs.start_skill("pour", {"object": "teapot", "target": "cup", **params})
    assert bs.active_skill is None and bs.state()["holding"] == "teapot"
    bs.beliefs.pop("cup")
    with pytest.raises(SkillRefused, match=r"call locate\('cup'\) first"):
        bs.start_skill("pour", {"object": "teapot", "target": "cup"})


def test_pour_refuses_a_target_that_is_not_a_container(bs) -> None:
    bs.reset("block_stacking", 0)
    _run(bs, SCRIPTS["block_stacking"][:5])  # holding the red block
    with pytest.raises(SkillRefused, match="not a container"):
        bs.start_skill("pour", {"object": "red_block", "target": "blue_block"})


def test_a_displaced_teapot_carries_its_tea(bs) -> None:
    bs.reset("tea_pouring", 2)
    w = bs.world
    before, pot0 = w.particle_positions("tea"), w.object_pos("teapot").copy()
    label = bs.inject_now("object_displacement", {"object": "teapot"})
    assert label["applied"]
    shift = w.object_pos("teapot") - pot0
    assert np.linalg.norm(shift[:2]) >= 0.03  # really moved
    for _ in range(500):  # 1 s: nothing spills, everything settles in the teapot's new place
        bs.tick()
    after = w.particle_positions("tea")
    half = np.array(w.objects["teapot"].half_size[:2])
    local = (after - w.object_pos("teapot"))[:, :2] @ w.object_xmat("teapot")[:2, :2]
    assert np.all(np.abs(local) <= half), local
    assert np.linalg.norm((after - before).mean(0)[:2] - shift[:2]) < 0.01
