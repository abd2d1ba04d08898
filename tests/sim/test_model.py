"""The MJCF compiles as specified and its kinematics match the UR5e DH table."""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest

from shared.arm.kinematics import IKSolver
from sim import robot_model as rm
from sim.scenes import get_scene
from sim.world import World


def dh_tcp(q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Standard-DH forward kinematics of the UR5e, plus the tool offset along the flange z axis."""
    T = np.eye(4)
    for i in range(6):
        d, a, al = rm.UR5E_DH["d"][i], rm.UR5E_DH["a"][i], rm.UR5E_DH["alpha"][i]
        ct, st, ca, sa = math.cos(q[i]), math.sin(q[i]), math.cos(al), math.sin(al)
        T = T @ np.array(
            [[ct, -st * ca, st * sa, a * ct], [st, ct * ca, -ct * sa, a * st], [0, sa, ca, d], [0, 0, 0, 1]]
        )
    return T[:3, 3] + T[:3, 2] * rm.TCP_OFFSET, T[:3, :3]


def test_model_compiles_with_expected_structure() -> None:
    scene = get_scene("block_picking")()
    w = World(scene.objects, 320, 240)
    m = w.model
    assert m.opt.timestep == pytest.approx(0.002)
    assert m.opt.integrator == mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    assert m.nu == 7  # six joint position servos + one gripper actuator
    assert all(m.actuator_gaintype[i] == mujoco.mjtGain.mjGAIN_FIXED for i in range(m.nu))
    assert m.camera(rm.CAMERA).id >= 0 and m.site(rm.TCP_SITE).id >= 0
    welds = [i for i in range(m.neq) if m.eq_type[i] == mujoco.mjtEq.mjEQ_WELD]
    assert len(welds) == len(scene.objects) + len(rm.SPARES)  # the props and distractors are graspable too
    assert not any(m.eq_active0[i] for i in welds)  # declared inactive
    for o in scene.objects:
        assert m.body_mass[m.body(o.name).id] == pytest.approx(0.05)


def test_home_tcp_matches_dh_forward_kinematics() -> None:
    ik = IKSolver()
    rng = np.random.default_rng(0)
    for q in [np.array(rm.HOME_Q)] + [rng.uniform(-3, 3, 6) for _ in range(10)]:
        pos, R = ik.fk(q)
        dh_pos, dh_R = dh_tcp(q)
        assert np.linalg.norm(pos - dh_pos) < 0.002  # Menagerie's offsets vs the DH table
        assert np.allclose(R, dh_R, atol=1e-6)
    home, R = ik.fk(np.array(rm.HOME_Q))
    assert R[:, 2] @ np.array([0, 0, -1.0]) > 0.999  # gripper points straight down at home
    assert home[2] > rm.TABLE_Z + 0.2


def test_reset_places_blocks_apart_in_reach(bs) -> None:
    for seed in range(10):
        bs.reset("block_picking", seed)
        objs = bs.state()["objects"]
        xy = [np.array(o["position"][:2]) for o in objs.values()]
        assert all(np.linalg.norm(a - b) >= 0.08 for i, a in enumerate(xy) for b in xy[i + 1 :])
        for o in objs.values():
            assert o["position"][2] == pytest.approx(rm.TABLE_Z + 0.02, abs=1e-3)
            assert math.hypot(*o["position"][:2]) < 0.7
