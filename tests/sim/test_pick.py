"""End-to-end skill programs on block_picking: success, honest failures, determinism."""

from __future__ import annotations

import numpy as np

from tests.sim.util import JUDGE, referee, run_program

PICK_SEQUENCE = [
    ("locate", {"object": "red_block"}),
    ("move_above", {"object": "red_block"}),
    ("grasp", {"object": "red_block"}),
    ("lift", {}),
    (JUDGE, {}),
]


def test_pick_sequence_succeeds_on_ten_seeds(bs) -> None:
    wins = 0
    for seed in range(10):
        bs.reset("block_picking", seed)
        z0 = bs.state()["objects"]["red_block"]["position"][2]
        outs = run_program(bs, PICK_SEQUENCE, max_ticks=5000)
        z1 = bs.state()["objects"]["red_block"]["position"][2]
        if len(outs) == 5 and outs[-1].status == "succeeded" and z1 - z0 >= 0.04:
            wins += 1
            assert outs[-1].data["success"] is True
            assert bs.state()["holding"] == "red_block"
    assert wins >= 8, f"only {wins}/10 seeds succeeded"
    assert wins == 10


def test_pick_sequence_is_fast_in_sim_time(bs) -> None:
    bs.reset("block_picking", 0)
    outs = run_program(bs, PICK_SEQUENCE, max_ticks=5000)
    assert outs[-1].status == "succeeded"
    assert sum(o.sim_duration for o in outs) < 5.0


def test_grasping_nothing_fails_with_reason(bs) -> None:
    bs.reset("block_picking", 1)
    assert bs.run_skill("locate", {"object": "red_block"}).status == "succeeded"
    # The block moves after it was seen: the belief is stale and the fingers close on air.
    w = bs.world
    a = w.obj_qadr["red_block"]
    w.data.qpos[a : a + 2] += [0.0, 0.12] if w.data.qpos[a + 1] < 0.5 else [0.0, -0.12]
    w.data.qvel[:] = 0.0
    out = bs.run_skill("grasp", {"object": "red_block"})
    assert out.status == "failed"
    assert "nothing grasped" in out.reason and "red_block" in out.reason
    assert bs.state()["holding"] is None
    assert bs.run_skill("lift", {}).status == "succeeded"
    ev = referee(bs, 1.0)
    assert ev.status == "failed" and "red_block" in ev.reason


def test_the_referee_fails_a_block_never_lifted(bs) -> None:
    bs.reset("block_picking", 2)
    outs = run_program(bs, PICK_SEQUENCE[:3], max_ticks=5000)
    assert [o.status for o in outs] == ["succeeded"] * 3
    ev = referee(bs, 1.0)
    assert ev.status == "failed"
    assert "needs >= 4 cm" in ev.reason
    assert ev.sim_duration >= 1.0 - 1e-9
    assert bs.success()["success"] is False


def test_release_drops_the_block(bs) -> None:
    bs.reset("block_picking", 3)
    assert run_program(bs, PICK_SEQUENCE, max_ticks=5000)[-1].status == "succeeded"
    out = bs.run_skill("release")
    assert out.status == "succeeded" and out.data["released"] == "red_block"
    for _ in range(40):
        bs.tick()
    assert bs.state()["holding"] is None
    assert bs.state()["objects"]["red_block"]["position"][2] < 0.03  # fell back to the table


def _final_block(bs, seed: int) -> np.ndarray:
    bs.reset("block_picking", seed)
    assert run_program(bs, PICK_SEQUENCE, max_ticks=5000)[-1].status == "succeeded"
    return np.array(bs.state()["objects"]["red_block"]["position"])


def test_determinism_same_seed_same_result(bs) -> None:
    a = _final_block(bs, 5)
    b = _final_block(bs, 5)
    assert np.max(np.abs(a - b)) <= 1e-9
    c = _final_block(bs, 6)
    assert np.max(np.abs(a - c)) > 1e-3
