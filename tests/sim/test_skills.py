"""The skills decide from what a real robot reports: the gripper's signals, perception and the known-objects file.
The simulator's weld (what keeps a squeezed object in the hand) follows the fingers and never reaches a reason."""

from __future__ import annotations

import numpy as np
import pytest

from sim import SkillRefused
from sim.anomalies.objects import move_entity
from tests.sim.scripts import SCRIPTS

pytestmark = pytest.mark.sim

SIM_WORDS = ("weld", "pad contact", "holding:")  # the old truth-bearing phrases


def _no_truth(text: str) -> None:
    assert not any(w in text for w in SIM_WORDS), text


def test_a_grasp_that_closes_on_something_holds_it_and_the_weld_follows_the_fingers(bs) -> None:
    bs.reset("block_picking", 3)
    outs = [bs.run_skill(n, p) for n, p in SCRIPTS["block_picking"][:3]]
    assert [o.status for o in outs] == ["succeeded"] * 3, outs[-1].reason
    assert outs[-1].data["gripper"] == "object_detected" and bs.world.welded == "red_block"
    _no_truth(repr(outs[-1].data))
    with pytest.raises(SkillRefused, match=r"the gripper holds red_block \(its fingers stopped closing at") as again:
        bs.run_skill("grasp", {"object": "green_block"})
    _no_truth(str(again.value))
    released = bs.run_skill("release", {})
    assert released.status == "succeeded" and released.data == {"released": "red_block"}
    assert bs.world.welded is None  # open fingers hold nothing


def test_a_grasp_where_the_object_no_longer_is_fails_from_the_fingers_alone(bs) -> None:
    bs.reset("block_picking", 3)
    for n, p in SCRIPTS["block_picking"][:2]:
        assert bs.run_skill(n, p).status == "succeeded"
    # The block leaves after it was located: the fingers close on air.
    move_entity(bs, "red_block", np.array([-0.3, 0.7]))
    out = bs.run_skill("grasp", {"object": "red_block"})
    assert out.status == "failed"
    assert "the fingers closed to" in out.reason and "gripper at_position" in out.reason, out.reason
    _no_truth(out.reason)
    assert bs.world.welded is None
    with pytest.raises(SkillRefused, match="not holding red_block; grasp it first") as refused:
        bs.run_skill("place_on", {"object": "red_block", "target": "green_block"})
    _no_truth(str(refused.value))


def test_what_is_graspable_and_what_is_a_container_is_the_known_objects_files_word(bs) -> None:
    bs.reset("toy_storing", 0)
    assert bs.run_skill("locate", {"object": "storage_box"}).status == "succeeded"
    with pytest.raises(SkillRefused, match=r"^storage_box is not graspable \(a container, fixed in place\)$"):
        bs.run_skill("grasp", {"object": "storage_box"})
