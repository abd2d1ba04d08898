"""The RGB-D perception pipeline (services.perception), the default, on real MuJoCo renders: it finds what the oracle
finds, keeps look-alikes' names, never reports the robot, and degrades under noise and occlusion as a camera would."""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np
import pytest

from bench.perception import reference_point, visible
from services.executor.skills import SKILLS
from services.perception import colour, pipeline
from services.perception.unknown import dilate
from shared.messages import CameraCalibration, Perturb
from sim import SimBrainstem, scene_names
from sim.perception import Camera, catalogue_entry
from sim.robot_model import ROBOT_GEOM_GROUP
from tests.sim.scripts import SCRIPTS

# The pipeline's own error on clean frames is about 1 mm (bench.perception); the oracle's is under 1 mm.
NEAR_ORACLE = 0.004


def _while_the_arm_works(bs: SimBrainstem, scene: str, every: int = 15) -> Iterator[str]:
    """Runs the scene's test script from where `bs` is, yielding the running skill's name every `every` control
    ticks; each skill must succeed."""
    for name, params in SCRIPTS[scene]:
        if name not in SKILLS:  # a step of the test program that is no skill of the robot (the referee's)
            continue
        bs.start_skill(name, params)
        ticks = 0
        while bs.active_skill is not None:
            bs.tick()
            ticks += 1
            if ticks % every == 0:
                yield name
        assert bs.last_outcome is not None and bs.last_outcome.status == "succeeded", (scene, name)


@pytest.fixture(scope="module")
def oracle() -> Iterator[SimBrainstem]:
    bs = SimBrainstem(perception="oracle")
    yield bs
    bs.close()


@pytest.mark.parametrize(
    "perturb",
    [Perturb(table_rgb=(0.35, 0.3, 0.28)), Perturb(lighting=1.5), Perturb(table_rgb=(0.66, 0.58, 0.5))],
    ids=["a darker table", "a lamp 1.5 times as bright", "a lighter table"],
)
def test_every_visible_object_is_found_on_another_table_or_under_a_brighter_lamp(bs, oracle, perturb) -> None:
    """The table's colour is the white balance's reference, and it cannot tell a dim lamp from a darker table, nor
    see a lamp bright enough to clip it: the objects' lit faces set the light's level then (a darker table missed
    every block; the bright lamp, one in each of these scenes)."""
    for scene in ("block_picking", "block_stacking", "tea_pouring"):
        bs.reset(scene, 1, perturbation=perturb)
        oracle.reset(scene, 1, perturbation=perturb)
        mine = {o["name"]: o for o in bs.perceive()}
        truth = {o["name"]: o for o in oracle.perceive()}
        assert set(mine) == visible(oracle) == set(truth), scene
        for name, o in mine.items():
            d = np.linalg.norm(np.array(o["position"]) - np.array(truth[name]["position"]))
            assert d < NEAR_ORACLE, f"{scene} {name}: {d * 1000:.1f} mm from the oracle"


def test_the_default_is_rgbd_and_the_oracle_stays_selectable(bs, oracle) -> None:
    bs.reset("block_picking", 0)
    oracle.reset("block_picking", 0)
    assert bs.camera.mode == "rgbd" and oracle.camera.mode == "oracle"
    frames_only = SimBrainstem(perception="none")  # robot-sim's: it takes frames, the brain perceives them
    frames_only.reset("block_picking", 0)
    assert frames_only.camera.vision is None and frames_only.render()[0].shape == (240, 320, 3)
    with pytest.raises(RuntimeError, match="only takes frames"):
        frames_only.perceive()
    frames_only.close()
    bad = SimBrainstem(perception="lidar")
    bad.reset("block_picking", 0)
    with pytest.raises(ValueError, match="unknown perception"):
        bad.perceive()
    bad.close()


@pytest.mark.parametrize("scene", scene_names())
def test_finds_every_visible_object_near_the_oracle(bs, oracle, scene: str) -> None:
    for seed in (0, 1):
        bs.reset(scene, seed)
        oracle.reset(scene, seed)
        mine = {o["name"]: o for o in bs.perceive()}
        truth = {o["name"]: o for o in oracle.perceive()}
        assert set(mine) == visible(oracle) == set(truth), f"{scene} seed {seed}"
        for name, o in mine.items():
            d = np.linalg.norm(np.array(o["position"]) - np.array(truth[name]["position"]))
            assert d < NEAR_ORACLE, f"{scene} seed {seed} {name}: {d * 1000:.1f} mm from the oracle"
            assert set(o) == set(truth[name])  # the same fields (floor for containers)
            # Whites and greys count by their lit faces only (a white teapot's shaded inner walls look grey).
            assert o["pixels"] > 0.3 * truth[name]["pixels"]
        assert bs.depth_noise() is not None and bs.depth_noise() < 0.0005


def test_look_alikes_keep_their_names_when_one_moves(bs, monkeypatch) -> None:
    # Without the tint of their shaded sides the two white papers look exactly alike: only their tracks tell them.
    monkeypatch.setattr(pipeline, "_tint", lambda *a: None)
    for seed in (0, 1, 2):
        bs.reset("trash_sorting", seed)
        first = {o["name"]: np.array(o["position"]) for o in bs.perceive()}
        # Whichever name each paper got at first sight, it keeps while paper_1 moves, a centimetre a frame.
        at = {
            n: min(("paper_1", "paper_2"), key=lambda t: np.linalg.norm(first[n] - bs.world.object_pos(t)))
            for n in ("paper_1", "paper_2")
        }
        w = bs.world
        step = np.array([0.01, 0.0, 0.0]) * (1 if w.object_pos("paper_1")[0] < w.object_pos("paper_2")[0] else -1)
        for _ in range(4):
            w.set_free_pose("paper_1", w.object_pos("paper_1") + step)
            seen = {o["name"]: np.array(o["position"]) for o in bs.perceive()}
            for name, body in at.items():
                assert np.linalg.norm(seen[name][:2] - w.object_pos(body)[:2]) < 0.004, (seed, name)


def test_look_alikes_are_named_by_their_tint_at_first_sight(bs) -> None:
    for seed in range(5):
        bs.reset("trash_sorting", seed)
        seen = {o["name"]: np.array(o["position"]) for o in bs.perceive()}
        for name in ("paper_1", "paper_2", "can_1"):
            assert np.linalg.norm(seen[name][:2] - bs.world.object_pos(name)[:2]) < 0.004, (seed, name)


def test_a_carried_object_does_not_take_the_name_of_a_look_alike_it_hides(bs) -> None:
    # trash_sorting seed 5: the silver can looks like the two white papers (all three saturate), and the arm
    # carrying it to the bin hides paper_2. A sliver of the can's top showing 20 cm above the table is nearer, in
    # x and y, to where paper_2 was seen than to the can's last sighting; it must not take paper_2's name (which
    # then stays on the can, and the can's on paper_2: a "stray" in the bin, a replan, grasps of the wrong thing).
    bs.reset("trash_sorting", 5)
    steps = []
    for name in _while_the_arm_works(bs, "trash_sorting", every=3):
        steps = steps if steps and steps[-1] == name else [*steps, name]
        if steps.count("grasp") == 2:  # can_1 is in the bin; the second can's grasp begins
            break
        for o in bs.perceive():
            if o["name"] in ("can_1", "paper_1", "paper_2"):
                err = np.linalg.norm(np.array(o["position"][:2]) - reference_point(bs.world, o["name"])[:2])
                assert err < 0.032, f"during {name}: {o['name']} reported {err * 100:.0f} cm from it"
    assert steps.count("place_in") == 1


def test_the_drawer_handle_is_found_where_a_dark_strip_of_the_front_touches_it(bs) -> None:
    # drawer_closing seed 1: the drawer front's own face, unlit and seen edge-on, is a strip of the handle's dark
    # grey one or two pixels wide along the front, touching the handle: one component too wide to be the handle.
    # Its core, the strip eroded away, is the handle.
    bs.reset("drawer_closing", 1)
    cam = bs.camera
    vision = pipeline.RGBDPerception(cam.calib, cam.vision.table_rgb)
    handles = []
    real = vision._handle

    def spy(e, parts, comps, classes, W):
        k = next(i for i, cl in enumerate(classes) if e.part.name in cl.members)
        handles.extend(c for c in comps if c.cls == k)
        return real(e, parts, comps, classes, W)

    vision._handle = spy  # type: ignore[method-assign]
    catalogue = [catalogue_entry(spec, bs.world.model) for spec in bs.world.objects.values()]
    rgb, depth = cam.take()
    (drawer,) = vision.perceive(rgb, depth, cam.robot_mask(depth), catalogue)
    e = catalogue_entry(bs.world.objects["drawer"], bs.world.model)
    hx, hy, hz = e.part.half  # type: ignore[union-attr]
    assert max(c.diameter() for c in handles) > 2 * np.sqrt(hx * hx + hy * hy + hz * hz) * 1.05 + 0.012
    err = np.linalg.norm(np.array(drawer["position"]) - reference_point(bs.world, "drawer"))
    assert err < 0.004, f"{err * 1000:.0f} mm from the handle"


def test_a_dark_speck_beside_the_drawer_is_not_taken_for_its_handle(bs) -> None:
    # With the handle under the fingers, what is left of its colour near the drawer is a cabinet corner in its
    # own shade: a few pixels, a third of what the handle's top face shows. The drawer is then located without it.
    bs.reset("drawer_closing", 1)
    cam = bs.camera
    e = catalogue_entry(bs.world.objects["drawer"], bs.world.model)
    assert e.part is not None
    classes = [colour.ColourClass(np.array([60.0, 60.0, 66.0]), True, [e.part.name])]
    front = pipeline.Component(
        1, np.arange(400), np.c_[np.linspace(0.1, 0.3, 400), np.full(400, 0.45), np.full(400, 0.09)], np.zeros(3)
    )

    def blob(n: int, side: float) -> pipeline.Component:
        u, v = np.meshgrid(np.linspace(0, side, n), np.linspace(0, side / 2, n))
        p = np.c_[0.2 + u.ravel(), 0.43 - v.ravel(), np.full(n * n, 0.063)]
        return pipeline.Component(0, np.arange(n * n), p, np.zeros(3))

    speck, handle = blob(4, 0.012), blob(9, 0.045)
    assert cam.vision._handle(e, [front], [speck], classes, bs.width) is None
    assert cam.vision._handle(e, [front], [speck, handle], classes, bs.width) is handle


def test_the_robot_is_never_reported_as_an_object(bs) -> None:
    # While the arm works over the objects, every object reported is one the segmentation oracle sees in the
    # same frame, and it is reported on that object's footprint (a partly hidden object's visible part may lie
    # off its centre, for the oracle too).
    for scene, seed in (("block_picking", 0), ("usb_plugging", 1), ("drawer_closing", 2)):
        bs.reset(scene, seed)
        referee = Camera(bs.world, bs.width, bs.height, "oracle")
        checked = 0
        for name in _while_the_arm_works(bs, scene):
            truth = {o["name"]: o for o in referee.perceive()}
            for o in bs.perceive():
                assert o["name"] in truth, f"{scene} during {name}: {o['name']} reported, not in view"
                hx, hy, _ = catalogue_entry(bs.world.objects[o["name"]], bs.world.model).half
                err = np.linalg.norm(np.array(o["position"][:2]) - reference_point(bs.world, o["name"])[:2])
                assert err < max(hx, hy) + 0.01, f"{scene} during {name}: {o['name']} {err * 1000:.0f} mm off"
                checked += 1
        referee.close()
        assert checked > 10


def test_the_self_mask_rendered_from_the_arms_model_is_the_robot_in_the_frame(bs) -> None:
    # The brain masks the robot out with its own model at the joints it reports, seen from the calibrated camera
    # (services.perception.self_mask); against the simulator's segmentation of the same frame, while the arm moves
    # over the objects, it finds the robot's pixels all but a few at the edges. The depth is the one pass's.
    bs.reset("block_picking", 0)
    cam = bs.camera
    arm = np.flatnonzero(bs.world.model.geom_group == ROBOT_GEOM_GROUP)
    ious = []
    for _ in _while_the_arm_works(bs, "block_picking"):
        geom, depth = cam._render_geoms_and_depth()
        robot = np.isin(geom, arm)
        assert robot.sum() > 50
        np.testing.assert_array_equal(cam.depth(), depth)
        mine = cam.robot_mask()
        ious.append((mine & robot).sum() / (mine | robot).sum())
        assert (mine & ~dilate(robot)).sum() <= 5  # never much of the scene taken for the robot
    assert len(ious) >= 5 and min(ious) > 0.95 and float(np.median(ious)) > 0.99, ious


def test_the_vision_helpers_compute_what_numpy_and_scipy_do() -> None:
    from scipy import ndimage

    from services.perception.plane import median, percentile

    rng = np.random.default_rng(0)
    for n in (1, 2, 3, 10, 11, 51, 400, 1000):
        x = rng.normal(size=n)
        assert median(x) == float(np.median(x))
        for q in (0, 2, 25, 50, 97.5, 100):
            assert percentile(x, q) == float(np.percentile(x, q)), (n, q)
        assert percentile(np.round(x, 1), 2) == float(np.percentile(np.round(x, 1), 2))  # ties
        grid = rng.normal(size=(n % 7 + 1, n % 5 + 2))
        box = ndimage.convolve(grid, np.ones((3, 3)), mode="constant")
        np.testing.assert_allclose(pipeline._box3(grid), box, rtol=0, atol=1e-12)


def test_noise_raises_depth_noise(bs) -> None:
    bs.reset("block_picking", 2)
    bs.perceive()
    clean = bs.depth_noise()
    assert clean is not None and clean < 0.0005
    bs.inject_now("sensor_noise", {"duration": 1.0, "depth_std": 0.004})
    seen = bs.perceive()
    noisy = bs.depth_noise()
    assert noisy is not None and noisy > 0.0015  # the planner's NOISY threshold
    assert noisy == pytest.approx(0.004, rel=0.25)  # the frame's per-pixel depth noise, measured on the table
    assert {o["name"] for o in seen} == {"red_block", "green_block", "blue_block"}  # degraded, still seen


def test_an_occluded_object_is_missed_or_seen_by_fewer_pixels(bs) -> None:
    bs.reset("block_picking", 5)
    clean = {o["name"]: o for o in bs.perceive()}
    bs.inject_now("temporary_occlusion", {"object": "red_block", "duration": 1.0})
    hidden = {o["name"]: o for o in bs.perceive()}
    assert "red_block" not in hidden  # the plate covers it whole
    assert {"green_block", "blue_block"} <= set(hidden)
    # The plate moved half over the block: the block is seen by fewer pixels, or not at all.
    w = bs.world
    w.data.mocap_pos[w.occluder_mocap][0] += w.model.geom_size[w.occluder_geom][0]
    w.forward()
    half = {o["name"]: o for o in bs.perceive()}
    assert "red_block" not in half or half["red_block"]["pixels"] < 0.8 * clean["red_block"]["pixels"]


def test_calibration_projects_objects_onto_their_pixels(bs) -> None:
    bs.reset("block_picking", 0)
    msg, pose = bs.camera.calibration(2.5)
    assert isinstance(msg, CameraCalibration) and msg.SCHEMA == "foxglove.CameraCalibration"
    assert (msg.width, msg.height) == (320, 240) and len(msg.K) == 9 and len(msg.P) == 12
    fx, cx, fy, cy = msg.K[0], msg.K[2], msg.K[4], msg.K[5]
    q = pose["rotation"]
    x, y, z, w_ = q["x"], q["y"], q["z"], q["w"]
    R = np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w_), 2 * (x * z + y * w_)],
            [2 * (x * y + z * w_), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w_)],
            [2 * (x * z - y * w_), 2 * (y * z + x * w_), 1 - 2 * (x * x + y * y)],
        ]
    )
    t = np.array([pose["translation"][k] for k in "xyz"])
    index = bs.camera.object_index_image()
    for i, name in enumerate(bs.camera.obj_names):
        if name not in bs.world.objects:
            continue
        top = bs.world.object_pos(name) + np.array([0.0, 0.0, 0.02])
        p = R.T @ (top - t)  # optical frame: z out of the lens
        u, v = fx * p[0] / p[2] + cx, fy * p[1] / p[2] + cy
        assert index[round(v), round(u)] == i, name


def test_the_perception_benchmark_prints_its_table(capsys) -> None:
    from bench import perception as bench

    bench.main(["--seeds", "1", "--scenes", "block_picking"])
    out = capsys.readouterr().out
    rows = [line.split() for line in out.splitlines() if line.startswith("block_picking")]
    assert len(rows) == 18  # nine conditions, two pipelines
    clean = {r[2]: r for r in rows if r[1] == "clean"}
    assert clean["rgbd"][3] == clean["oracle"][3] == "3"  # three blocks in view
    assert clean["rgbd"][6:10] == ["0", "0", "0/0", "0"]  # none missed, none false, nothing unknown
    obstacle = {r[2]: r for r in rows if r[1] == "obstacle"}
    assert obstacle["rgbd"][8] == obstacle["oracle"][8] == "1/1"  # the obstacle, found as an unknown object


def test_what_it_cannot_name_it_reports_as_unknown_objects_that_keep_their_names(bs) -> None:
    # The catalogue is the known-objects file: it never grows when the simulator drops something in. An obstacle
    # on the table is unknown_1 (where it is, as tall as it is), a second one unknown_2; each keeps its name.
    bs.reset("block_stacking", 0)
    assert not [o for o in bs.perceive() if o["name"].startswith("unknown_")]
    bs.inject_now("mid_task_obstruction", {"goal": "blue_block"})
    for _ in range(25):
        bs.tick()
    first = {o["name"]: o for o in bs.perceive()}
    assert "unknown_1" in first and not any("obstacle" in n for n in first)
    p = np.array(first["unknown_1"]["position"])
    assert np.linalg.norm(p[:2] - bs.world.object_pos("obstacle_2")[:2]) < 0.01
    bs.inject_now("expected_collision", {"object": "red_block"})
    for _ in range(25):
        bs.tick()
    second = {o["name"]: o for o in bs.perceive()}
    assert {"unknown_1", "unknown_2"} <= set(second) and not any("obstacle" in n for n in second)
    assert np.linalg.norm(np.array(second["unknown_1"]["position"]) - p) < 0.005  # the same one, the same name
    assert np.linalg.norm(np.array(second["unknown_2"]["position"][:2]) - bs.world.object_pos("obstacle_1")[:2]) < 0.01
    assert "unknown_2" in bs.camera.nameable() and bs.run_skill("locate", {"object": "unknown_2"}).status == "succeeded"


def test_a_speck_of_a_tracked_objects_colour_does_not_push_it_to_a_look_alike(bs) -> None:
    # tea_pouring, seed 2: beside the white teapot a speck of its white lies at the table (its rim). Once the teapot
    # is tracked, the speck could take only the teapot's name; the assignment gave it that name and the teapot's
    # body the look-alike pen_holder's, from the second frame on (every cluster run saw the teapot 4 mm high).
    bs.reset("tea_pouring", 2)
    for _ in range(4):
        bs.tick()
        seen = {o["name"]: o for o in bs.perceive()}
        assert set(seen) == {"teapot", "cup"}, sorted(seen)
        assert abs(seen["teapot"]["top"] - 0.07) < 0.005
