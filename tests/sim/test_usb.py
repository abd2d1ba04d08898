"""usb_plugging and the approach skill: refusals, where approach really ends, and the seated predicate."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sim import SkillRefused
from sim.scenes.base import yaw_quat
from sim.scenes.usb_plugging import PLUG, PORT, insertion
from tests.sim.scripts import SCRIPTS
from tests.sim.util import step

SCENE = "usb_plugging"
SCRIPT = SCRIPTS[SCENE]


def _run(bs, steps) -> None:
    for name, params in steps:
        out = step(bs, name, params)
        assert out.status == "succeeded", (name, out.reason)


def _step(bs, name: str) -> int:
    return next(i for i, (n, _) in enumerate(SCRIPT) if n == name)


def _holding_plug(bs, seed: int = 0) -> None:
    bs.reset(SCENE, seed)
    _run(bs, SCRIPT[: _step(bs, "approach")])
    assert bs.world.welded == PLUG.name


@pytest.mark.parametrize(
    "params, expect",
    [
        ({"target": "usb_port"}, "nothing is held"),
        ({"target": "usb_socket"}, "unknown object 'usb_socket'"),
        ({}, "needs parameter 'target'"),
    ],
)
def test_approach_refuses_without_a_held_object_or_target(bs, params: dict, expect: str) -> None:
    bs.reset(SCENE, 0)
    bs.run_skill("locate", {"object": "usb_port"})
    with pytest.raises(SkillRefused) as exc:
        bs.start_skill("approach", params)
    assert expect in exc.value.reason
    assert bs.active_skill is None


def test_approach_refuses_an_unlocated_target_a_bad_height_and_itself(bs) -> None:
    bs.reset(SCENE, 1)
    _run(bs, [("locate", {"object": "usb_plug"}), ("grasp", {"object": "usb_plug"}), ("lift", {})])
    cases = [
        ({"target": "usb_port"}, "call locate('usb_port') first"),
        ({"target": "usb_plug"}, "with itself"),
        ({"target": "usb_port", "height": -0.01}, "out of range"),
        ({"target": "usb_port", "height": 0.5}, "out of range"),
        ({"target": "usb_port", "height": math.nan}, "finite"),
        ({"target": "usb_port", "height": "low"}, "must be a number"),
    ]
    for params, expect in cases:
        if params.get("height") is not None:
            bs.run_skill("locate", {"object": "usb_port"})
        with pytest.raises(SkillRefused) as exc:
            bs.start_skill("approach", params)
        assert expect in exc.value.reason, (params, exc.value.reason)
        assert bs.active_skill is None
    assert bs.world.welded == PLUG.name  # a refusal changes nothing


@pytest.mark.parametrize("seed", [2, 5])
def test_approach_hovers_the_plug_centred_and_square_over_the_socket(bs, seed: int) -> None:
    _holding_plug(bs, seed)
    out = bs.run_skill("approach", {"target": "usb_port", "height": 0.02})
    assert out.status == "succeeded", out.reason
    w = bs.world
    depth, lateral = insertion(w, PLUG, PORT)
    assert depth == pytest.approx(-0.02, abs=0.002)  # connector tip 2 cm above the mouth
    assert lateral < 0.0012  # within the socket's 1.5 mm of clearance
    # Connector's long axis along the socket's (either way round), to the ~2 degrees perception gives.
    plug_y, port_y = w.object_xmat(PLUG.name)[:, 1], w.object_xmat(PORT.name)[:, 1]
    assert abs(plug_y @ port_y) > math.cos(math.radians(3))


def test_predicate_false_at_start_true_after_the_script(bs) -> None:
    bs.reset(SCENE, 4)
    assert bs.success()["success"] is False
    assert "not seated" in bs.success()["reason"]
    _run(bs, SCRIPT[: _step(bs, "release")])
    # Seated, but still in the gripper: not yet.
    r = bs.scene.check(bs.world)
    assert not r.ok and "gripper still touches" in r.reason and r.details["depth"] >= 0.008
    _run(bs, SCRIPT[_step(bs, "release") :])
    r = bs.success()
    assert r["success"] is True, r["reason"]
    assert r["depth"] == pytest.approx(PORT.depth, abs=0.001) and r["lateral"] <= 0.002


def _rest_on_port(bs, local_xy: tuple[float, float], rel_yaw: float) -> dict:
    """Stand the plug upright on the housing, its connector at local_xy (port frame), and let it settle."""
    bs.reset(SCENE, 3)
    w = bs.world
    c, R = w.object_pos(PORT.name), w.object_xmat(PORT.name)
    yaw = math.atan2(R[1, 0], R[0, 0]) + rel_yaw
    p = c + R @ np.array([*local_xy, PORT.height + PLUG.half_size[2] + 0.001])
    w.set_free_pose(PLUG.name, p, yaw_quat(yaw))
    for _ in range(50):
        bs.tick()
    return bs.success()


def test_predicate_false_when_the_plug_only_rests_on_the_housing(bs) -> None:
    # Over the mouth but turned 90 degrees: the 14 mm connector spans the 11 mm wide socket.
    r = _rest_on_port(bs, (0.0, 0.0), math.pi / 2)
    assert r["success"] is False and r["depth"] < 0.002 and r["lateral"] < 0.001, r
    # Aligned, beside the socket on the housing top.
    r = _rest_on_port(bs, (0.012, 0.0), 0.0)
    assert r["success"] is False and "not seated" in r["reason"], r
