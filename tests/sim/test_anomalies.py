"""Anomaly injection: every registered type really changes the world (or what the camera sees),
triggers fire when they should, bad specs are refused with reasons, labels are right, and an
episode with injections repeats exactly."""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
import pytest

from services.executor.skills.beliefs import Belief
from sim import SKILLS, InjectionRefused, SimBrainstem, anomaly_names
from sim.anomalies import ANOMALIES
from tests.sim.scripts import SCRIPTS
from tests.sim.util import referee, run_program

PICK = SCRIPTS["block_picking"]
STACK = SCRIPTS["block_stacking"]


def ticks(bs: SimBrainstem, n: int) -> None:
    for _ in range(n):
        bs.tick()


def pos(bs: SimBrainstem, name: str) -> np.ndarray:
    return bs.world.object_pos(name)


def yaw(bs: SimBrainstem, name: str) -> float:
    q = bs.world.object_quat(name)
    return 2 * math.atan2(q[3], q[0])


def one_label(bs: SimBrainstem, type_: str) -> dict:
    labels = bs.pop_labels()
    assert [lb["type"] for lb in labels] == [type_]
    lb = labels[0]
    assert lb["class"] == ANOMALIES[type_].cls and lb["applied"] is True
    return lb


def inject_on(
    bs: SimBrainstem, scene: str, seed: int, type_: str, on: str, program: list, params: dict | None = None
) -> dict:
    """Reset, schedule one injection of type_ on the robot's event `on`, run program until it fires (the skill
    running then is cancelled: the arm holds where it is): its one label."""
    bs.reset(scene, seed)
    bs.schedule_injections([{"type": type_, "on": on} | ({"params": params} if params else {})])
    return run_until_injected(bs, type_, program)


def run_until_injected(bs: SimBrainstem, type_: str, program: list) -> dict:
    """Run the program until the scheduled injection fires; the skill running then is cancelled: its one label."""
    for name, args in program:
        if name not in SKILLS:
            continue
        bs.start_skill(name, args)
        while bs.active_skill is not None and not bs.injected:
            bs.tick()
        if bs.injected:
            bs.cancel_skill()
            return one_label(bs, type_)
        assert bs.last_outcome is not None and bs.last_outcome.status == "succeeded", bs.last_outcome
    raise AssertionError("the program ran to its end: nothing injected")


def assert_rests_on(bs: SimBrainstem, top: str, base: str, height: float) -> None:
    """Once settled, top rests centred on base, its centre `height` above base's."""
    ticks(bs, 25)
    d = pos(bs, top) - pos(bs, base)
    assert np.linalg.norm(d[:2]) < 0.005 and d[2] == pytest.approx(height, abs=0.003)


# ----- one case per registered type: set up, inject, check on ground truth or perception --------
def case_object_displacement(bs: SimBrainstem) -> None:
    bs.reset("block_picking", 1)
    bs.schedule_injections([{"type": "object_displacement", "on": "motion_started"}])
    before = pos(bs, "red_block")
    lb = run_until_injected(bs, "object_displacement", PICK)  # as the arm starts for it, once it is located
    moved = np.linalg.norm(pos(bs, "red_block")[:2] - before[:2])
    assert lb["object"] == "red_block" and moved >= 0.03
    assert lb["details"]["distance"] == pytest.approx(moved, abs=1e-3)
    assert np.linalg.norm(np.array(bs.beliefs["red_block"].position[:2]) - pos(bs, "red_block")[:2]) >= 0.03
    out = bs.run_skill("grasp", {"object": "red_block"})  # the stale belief makes the grasp miss
    assert out.status == "failed" and "nothing grasped" in out.reason


def case_sensor_noise(bs: SimBrainstem) -> None:
    bs.reset("block_picking", 2)
    truth = {n: pos(bs, n) for n in bs.world.objects}

    def error() -> float:
        errs = [np.linalg.norm(np.array(o["position"]) - truth[o["name"]]) for _ in range(4) for o in bs.perceive()]
        return float(np.mean(errs))

    def table_depth_std() -> float:  # frame-to-frame depth noise of the unchanged scene
        return float(np.std(bs.render()[1] - bs.render()[1]))

    clean, clean_std = error(), table_depth_std()
    lb = bs.inject_now("sensor_noise", {"duration": 1.0})
    assert lb["type"] == "sensor_noise" and lb["class"] == "predictable" and lb["object"] is None
    noisy, noisy_std = error(), table_depth_std()
    assert noisy > clean + 0.004, (clean, noisy)
    assert noisy_std > clean_std + 0.002
    assert all(np.array_equal(pos(bs, n), truth[n]) for n in truth)  # ground truth untouched
    ticks(bs, 55)  # past the 1 s window
    assert error() < clean + 0.001  # clean frames again


def case_pose_deviation(bs: SimBrainstem) -> None:
    bs.reset("block_picking", 3)
    bs.schedule_injections([{"type": "pose_deviation", "on": "motion_started", "params": {"angle_deg": 6.0}}])
    p0, y0 = pos(bs, "red_block"), yaw(bs, "red_block")
    lb = run_until_injected(bs, "pose_deviation", PICK)
    dyaw = (yaw(bs, "red_block") - y0 + math.pi) % (2 * math.pi) - math.pi
    assert abs(math.degrees(dyaw)) == pytest.approx(6.0, abs=0.01)
    assert np.linalg.norm(pos(bs, "red_block")[:2] - p0[:2]) == pytest.approx(0.01, abs=1e-3)
    assert lb["details"]["yaw_change_deg"] == pytest.approx(math.degrees(dyaw), abs=1e-3)


def case_expected_collision(bs: SimBrainstem) -> None:
    bs.reset("block_picking", 4)
    assert "obstacle_1" not in bs.world.objects and "obstacle_1" not in {o["name"] for o in bs.perceive()}
    bs.schedule_injections([{"type": "expected_collision", "on": "motion_ended"}])
    run_program(bs, PICK, upto="move_above")
    lb = one_label(bs, "expected_collision")
    assert lb["object"] == "obstacle_1" and lb["details"]["beside"] == "red_block"
    w = bs.world
    gap = np.linalg.norm(pos(bs, "obstacle_1")[:2] - pos(bs, "red_block")[:2])
    assert 0.04 <= gap <= 0.065  # faces a few mm apart, whatever the block's yaw
    assert "obstacle_1" in w.objects  # a scene object now (the arm above hides it from the camera)
    bs.start_skill("grasp", {"object": "red_block"})
    touched = False
    while bs.active_skill is not None:
        bs.tick()
        touched |= w.touching("obstacle_1")
    assert touched  # the fingers came down on it


def case_temporary_occlusion(bs: SimBrainstem) -> None:
    bs.reset("block_picking", 5)
    bs.schedule_injections([{"type": "temporary_occlusion", "at_s": 0.2, "params": {"duration": 1.0}}])
    ticks(bs, 11)
    lb = one_label(bs, "temporary_occlusion")
    assert lb["object"] == "red_block"
    seen = {o["name"] for o in bs.perceive()}
    # Only the hidden one is gone; the plate above it is something the camera sees, and cannot name.
    assert {n for n in seen if not n.startswith("unknown_")} == {"green_block", "blue_block"}
    out = bs.run_skill("locate", {"object": "red_block"})
    assert out.status == "failed" and "not visible" in out.reason
    assert np.linalg.norm(pos(bs, "red_block")[2] - 0.02) < 1e-3  # it is still there
    ticks(bs, 50)  # the window ends at 1.2 s
    assert bs.run_skill("locate", {"object": "red_block"}).status == "succeeded"


def case_gripper_slip(bs: SimBrainstem) -> None:
    lb = inject_on(bs, "block_picking", 6, "gripper_slip", "lifted", PICK)
    assert bs.world.welded is None  # the injection took it
    z0 = lb["details"]["released_at"][2]
    ticks(bs, 50)
    assert lb["object"] == "red_block" and bs.world.holding() is None
    assert z0 > 0.15 and pos(bs, "red_block")[2] < 0.03  # fell onto the table
    assert referee(bs, 0.2).status == "failed"


def case_partial_drop(bs: SimBrainstem) -> None:
    lb = inject_on(bs, "block_picking", 7, "partial_drop", "lifted", PICK, {"delay": 0.4})
    w = bs.world
    assert w.welded == "red_block"  # still hanging in the fingers, lower and tipped
    held, slid = np.array(lb["details"]["held_at"]), np.array(lb["details"]["slid_to"])
    assert held[2] - slid[2] == pytest.approx(0.015, abs=1e-3)
    tilt = math.degrees(math.acos(min(1.0, w.object_xmat("red_block")[2, 2])))
    assert tilt == pytest.approx(20.0, abs=1.0)
    ticks(bs, 60)
    assert w.holding() is None and pos(bs, "red_block")[2] < 0.04  # dropped onto the table
    assert np.linalg.norm(pos(bs, "red_block")[:2] - held[:2]) < 0.1  # near where it was


def case_mid_task_obstruction(bs: SimBrainstem) -> None:
    lb = inject_on(bs, "block_stacking", 1, "mid_task_obstruction", "lifted", STACK)
    assert lb["object"] == "obstacle_2" and lb["details"]["goal"] == "blue_block"
    assert_rests_on(bs, "obstacle_2", "blue_block", 0.02 + 0.04)


def case_topology_change(bs: SimBrainstem) -> None:
    lb = inject_on(bs, "block_stacking", 2, "topology_change", "motion_started", STACK)
    assert "blue_block put on top of red_block" in lb["details"]["change"]
    assert_rests_on(bs, "blue_block", "red_block", 0.04)  # the stack is reversed


def case_cross_task_conflict(bs: SimBrainstem) -> None:
    lb = inject_on(bs, "block_stacking", 3, "cross_task_conflict", "lifted", STACK)
    assert lb["object"] == "green_block" and lb["details"]["goal"] == "blue_block"
    assert_rests_on(bs, "green_block", "blue_block", 0.04)


CASES: dict[str, Callable[[SimBrainstem], None]] = {
    n.removeprefix("case_"): f for n, f in globals().items() if n.startswith("case_")
}


def test_every_registered_anomaly_has_a_case() -> None:
    assert set(CASES) == set(anomaly_names())
    assert len(anomaly_names()) == 10
    by_class = {
        c: sorted(n for n in ANOMALIES if ANOMALIES[n].cls == c) for c in ("predictable", "recoverable", "complex")
    }
    assert by_class == {
        "predictable": [
            "expected_collision",
            "object_displacement",
            "pose_deviation",
            "sensor_noise",
            "temporary_occlusion",
        ],
        "recoverable": ["gripper_slip", "mid_task_obstruction", "partial_drop"],
        "complex": ["cross_task_conflict", "topology_change"],
    }


@pytest.mark.parametrize("type_", anomaly_names())
def test_injection_really_happens(bs, type_: str) -> None:
    CASES[type_](bs)
    assert bs.injected and bs.injected[-1]["type"] == type_


# ----- other scenes ----------------------------------------------------------------------------
def test_trash_sorting_topology_and_conflict(bs) -> None:
    bs.reset("trash_sorting", 0)
    r0, p0 = pos(bs, "recycling_bin"), pos(bs, "paper_bin")
    lb = bs.inject_now("topology_change")
    assert "swapped" in lb["details"]["change"]
    assert np.allclose(pos(bs, "recycling_bin"), p0) and np.allclose(pos(bs, "paper_bin"), r0)
    lb = bs.inject_now("cross_task_conflict")
    assert lb["details"]["goal"] == "recycling_bin" and lb["object"].startswith("paper")
    ticks(bs, 25)
    assert bs.scene.goal_of(lb["object"]) == "paper_bin"
    d = pos(bs, lb["object"]) - pos(bs, "recycling_bin")
    assert abs(d[0]) < 0.07 and abs(d[1]) < 0.07 and d[2] < 0.05  # inside the wrong bin


def test_fixture_displacement_and_container_obstruction(bs) -> None:
    bs.reset("drawer_closing", 0)
    before = pos(bs, "drawer")
    lb = bs.inject_now("object_displacement", {"distance": 0.04})
    assert lb["object"] == "drawer" and np.linalg.norm(pos(bs, "drawer")[:2] - before[:2]) >= 0.03
    bs.reset("toy_storing", 0)
    lb = bs.inject_now("mid_task_obstruction")
    assert lb["details"]["goal"] == "storage_box"
    ticks(bs, 25)
    d = pos(bs, "obstacle_2") - pos(bs, "storage_box")
    assert np.linalg.norm(d[:2]) < 0.01 and d[2] < 0.05  # standing in the box, sticking out


def test_nothing_held_is_labelled_not_applied(bs) -> None:
    bs.reset("block_picking", 0)
    lb = bs.inject_now("gripper_slip")
    assert lb["applied"] is False and "nothing is held" in lb["details"]["reason"]


# ----- triggers --------------------------------------------------------------------------------
def test_an_event_trigger_fires_at_its_count_th_occurrence_only(bs) -> None:
    bs.reset("block_picking", 0)
    specs = [
        {"type": "sensor_noise", "on": "motion_started", "params": {"duration": 0.1}},
        {"type": "pose_deviation", "on": "motion_started", "count": 2, "params": {"object": "blue_block"}},
    ]
    bs.schedule_injections(specs)
    assert bs.run_skill("locate", {"object": "red_block"}).status == "succeeded"
    assert bs.pop_labels() == []  # looking moves nothing
    t0 = bs.world.time
    assert bs.run_skill("move_above", {"object": "red_block"}).status == "succeeded"
    [first] = bs.pop_labels()
    assert first["type"] == "sensor_noise" and first["trigger"] == {"on": "motion_started", "count": 1}
    assert t0 < first["sim_time"] < t0 + 0.1  # as the arm started, not when the skill ended
    assert bs.run_skill("home", {}).status == "succeeded"
    [second] = bs.pop_labels()
    assert second["type"] == "pose_deviation" and second["trigger"] == {"on": "motion_started", "count": 2}
    bs.run_skill("locate", {"object": "green_block"})
    bs.run_skill("move_above", {"object": "green_block"})
    assert bs.pop_labels() == [] and len(bs.injected) == 2


def test_an_event_trigger_with_a_delay_fires_that_long_after_it_within_the_skill(bs) -> None:
    bs.reset("block_picking", 0)
    bs.schedule_injections(
        [{"type": "sensor_noise", "on": "motion_started", "delay_s": 0.4, "params": {"duration": 0.1}}]
    )
    assert bs.run_skill("locate", {"object": "red_block"}).status == "succeeded"
    t0 = bs.world.time
    assert bs.run_skill("move_above", {"object": "red_block"}).status == "succeeded"
    [label] = bs.pop_labels()
    assert label["trigger"] == {"on": "motion_started", "count": 1, "delay_s": 0.4}
    assert t0 + 0.4 < label["sim_time"] < t0 + 0.5 < bs.world.time  # during the approach, not as it began
    for bad, why in ((-1, "'delay_s' must be"), (True, "'delay_s' must be")):
        with pytest.raises(InjectionRefused, match=why):
            bs.schedule_injections([{"type": "sensor_noise", "on": "grasped", "delay_s": bad}])
    with pytest.raises(InjectionRefused, match="go with an 'on' trigger"):
        bs.schedule_injections([{"type": "sensor_noise", "at_s": 1.0, "delay_s": 0.5}])


def test_the_gripper_events_are_what_the_fingers_do(bs) -> None:
    bs.reset("block_picking", 3)
    bs.schedule_injections(
        [
            {"type": "sensor_noise", "on": "grasped", "params": {"duration": 0.1}},
            {"type": "sensor_noise", "on": "lifted", "params": {"duration": 0.1}},
            {"type": "sensor_noise", "on": "released", "params": {"duration": 0.1}},
            # The tool starts in this box (that is no entry), leaves it for the grasp, and enters it lifting.
            {"type": "sensor_noise", "on": "region", "region": {"z": [0.2, 1.0]}, "params": {"duration": 0.1}},
        ]
    )
    steps = [
        ("locate", {"object": "red_block"}),
        ("move_above", {"object": "red_block"}),
        ("grasp", {"object": "red_block"}),
        ("lift", {"height": 0.25}),
        ("release", {}),
    ]
    fired = []
    for name, args in steps:
        assert bs.run_skill(name, args).status == "succeeded", name
        fired.append((name, [lb["trigger"]["on"] for lb in bs.pop_labels()]))
    assert fired == [
        ("locate", []),
        ("move_above", []),
        ("grasp", ["grasped"]),
        ("lift", ["lifted", "region"]) if fired[3][1][:1] == ["lifted"] else ("lift", ["region", "lifted"]),
        ("release", ["released"]),
    ], fired


def test_a_grasp_that_closes_on_nothing_is_no_grasped_event(bs) -> None:
    bs.reset("block_picking", 0)
    bs.schedule_injections([{"type": "sensor_noise", "on": "grasped"}])
    bs.beliefs["red_block"] = Belief(
        position=[0.1, 0.4, 0.02], yaw=0.0, top=0.04, extent=[0.04, 0.04], bbox=[0.08, 0.38, 0.12, 0.42]
    )
    bs.world.set_free_pose("red_block", np.array([0.35, 0.6, 0.02]))
    assert bs.run_skill("grasp", {"object": "red_block"}).status == "failed"
    assert bs.pop_labels() == []


def test_at_s_fires_on_time(bs) -> None:
    bs.reset("block_picking", 0)
    bs.schedule_injections([{"type": "object_displacement", "at_s": 0.5}, {"type": "pose_deviation", "at_s": 0.25}])
    fired = []
    for _ in range(30):
        bs.tick()
        fired += [(lb["type"], lb["sim_time"]) for lb in bs.pop_labels()]
    assert [f[0] for f in fired] == ["pose_deviation", "object_displacement"]
    for (_, t), at in zip(fired, (0.25, 0.5), strict=True):
        assert at - 1e-9 <= t < at + bs.control_dt + 1e-9


def test_reset_clears_schedule_and_props(bs) -> None:
    bs.reset("block_picking", 0)
    bs.schedule_injections([{"type": "object_displacement", "at_s": 0.1}])
    lb = bs.inject_now("expected_collision")
    seen = {o["name"]: o for o in bs.perceive()}
    # Perception sees it, as something it cannot name (never the simulator's name): locate can find it so.
    assert lb["object"] == "obstacle_1" and "obstacle_1" not in seen and "unknown_1" in seen
    assert np.linalg.norm(np.array(seen["unknown_1"]["position"]) - pos(bs, "obstacle_1")) < 0.005
    bs.inject_now("temporary_occlusion")
    bs.reset("block_picking", 0)
    assert bs.injected == [] and bs.pop_labels() == []
    assert "obstacle_1" not in bs.world.objects
    ticks(bs, 10)
    assert bs.pop_labels() == []
    assert {o["name"] for o in bs.perceive()} == {"red_block", "green_block", "blue_block"}


@pytest.mark.parametrize(
    "specs, expect",
    [
        ([{"type": "meteor", "at_s": 1.0}], "unknown anomaly type 'meteor'"),
        ([{"type": "gripper_slip"}], "got neither"),
        ([{"type": "gripper_slip", "at_s": 1.0, "on": "lifted"}], "got both"),
        ([{"type": "gripper_slip", "at_s": math.nan}], "finite"),
        ([{"type": "gripper_slip", "at_s": -1.0}], ">= 0"),
        ([{"type": "gripper_slip", "after": "lift"}], "'after' (a skill's name) is no trigger"),
        ([{"type": "gripper_slip", "on": "teleported"}], "'on' must be one of grasped, released"),
        ([{"type": "gripper_slip", "on": "lifted", "count": 0}], "'count' must be a whole number"),
        ([{"type": "gripper_slip", "on": "region"}], "goes with 'on': 'region', and only with it"),
        ([{"type": "gripper_slip", "on": "region", "region": {"x": [1, 0]}}], "lo <= hi"),
        ([{"type": "object_displacement", "at_s": 1, "params": {"object": "unicorn"}}], "unknown object 'unicorn'"),
        ([{"type": "object_displacement", "at_s": 1, "params": {"distance": 0.01}}], "out of range"),
        ([{"type": "object_displacement", "at_s": 1, "params": {"distance": math.nan}}], "finite"),
        ([{"type": "object_displacement", "at_s": 1, "params": {"speed": 1}}], "unknown parameter"),
        ([{"type": "sensor_noise", "at_s": 1, "when": 2}], "unknown key"),
        (["gripper_slip"], "must be a mapping"),
        ({"type": "gripper_slip"}, "must be a list"),
        ([{"type": "sensor_noise", "at_s": 1}, {"type": "nope", "at_s": 1}], "injection 1: unknown anomaly type"),
    ],
)
def test_bad_specs_are_refused(bs, specs, expect: str) -> None:
    bs.reset("block_picking", 0)
    with pytest.raises(InjectionRefused) as exc:
        bs.schedule_injections(specs)
    assert expect in exc.value.reason
    assert bs.injector.pending == []  # nothing of the batch was scheduled


@pytest.mark.parametrize(
    "scene, type_, expect",
    [
        ("toy_storing", "topology_change", "does not apply to scene toy_storing"),
        ("block_picking", "cross_task_conflict", "no place goal"),
        ("drawer_closing", "gripper_slip", "no graspable object"),
        ("button_pressing", "mid_task_obstruction", "no place goal"),
    ],
)
def test_inapplicable_types_are_refused(bs, scene: str, type_: str, expect: str) -> None:
    bs.reset(scene, 0)
    with pytest.raises(InjectionRefused, match=expect):
        bs.schedule_injections([{"type": type_, "at_s": 1.0}])
    with pytest.raises(InjectionRefused, match=expect):
        bs.inject_now(type_)


def test_fixed_object_refused_where_a_free_one_is_needed(bs) -> None:
    bs.reset("trash_sorting", 0)
    with pytest.raises(InjectionRefused, match="fixed in place"):
        bs.inject_now("cross_task_conflict", {"object": "paper_bin"})


# ----- determinism -----------------------------------------------------------------------------
def test_same_seed_script_and_injections_same_final_state(bs) -> None:
    specs = [
        {"type": "pose_deviation", "on": "motion_started"},
        {"type": "sensor_noise", "on": "motion_ended", "params": {"duration": 0.5}},
        {"type": "gripper_slip", "at_s": 2.6},
    ]
    finals = []
    for _ in range(2):
        bs.reset("block_stacking", 4)
        bs.schedule_injections(specs)
        outs = run_program(bs, STACK)
        ticks(bs, 20)
        finals.append((bs.world.data.qpos.copy(), bs.world.time, [o.reason for o in outs], bs.injected))
    assert finals[0][1] == finals[1][1] and finals[0][2] == finals[1][2]
    assert np.array_equal(finals[0][0], finals[1][0])
    assert finals[0][3] == finals[1][3] and len(finals[0][3]) == 3


def test_block_picking_topology_change_buries_the_target(bs) -> None:
    bs.reset("block_picking", 1)
    lb = bs.inject_now("topology_change")
    assert lb["details"]["change"].endswith("put on top of red_block")
    assert_rests_on(bs, lb["object"], "red_block", 0.04)


def test_after_a_slip_the_fingers_grasp_again(bs: SimBrainstem) -> None:
    """The slip lets the object through the fingers for a moment only: picking it up again works."""
    bs.reset("block_picking", 1)
    bs.schedule_injections([{"type": "gripper_slip", "on": "lifted"}])
    for skill, params in [("locate", {"object": "red_block"}), ("move_above", {"object": "red_block"})]:
        assert bs.run_skill(skill, params).status == "succeeded"
    assert bs.run_skill("grasp", {"object": "red_block"}).status == "succeeded"
    assert bs.run_skill("lift", {}).status == "succeeded"
    for _ in range(50):
        bs.tick()
    assert bs.world.holding() is None
    for skill, params in [
        ("open_gripper", {}),
        ("home", {}),
        ("locate", {"object": "red_block"}),
        ("move_above", {"object": "red_block"}),
        ("grasp", {"object": "red_block"}),
        ("lift", {}),
    ]:
        outcome = bs.run_skill(skill, params)
        assert outcome.status == "succeeded", (skill, outcome.reason)
    assert bs.world.holding() == "red_block"
