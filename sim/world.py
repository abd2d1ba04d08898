"""Compiled MuJoCo world for one scene: ids, ground-truth queries, gripper contacts and grasp welds."""

from __future__ import annotations

import mujoco
import numpy as np

from sim import perturb
from sim import robot_model as rm
from sim.scenes.base import Scene

PHYSICS_DT = 0.002


class World:
    """Model + data for a scene's object set, with the lookups the skills and predicates need."""

    def __init__(self, objects: tuple, width: int, height: int) -> None:
        # objects mixes free ObjectSpecs and fixtures (sim.fixtures); all are named entities.
        # The model also holds the parked props (robot_model.PROPS); `objects` and `free` list what
        # is present in the scene: the scene's entities plus any prop injected this episode.
        self.model = mujoco.MjModel.from_xml_string(rm.build_mjcf(objects, width, height, props=True))
        self.data = mujoco.MjData(self.model)
        # Loose particles (sim.fixtures.Particles, entity = False) are in the model but no entity.
        loose = [o for o in objects if not getattr(o, "entity", True)]
        objects = tuple(o for o in objects if getattr(o, "entity", True))
        self.scene_objects = {o.name: o for o in objects}
        self.props = {p.name: p for p in rm.SPARES}  # the anomalies' props and the perturbations' distractors
        self.objects = dict(self.scene_objects)
        self.free = [o.name for o in objects if isinstance(o, rm.ObjectSpec)]
        entities = {**self.scene_objects, **self.props}
        m = self.model
        self.arm_qadr = np.array([m.joint(j).qposadr[0] for j in rm.ARM_JOINTS])
        self.arm_vadr = np.array([m.joint(j).dofadr[0] for j in rm.ARM_JOINTS])
        self.finger_qadr = m.joint(rm.FINGER_JOINTS[0]).qposadr[0]
        self.finger_qadr_r = m.joint(rm.FINGER_JOINTS[1]).qposadr[0]
        self.finger_vadr = m.joint(rm.FINGER_JOINTS[0]).dofadr[0]
        self.arm_range = np.array([m.joint(j).range for j in rm.ARM_JOINTS])  # (6, 2) rad
        self.arm_act = np.arange(6)
        self.grip_act = 6
        self.tcp_id = m.site(rm.TCP_SITE).id
        self.gripper_body = m.body(rm.GRIPPER_BODY).id
        self.pad_geoms = (m.geom(rm.LEFT_PAD).id, m.geom(rm.RIGHT_PAD).id)
        free_all = [*self.free, *self.props]
        self.obj_body = {n: m.body(getattr(o, "body", n)).id for n, o in entities.items()}
        self.root_body = {n: m.body(o.root).id for n, o in entities.items() if n not in free_all}
        self.obj_geoms = {n: self._subtree_geoms(b) for n, b in self.obj_body.items()}
        self.obj_geom = {n: m.geom(f"{n}_geom").id for n in entities}
        self.obj_qadr = {n: m.joint(f"{n}_joint").qposadr[0] for n in free_all}
        self.obj_vadr = {n: m.joint(f"{n}_joint").dofadr[0] for n in free_all}
        self.weld_id = {n: m.equality(rm.weld_name(n)).id for n in free_all}
        # A bead moves on x, y, z slide joints (sim.fixtures.Particles): 3 qpos and 3 dofs from its first joint.
        self.loose_qadr = {b: m.jnt_qposadr[m.body(b).jntadr[0]] for o in loose for b in o.bodies()}
        self.loose_body = {o.name: np.array([m.body(b).id for b in o.bodies()]) for o in loose}
        self.loose_vadr = {o.name: np.array([m.body(b).dofadr[0] for b in o.bodies()]) for o in loose}
        self.gripper_geoms = self._subtree_geoms(self.gripper_body)
        self.table_geom = m.geom(rm.TABLE_GEOM).id
        self.occluder_mocap = int(m.body_mocapid[m.body(rm.OCCLUDER).id])
        self.occluder_geom = m.geom(f"{rm.OCCLUDER}_geom").id
        # Model fields that injections and perturbations change at run time, restored at every reset.
        self.model_defaults = {
            f: getattr(m, f).copy()
            for f in (
                "geom_contype",
                "geom_conaffinity",
                "geom_size",
                "body_gravcomp",
                "body_contype",
                "body_conaffinity",
                *perturb.MODEL_FIELDS,
            )
        }
        self.perturb_defaults = perturb.Defaults(m)
        self.welded: str | None = None
        self._masks: dict[int, tuple[frozenset[int], np.ndarray]] = {}
        self._shapes: dict[str, list[int]] = {}

    def _subtree_geoms(self, body: int) -> frozenset[int]:
        m = self.model
        bodies = {body}
        for b in range(body + 1, m.nbody):  # children always have larger ids than their parent
            if m.body_parentid[b] in bodies:
                bodies.add(b)
        return frozenset(int(g) for g in range(m.ngeom) if m.geom_bodyid[g] in bodies)

    # ----- episode setup -------------------------------------------------------------------
    def reset(self, scene: Scene, rng: np.random.Generator) -> None:
        m, d = self.model, self.data
        for f, v in self.model_defaults.items():
            getattr(m, f)[:] = v
        self.perturb_defaults.restore(m)
        self.objects = dict(self.scene_objects)
        self.free = [n for n, o in self.scene_objects.items() if isinstance(o, rm.ObjectSpec)]
        mujoco.mj_resetData(m, d)  # props and the occluder go back to their parking spots (qpos0)
        d.qpos[self.arm_qadr] = rm.HOME_Q
        d.qpos[self.finger_qadr] = d.qpos[self.finger_qadr_r] = rm.FINGER_OPEN
        for name, (pos, quat) in scene.sample_poses(rng).items():
            if name in self.loose_qadr:  # a bead: its slide joints' qpos is its world position
                a = self.loose_qadr[name]
                d.qpos[a : a + 3] = pos
            elif name in self.obj_qadr:
                a = self.obj_qadr[name]
                d.qpos[a : a + 3] = pos
                d.qpos[a + 3 : a + 7] = quat
            else:  # a fixture: move its fixed root body in the model (same model for every seed)
                m.body_pos[self.root_body[name]] = pos
                m.body_quat[self.root_body[name]] = quat
        for joint, q in scene.initial_joints(rng).items():
            d.qpos[m.joint(joint).qposadr[0]] = q
        d.ctrl[self.arm_act] = rm.HOME_Q
        d.ctrl[self.grip_act] = rm.FINGER_OPEN
        d.eq_active[:] = 1
        for wid in self.weld_id.values():
            d.eq_active[wid] = 0
        self.welded = None
        mujoco.mj_forward(m, d)

    def add_prop(self, name: str, pos: np.ndarray, quat: np.ndarray | None = None) -> None:
        """Bring a parked prop into the scene at pos (at rest); from now on it is a scene object."""
        a, v = self.obj_qadr[name], self.obj_vadr[name]
        self.data.qpos[a : a + 3] = pos
        self.data.qpos[a + 3 : a + 7] = (1.0, 0.0, 0.0, 0.0) if quat is None else quat
        self.data.qvel[v : v + 6] = 0.0
        m = self.model
        m.body_gravcomp[self.obj_body[name]] = 0.0  # parked props float and collide with nothing
        geoms = list(self.obj_geoms[name])
        m.geom_contype[geoms], m.geom_conaffinity[geoms] = rm.OBJ_COLLISION_BITS
        # The broadphase also filters on the body's bits (the OR of its geoms', set at compile).
        b = self.obj_body[name]
        m.body_contype[b], m.body_conaffinity[b] = rm.OBJ_COLLISION_BITS
        if name not in self.objects:
            self.objects[name] = self.props[name]
            self.free.append(name)
        mujoco.mj_forward(self.model, self.data)

    def set_free_pose(self, name: str, pos: np.ndarray, quat: np.ndarray | None = None) -> None:
        """Teleport a free object to pos (and quat), at rest."""
        a, v = self.obj_qadr[name], self.obj_vadr[name]
        self.data.qpos[a : a + 3] = pos
        if quat is not None:
            self.data.qpos[a + 3 : a + 7] = quat
        self.data.qvel[v : v + 6] = 0.0
        mujoco.mj_forward(self.model, self.data)

    def forward(self) -> None:
        """Recompute positions and contacts after the state or the model was changed by hand."""
        mujoco.mj_forward(self.model, self.data)

    def step(self, n: int) -> None:
        mujoco.mj_step(self.model, self.data, nstep=n)

    # ----- robot state -----------------------------------------------------------------------
    @property
    def time(self) -> float:
        return float(self.data.time)

    def arm_q(self) -> np.ndarray:
        return self.data.qpos[self.arm_qadr].copy()

    def arm_qvel(self) -> np.ndarray:
        return self.data.qvel[self.arm_vadr].copy()

    def gripper_opening(self) -> float:
        return float(2.0 * self.data.qpos[self.finger_qadr])

    def tcp_pos(self) -> np.ndarray:
        return self.data.site_xpos[self.tcp_id].copy()

    def tcp_mat(self) -> np.ndarray:
        return self.data.site_xmat[self.tcp_id].reshape(3, 3).copy()

    # ----- ground truth ----------------------------------------------------------------------
    def object_pos(self, name: str) -> np.ndarray:
        return self.data.xpos[self.obj_body[name]].copy()

    def object_quat(self, name: str) -> np.ndarray:
        return self.data.xquat[self.obj_body[name]].copy()

    def object_bottom_z(self, name: str) -> float:
        # Lowest corner of the bounding box, whatever its tilt.
        R = self.data.xmat[self.obj_body[name]].reshape(3, 3)
        half = np.array(self.objects[name].half_size)
        return float(self.data.xpos[self.obj_body[name]][2] - np.abs(R[2, :]) @ half)

    def object_half(self, name: str) -> np.ndarray:
        """A free object's half extents in this episode (a perturbation may scale them: sim.perturb)."""
        return np.array(self.objects[name].half_size, dtype=float)

    def object_xmat(self, name: str) -> np.ndarray:
        return self.data.xmat[self.obj_body[name]].reshape(3, 3).copy()

    def object_speed(self, name: str) -> float:
        """Linear speed of a free object's centre (m/s)."""
        a = self.obj_vadr[name]
        return float(np.linalg.norm(self.data.qvel[a : a + 3]))

    def joint_pos(self, joint: str) -> float:
        return float(self.data.qpos[self.model.joint(joint).qposadr[0]])

    def particle_positions(self, name: str) -> np.ndarray:
        """(n, 3) centres of the beads of a loose particle set (sim.fixtures.Particles)."""
        return self.data.xpos[self.loose_body[name]].copy()

    def particle_speeds(self, name: str) -> np.ndarray:
        """(n,) linear speeds of the beads of a loose particle set (m/s)."""
        v = self.data.qvel[self.loose_vadr[name][:, None] + np.arange(3)]
        return np.linalg.norm(v, axis=1)

    def shapes(self) -> dict[str, list[dict]]:
        """Every scene entity's geoms where they really are, for a 3-D view of the truth: its MuJoCo type name,
        size (MJCF half sizes), world position, orientation (w x y z) and colour; loose beads under their set's
        name. A fixture's whole body (its root's subtree) is drawn, not only its perceivable part."""
        m, d = self.model, self.data
        out: dict[str, list[dict]] = {}
        quat = np.zeros(4)
        for name in [*self.objects, *self.loose_body]:
            shapes = []
            for g in self._shape_geoms(name):
                mujoco.mju_mat2Quat(quat, d.geom_xmat[g])
                shapes.append(
                    {
                        "type": mujoco.mjtGeom(int(m.geom_type[g])).name.removeprefix("mjGEOM_").lower(),
                        "size": m.geom_size[g].tolist(),
                        "pos": d.geom_xpos[g].tolist(),
                        "quat": quat.tolist(),
                        "rgba": m.geom_rgba[g].tolist(),
                    }
                )
            out[name] = shapes
        return out

    def _shape_geoms(self, name: str) -> list[int]:
        """The geoms shapes() draws for an entity or a bead set, found once per world."""
        geoms = self._shapes.get(name)
        if geoms is None:
            if name in self.loose_body:
                bodies = set(self.loose_body[name].tolist())
                found = frozenset(g for g in range(self.model.ngeom) if int(self.model.geom_bodyid[g]) in bodies)
            else:
                found = self._subtree_geoms(self.root_body.get(name, self.obj_body[name]))
            geoms = self._shapes[name] = sorted(found)
        return geoms

    def _geom_mask(self, geoms: frozenset[int]) -> np.ndarray:
        key = id(geoms)
        if key not in self._masks:
            mask = np.zeros(self.model.ngeom, dtype=bool)
            mask[list(geoms)] = True
            self._masks[key] = (geoms, mask)  # keeps geoms alive, so the id stays unique
        return self._masks[key][1]

    def _contacts(self) -> np.ndarray:
        """(ncon, 2) geom ids of the current contacts."""
        return self.data.contact.geom[: self.data.ncon]

    def pad_contacts(self, name: str) -> tuple[bool, bool]:
        """Whether the object touches the left and the right finger pad."""
        pairs = self._contacts()
        mine = self._geom_mask(self.obj_geoms[name])[pairs]
        # The other geom of each of the object's contacts (-1 where the contact is not the object's).
        other = np.where(mine[:, 0], pairs[:, 1], np.where(mine[:, 1], pairs[:, 0], -1))
        left, right = bool(np.any(other == self.pad_geoms[0])), bool(np.any(other == self.pad_geoms[1]))
        return left, right

    def squeezed(self) -> str | None:
        """The loose object both finger pads touch, if one is (the simulator's: what a weld may hold)."""
        return next((n for n in self.free if all(self.pad_contacts(n))), None)

    def touching(self, a: str, b: str | None = None) -> bool:
        """Whether entity a touches entity b (default: any part of the gripper)."""
        pairs = self._contacts()
        ia = self._geom_mask(self.obj_geoms[a])[pairs]
        ib = self._geom_mask(self.gripper_geoms if b is None else self.obj_geoms[b])[pairs]
        return bool(np.any((ia[:, 0] & ib[:, 1]) | (ia[:, 1] & ib[:, 0])))

    def external_force(self) -> float:
        """Sum of normal contact forces (N) pushing on the gripper and the held object from outside."""
        inner = self._geom_mask(self.gripper_geoms).copy()
        if self.welded is not None:
            inner |= self._geom_mask(self.obj_geoms[self.welded])
        pairs = self._contacts()
        side = inner[pairs]
        f6 = np.zeros(6)
        total = 0.0
        for i in np.flatnonzero(side[:, 0] != side[:, 1]):
            mujoco.mj_contactForce(self.model, self.data, int(i), f6)
            total += abs(f6[0])
        return total

    def is_held(self, name: str) -> bool:
        return self.welded == name or all(self.pad_contacts(name))

    def holding(self) -> str | None:
        if self.welded is not None:
            return self.welded
        for name in self.free:
            if all(self.pad_contacts(name)):
                return name
        return None

    # ----- grasp weld ------------------------------------------------------------------------
    def weld(self, name: str) -> None:
        """Freeze the object's current pose relative to the gripper."""
        d = self.data
        gp, gq = d.xpos[self.gripper_body], d.xquat[self.gripper_body]
        op, oq = self.object_pos(name), self.object_quat(name)
        gR = d.xmat[self.gripper_body].reshape(3, 3)
        inv_gq = np.zeros(4)
        mujoco.mju_negQuat(inv_gq, gq)
        rel_q = np.zeros(4)
        mujoco.mju_mulQuat(rel_q, inv_gq, oq)
        eq = self.weld_id[name]
        # eq_data layout for a weld: anchor on body2 (3), body2's origin in body1's frame (3),
        # body2's orientation relative to body1 (4), torque scale (1).
        self.model.eq_data[eq, 0:3] = 0.0
        self.model.eq_data[eq, 3:6] = gR.T @ (op - gp)
        self.model.eq_data[eq, 6:10] = rel_q
        self.model.eq_data[eq, 10] = 1.0
        d.eq_active[eq] = 1
        self.welded = name

    def unweld(self) -> None:
        if self.welded is not None:
            self.data.eq_active[self.weld_id[self.welded]] = 0
        self.welded = None
