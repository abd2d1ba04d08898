"""tea_pouring: pour the tea (20 beads) from the teapot into the cup."""

from __future__ import annotations

import numpy as np

from sim.fixtures import Container, Particles
from sim.robot_model import TABLE_Z, ObjectSpec
from sim.scenes.base import REST_SPEED, GroundTruth, Pose, Scene, SuccessCheck, in_container, yaw_quat
from sim.scenes.registry import register_scene

# The teapot: an open square pot, 6.4 cm wide (the open gripper spans 9 cm) and 7 cm tall, 5 mm walls.
HALF_W, HALF_H, WALL, FLOOR = 0.032, 0.035, 0.005, 0.005
TEAPOT = ObjectSpec(
    "teapot",
    "white",
    (0.92, 0.92, 0.88, 1.0),
    half_size=(HALF_W, HALF_W, HALF_H),
    mass=0.15,
    shape="composite",
    kind="teapot",
    # The walls stand on the floor plate: only the plate touches the table (4 contacts, not 20).
    parts=(
        ("box", (HALF_W, HALF_W, FLOOR / 2), (0, 0, -HALF_H + FLOOR / 2)),
        ("box", (WALL / 2, HALF_W, HALF_H - FLOOR / 2), (HALF_W - WALL / 2, 0, FLOOR / 2)),
        ("box", (WALL / 2, HALF_W, HALF_H - FLOOR / 2), (-HALF_W + WALL / 2, 0, FLOOR / 2)),
        ("box", (HALF_W - WALL, WALL / 2, HALF_H - FLOOR / 2), (0, HALF_W - WALL / 2, FLOOR / 2)),
        ("box", (HALF_W - WALL, WALL / 2, HALF_H - FLOOR / 2), (0, -HALF_W + WALL / 2, FLOOR / 2)),
    ),
)
INNER = HALF_W - WALL  # the teapot's inside half width
# RLBench's pour_from_cup_to_cup pours 20 drops too; 1 cm beads lie in one layer on the teapot's floor.
TEA = Particles("tea", count=20, radius=0.005)
# The target: a wide cup (13 cm inside, 7 cm deep), so a pour from the lip lands inside.
CUP = Container("cup", "teal", (0.1, 0.55, 0.55, 1.0), inner_half=(0.065, 0.065), height=0.07, kind="cup")

# At least 80 % of the tea in the cup (the task's definition; RLBench's pour_from_cup_to_cup asks all 20
# drops inside the target cup's success sensor), every bead and the teapot at rest (REST_SPEED, as the
# other scenes), and the teapot not left in the cup.
POURED_FRACTION = 0.8
GRID = 5  # the beads start on 20 of the 25 points of a 5 x 5 grid over the teapot's floor


def _pose(x: float, y: float, z: float, yaw: float = 0.0) -> Pose:
    return np.array([x, y, TABLE_Z + z]), yaw_quat(yaw)


def _inside(p: np.ndarray, radius: float, centre: np.ndarray, xmat: np.ndarray, half: tuple, rim: float) -> np.ndarray:
    """Per bead: centre over the inner footprint, bottom below the rim, centre above the floor's bottom."""
    local = (p - centre) @ xmat  # rows: each bead in the vessel's frame
    over = (np.abs(local[:, 0]) < half[0]) & (np.abs(local[:, 1]) < half[1])
    return over & (local[:, 2] - radius < rim) & (local[:, 2] > 0.0)


@register_scene("tea_pouring")
class TeaPouring(Scene):
    objects = (TEAPOT, CUP, TEA)
    time_limit = 40.0
    default_target = "teapot"

    def sample_poses(self, rng: np.random.Generator) -> dict[str, Pose]:
        # Bands as in toy_storing: the cup at the back, the teapot in front (its corners reach 4.5 cm).
        cup = _pose(rng.uniform(0.0, 0.28), rng.uniform(0.56, 0.64), 0.0)
        yaw = float(rng.uniform(0, np.pi / 2))
        pot = _pose(rng.uniform(0.0, 0.28), rng.uniform(0.30, 0.40), HALF_H, yaw)
        poses = {"cup": cup, "teapot": pot}
        # The beads rest on the teapot's floor, 0.75 mm apart at most (no contact between them: settled).
        pitch = 2 * (INNER - TEA.radius - 0.0005) / (GRID - 1)
        slots = rng.permutation(GRID * GRID)[: TEA.count]
        c, s = np.cos(yaw), np.sin(yaw)
        z = FLOOR + TEA.radius
        for name, k in zip(TEA.bodies(), slots, strict=True):
            lx, ly = np.array([k % GRID, k // GRID]) * pitch - (GRID - 1) * pitch / 2 + rng.uniform(-2e-4, 2e-4, 2)
            x, y = pot[0][0] + c * lx - s * ly, pot[0][1] + s * lx + c * ly
            poses[name] = (np.array([x, y, TABLE_Z + z]), np.array([1.0, 0.0, 0.0, 0.0]))
        return poses

    def goal_of(self, obj: str) -> str | None:
        return None  # the teapot goes over the cup, never into it

    def check(self, gt: GroundTruth) -> SuccessCheck:
        p, speed = gt.particle_positions(TEA.name), gt.particle_speeds(TEA.name)
        r = TEA.radius
        in_cup = _inside(p, r, gt.object_pos(CUP.name), gt.object_xmat(CUP.name), CUP.inner_half, CUP.height)
        pot_c = gt.object_pos(TEAPOT.name) - gt.object_xmat(TEAPOT.name)[:, 2] * (HALF_H - FLOOR)
        in_pot = _inside(p, r, pot_c, gt.object_xmat(TEAPOT.name), (INNER, INNER), 2 * HALF_H - FLOOR)
        n, k = len(p), int(in_cup.sum())
        details = {
            "tea_in_cup": k,
            "tea_in_teapot": int(in_pot.sum()),
            "tea_spilled": int(n - k - in_pot.sum()),
            "tea_count": n,
        }
        need = int(np.ceil(POURED_FRACTION * n))
        if k < need:
            return SuccessCheck(
                False, f"{k} of {n} beads of tea in the cup, needs {need} ({POURED_FRACTION:.0%})", details
            )
        if in_container(gt, TEAPOT.name, CUP)[0]:
            return SuccessCheck(False, "the tea is in the cup, but so is the teapot", details)
        moving = int((speed > REST_SPEED).sum())
        if moving or gt.object_speed(TEAPOT.name) > REST_SPEED:
            return SuccessCheck(
                False, f"{k} of {n} beads in the cup, but {moving} beads or the teapot still move", details
            )
        return SuccessCheck(True, f"{k} of {n} beads of tea poured into the cup and at rest", details)
