"""The arm's frames from its joint readings (shared.arm.frames) are where MuJoCo puts its bodies, for any joints and
finger opening: the transforms a 3-D view draws are the arm's, computed as a driver would, from the model alone."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from shared.arm.frames import LINKS, TOOL, WORLD, ArmFrames, Frame
from sim import SimBrainstem

pytestmark = pytest.mark.sim


def compose(frames: list[Frame]) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Each frame's world pose (position, quaternion w x y z), chaining parent to child."""
    poses = {WORLD: (np.zeros(3), np.array([1.0, 0.0, 0.0, 0.0]))}
    for f in frames:
        p, q = poses[f.parent]  # a parent always comes before its children
        x, y, z, w = f.rotation
        moved, quat = np.zeros(3), np.zeros(4)
        mujoco.mju_rotVecQuat(moved, np.array(f.translation), q)
        mujoco.mju_mulQuat(quat, q, np.array([w, x, y, z]))
        poses[f.child] = (p + moved, quat)
    return poses


def test_the_frames_chain_from_the_world_to_the_tool() -> None:
    bs = SimBrainstem()
    bs.reset("block_picking", 0)
    frames = ArmFrames(bs.world.model).frames(bs.world.arm_q().tolist(), bs.world.gripper_opening())
    assert [f.child for f in frames] == [*LINKS, TOOL]
    assert frames[0].parent == WORLD and frames[-1].parent == "gripper"
    assert {f.parent for f in frames} <= {WORLD, *LINKS}
    for f in frames:
        assert np.linalg.norm(f.rotation) == pytest.approx(1.0)
    bs.close()


@pytest.mark.parametrize("seed", range(5))
def test_each_frame_is_where_mujoco_puts_its_body(seed: int) -> None:
    bs = SimBrainstem()
    bs.reset("block_picking", 0)
    w = bs.world
    rng = np.random.default_rng(seed)
    w.data.qpos[w.arm_qadr] = rng.uniform(-3.0, 3.0, 6)
    w.data.qpos[w.finger_qadr] = w.data.qpos[w.finger_qadr_r] = rng.uniform(0.0, 0.045)
    mujoco.mj_forward(w.model, w.data)
    poses = compose(ArmFrames(w.model).frames(w.arm_q().tolist(), w.gripper_opening()))
    for name in LINKS:
        body = w.model.body(name).id
        pos, quat = poses[name]
        assert np.allclose(pos, w.data.xpos[body], atol=1e-9), name
        assert min(np.abs(quat - w.data.xquat[body]).max(), np.abs(quat + w.data.xquat[body]).max()) < 1e-9, name
    assert np.allclose(poses[TOOL][0], w.tcp_pos(), atol=1e-9)
    bs.close()
