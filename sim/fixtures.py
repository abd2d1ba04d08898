"""Fixtures: bodies fixed to the table (containers, a drawer cabinet, a push button), with their own MJCF.

A fixture's root body is placed at reset (model.body_pos / body_quat, so one compiled model serves
every seed); `body` is the body whose geoms form the perceivable, nameable entity; `locate` says
which point perception reports for it:
  "opening" the centre of the rim (x-y centre of the walls' footprint, z the rim top),
  "top"     the centre of the top face (z = the face's height),
  "handle"  the centre of the anchor geom (the drawer handle).
"""

from __future__ import annotations

from dataclasses import dataclass

# Fixtures touch the gripper, the table and the objects, never the arm links (cf. robot_model).
_COLLIDE = 'contype="1" conaffinity="1"'
_FRICTION = 'friction="0.8 0.01 0.001"'


def _box(name: str, half: tuple[float, float, float], pos: tuple[float, float, float], rgba: str) -> str:
    h = " ".join(f"{v:g}" for v in half)
    p = " ".join(f"{v:g}" for v in pos)
    nm = f'name="{name}" ' if name else ""
    return f'<geom {nm}type="box" size="{h}" pos="{p}" rgba="{rgba}" {_FRICTION} {_COLLIDE}/>'


def _rgba(rgba: tuple[float, float, float, float]) -> str:
    return " ".join(f"{v:g}" for v in rgba)


def _describe(thing: Fixture | Particles, shape: str, **extra: object) -> dict:
    """What the scene info says of a fixture (or of the beads): never graspable."""
    return (
        {"name": thing.name, "colour": thing.colour, "kind": thing.kind, "shape": shape} | extra | {"graspable": False}
    )


class Fixture:
    """What every fixture shares: its entity body is named after it, and by default so is its root body."""

    name: str
    colour: str
    kind: str

    @property
    def root(self) -> str:
        return self.name

    @property
    def body(self) -> str:
        return self.name

    def contact_xml(self) -> str:
        return ""  # nothing of its own to exclude from contact


class JointedFixture(Fixture):
    """A fixture with a moving part on a joint named `<name>_joint`."""

    @property
    def joint(self) -> str:
        return f"{self.name}_joint"


@dataclass(frozen=True)
class Container(Fixture):
    """An open-topped box: a floor and four walls. inner_half is the inside half-extent (x, y)."""

    name: str
    colour: str
    rgba: tuple[float, float, float, float]
    inner_half: tuple[float, float] = (0.06, 0.06)
    height: float = 0.06
    wall: float = 0.008
    floor: float = 0.006
    kind: str = "container"
    locate: str = "opening"
    graspable: bool = False
    anchor_geom: str | None = None

    @property
    def outer_half(self) -> tuple[float, float]:
        return self.inner_half[0] + self.wall, self.inner_half[1] + self.wall

    def xml(self) -> str:
        hx, hy = self.inner_half
        w, h, f = self.wall, self.height, self.floor
        c = _rgba(self.rgba)
        geoms = [
            _box(f"{self.name}_geom", (hx + w, hy + w, f / 2), (0, 0, f / 2), c),
            _box(f"{self.name}_wall0", (w / 2, hy + w, h / 2), (hx + w / 2, 0, h / 2), c),
            _box(f"{self.name}_wall1", (w / 2, hy + w, h / 2), (-hx - w / 2, 0, h / 2), c),
            _box(f"{self.name}_wall2", (hx, w / 2, h / 2), (0, hy + w / 2, h / 2), c),
            _box(f"{self.name}_wall3", (hx, w / 2, h / 2), (0, -hy - w / 2, h / 2), c),
        ]
        return f'\n    <body name="{self.name}" pos="0 0 0">{"".join(geoms)}</body>'

    def to_dict(self) -> dict:
        inner = [2 * self.inner_half[0], 2 * self.inner_half[1], self.height - self.floor]
        return _describe(self, "open_box", inner_size=inner)


@dataclass(frozen=True)
class Drawer(JointedFixture):
    """A cabinet (root, fixed) with a drawer on a slide joint opening toward -y of the cabinet frame.

    Joint `<name>_joint` measures the opening in metres: 0 closed, `travel` fully open.
    """

    name: str = "drawer"
    colour: str = "white"
    rgba: tuple[float, float, float, float] = (0.92, 0.92, 0.9, 1.0)
    travel: float = 0.15
    kind: str = "drawer"
    locate: str = "handle"
    graspable: bool = False

    @property
    def root(self) -> str:
        return "cabinet"

    @property
    def anchor_geom(self) -> str:
        return f"{self.name}_handle"

    # Cabinet outer half extents (x, y) and height; its front face is at y = -HALF_Y.
    HALF_X, HALF_Y, HEIGHT = 0.12, 0.10, 0.10

    def xml(self) -> str:
        cab = "0.45 0.33 0.25 1"
        d = _rgba(self.rgba)
        hx, hy, H = self.HALF_X, self.HALF_Y, self.HEIGHT
        cabinet = [
            _box("cabinet_top", (hx, hy, 0.005), (0, 0, H - 0.005), cab),
            _box("cabinet_side0", (0.005, hy, H / 2 - 0.005), (hx - 0.005, 0, H / 2 - 0.005), cab),
            _box("cabinet_side1", (0.005, hy, H / 2 - 0.005), (-hx + 0.005, 0, H / 2 - 0.005), cab),
            _box("cabinet_back", (hx - 0.01, 0.005, H / 2 - 0.005), (0, hy - 0.005, H / 2 - 0.005), cab),
        ]
        # Drawer (closed): a tray 8 mm above the table, its front panel flush with the cabinet front.
        n = self.name
        drawer = [
            _box(f"{n}_geom", (0.104, 0.09, 0.004), (0, 0, 0.012), d),
            _box(f"{n}_side0", (0.004, 0.09, 0.03), (0.101, 0, 0.04), d),
            _box(f"{n}_side1", (0.004, 0.09, 0.03), (-0.101, 0, 0.04), d),
            _box(f"{n}_back", (0.097, 0.004, 0.03), (0, 0.086, 0.04), d),
            _box(f"{n}_front", (0.109, 0.005, 0.041), (0, -hy + 0.005, 0.05), d),
            # 5 cm wide, 2.5 cm deep: the open fingers fit around its sides to pinch it (the pull skill).
            _box(self.anchor_geom, (0.025, 0.0125, 0.008), (0, -hy - 0.0125, 0.055), "0.2 0.2 0.22 1"),
        ]
        return f"""
    <body name="cabinet" pos="0 0 0">{"".join(cabinet)}
      <body name="{n}" pos="0 0 0">
        <joint name="{self.joint}" type="slide" axis="0 -1 0" range="0 {self.travel}" limited="true"
               damping="8" frictionloss="0.3" armature="0.05"/>
        <inertial mass="0.5" pos="0 0 0.04" diaginertia="0.002 0.002 0.003"/>
        {"".join(drawer)}
      </body>
    </body>"""

    def contact_xml(self) -> str:
        # The cabinet is fixed, i.e. welded to the world, so the parent-child filter does not
        # apply to the drawer (field notes): exclude the pair explicitly.
        return f'\n    <exclude body1="cabinet" body2="{self.name}"/>'

    def to_dict(self) -> dict:
        return _describe(self, "drawer", travel=self.travel, opens_toward="-y")


@dataclass(frozen=True)
class Button(JointedFixture):
    """A spring-loaded push button: a fixed housing with a cap on a vertical slide joint.

    Joint `<name>_joint` is 0 at rest and -travel fully pressed; the spring returns the cap.
    """

    name: str = "button"
    colour: str = "red"
    rgba: tuple[float, float, float, float] = (0.85, 0.1, 0.1, 1.0)
    travel: float = 0.015
    stiffness: float = 300.0  # N/m: ~4.5 N at full travel
    kind: str = "button"
    locate: str = "top"
    graspable: bool = False
    anchor_geom: str | None = None

    @property
    def root(self) -> str:
        return f"{self.name}_base"

    CAP_RADIUS, CAP_HALF, HOUSING_HALF = 0.022, 0.01, 0.015

    def xml(self) -> str:
        n, H = self.name, 2 * self.HOUSING_HALF
        housing = _box(f"{n}_housing", (0.035, 0.035, self.HOUSING_HALF), (0, 0, self.HOUSING_HALF), "0.25 0.25 0.27 1")
        # gravcomp keeps the cap at its rest height instead of sagging onto the spring.
        return f"""
    <body name="{self.root}" pos="0 0 0">{housing}
      <body name="{n}" pos="0 0 {H}" gravcomp="1">
        <joint name="{self.joint}" type="slide" axis="0 0 1" range="-{self.travel} 0" limited="true"
               stiffness="{self.stiffness}" springref="0" damping="3" armature="0.01"/>
        <geom name="{n}_geom" type="cylinder" size="{self.CAP_RADIUS} {self.CAP_HALF}" pos="0 0 {self.CAP_HALF + 0.002}"
              mass="0.02" rgba="{_rgba(self.rgba)}" {_FRICTION} {_COLLIDE}/>
      </body>
    </body>"""

    def contact_xml(self) -> str:
        # Field-notes pitfall: a fixed base is welded to the world, so the cap would collide with it.
        return f'\n    <exclude body1="{self.root}" body2="{self.name}"/>'

    def to_dict(self) -> dict:
        return _describe(self, "push_button", travel=self.travel)


@dataclass(frozen=True)
class Port(Fixture):
    """A socket fixed to the table: a housing with a rectangular hole (the socket) in its top face.

    The socket runs along the housing's long (y) axis, centred, so the centre of the housing's top
    face, which perception reports ("top"), is the centre of the socket's mouth. The top is a thin
    faceplate overhanging the housing's sides: the sides the camera sees obliquely would otherwise
    lie in perception's top-face band and pull the located centre ~0.5 mm toward the camera.
    """

    name: str = "usb_port"
    colour: str = "black"
    rgba: tuple[float, float, float, float] = (0.12, 0.12, 0.14, 1.0)
    socket_half: tuple[float, float] = (0.0055, 0.0085)  # hole half extent (x, y)
    depth: float = 0.014  # hole depth below the top face
    outer_half: tuple[float, float] = (0.02, 0.03)
    height: float = 0.03
    plate: float = 0.002  # faceplate thickness
    inset: float = 0.004  # how far the housing's sides stand back under the faceplate
    kind: str = "usb_port"
    locate: str = "top"
    graspable: bool = False
    anchor_geom: str | None = None

    def xml(self) -> str:
        (sx, sy), (hx, hy), H, D, P = self.socket_half, self.outer_half, self.height, self.depth, self.plate
        n, c = self.name, _rgba(self.rgba)
        bx, by = hx - self.inset, hy - self.inset  # the housing under the faceplate
        zw, hw, zp = (H - D + H - P) / 2, (D - P) / 2, H - P / 2
        geoms = [
            # Below the socket, then its walls, then the faceplate around the mouth.
            _box(f"{n}_geom", (bx, by, (H - D) / 2), (0, 0, (H - D) / 2), c),
            _box(f"{n}_side0", ((bx - sx) / 2, by, hw), ((bx + sx) / 2, 0, zw), c),
            _box(f"{n}_side1", ((bx - sx) / 2, by, hw), (-(bx + sx) / 2, 0, zw), c),
            _box(f"{n}_end0", (sx, (by - sy) / 2, hw), (0, (by + sy) / 2, zw), c),
            _box(f"{n}_end1", (sx, (by - sy) / 2, hw), (0, -(by + sy) / 2, zw), c),
            _box(f"{n}_plate0", ((hx - sx) / 2, hy, P / 2), ((hx + sx) / 2, 0, zp), c),
            _box(f"{n}_plate1", ((hx - sx) / 2, hy, P / 2), (-(hx + sx) / 2, 0, zp), c),
            _box(f"{n}_plate2", (sx, (hy - sy) / 2, P / 2), (0, (hy + sy) / 2, zp), c),
            _box(f"{n}_plate3", (sx, (hy - sy) / 2, P / 2), (0, -(hy + sy) / 2, zp), c),
        ]
        return f'\n    <body name="{n}" pos="0 0 0">{"".join(geoms)}</body>'

    def to_dict(self) -> dict:
        size = [2 * self.outer_half[0], 2 * self.outer_half[1], self.height]
        socket = [2 * self.socket_half[0], 2 * self.socket_half[1], self.depth]
        return _describe(self, "socket", size=size, socket_size=socket)


@dataclass(frozen=True)
class Particles:
    """Loose beads standing in for a liquid: `count` spheres named `<name>_<i>`, no named entity.

    They are in the model, but the world keeps them out of its entities (`entity = False`), so
    perception, the skills and the planner never see or name them; success predicates read them through
    GroundTruth.particle_positions. A scene places every bead at reset (its sample_poses names them).
    Cheap contacts: priority makes the beads' own settings rule every contact they make: condim 1
    (frictionless, so they flow like a liquid and cost one constraint row each); they never touch the
    arm links. A frictionless sphere feels no torque, so each bead moves on three slide joints (x, y, z)
    instead of a free joint: the same motion with half the dofs (the solver's cost grows with them).
    The joints' damping is the tea's viscosity; it also brings a spilled bead to rest.
    Their contacts are stiff (solref 0.005): with the default, a bead dropped 20 cm sank 11 mm into a
    cup's floor and fell through it; now 1 mm.
    """

    name: str = "tea"
    colour: str = "brown"
    rgba: tuple[float, float, float, float] = (0.55, 0.3, 0.1, 1.0)
    count: int = 20
    radius: float = 0.005
    mass: float = 0.0005  # ~ water: 0.52 g for a 1 cm bead
    damping: float = 0.0025  # N s/m: a bead's speed decays with m/damping = 0.2 s
    kind: str = "particles"
    graspable: bool = False
    entity = False  # a class attribute, not a field: the beads are never a scene entity

    def bodies(self) -> list[str]:
        return [f"{self.name}_{i}" for i in range(self.count)]

    def xml(self) -> str:
        c = _rgba(self.rgba)
        out = []
        for i, b in enumerate(self.bodies()):
            # Parked in a row off the table until the scene places them. ref = the parking spot, so a
            # joint's qpos is the bead's world coordinate; armature 0 overrides the arm joints' default.
            park = (2.0 + 0.03 * i, -1.0, -0.75 + self.radius)
            joints = "".join(
                f'<joint name="{b}_{a}" type="slide" axis="{axis}" ref="{r:g}" limited="false" '
                f'damping="{self.damping:g}" armature="0"/>'
                for a, axis, r in zip("xyz", ("1 0 0", "0 1 0", "0 0 1"), park, strict=True)
            )
            out.append(
                f'\n    <body name="{b}" pos="{park[0]:g} {park[1]:g} {park[2]:g}">{joints}'
                f'<geom name="{b}_geom" type="sphere" size="{self.radius:g}" mass="{self.mass:g}" rgba="{c}" '
                f'condim="1" priority="1" solref="0.005 1" {_COLLIDE}/></body>'
            )
        return "".join(out)

    def contact_xml(self) -> str:
        return ""  # the beads are not a fixture, but robot_model asks every non-object for its exclusions

    def to_dict(self) -> dict:
        return _describe(self, "spheres", count=self.count, radius=self.radius)
