"""What the pipeline cannot name: whatever stands on the table that no known object explains, reported as
`unknown_<n>` with its box, position and height. An obstacle dropped on the table is `unknown_1` to the brain,
never the simulator's name for it; the name stays with it from frame to frame by where it was last seen.

A known object's own pixels, the pixels around them (its rim, mixed with what lies beyond) and the points of its
shaded sides (within its footprint and no higher than its top) are its, not something else's; inside a
container, only its walls and its floor are: what stands in it above the floor is something else.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from scipy import ndimage

from services.perception.geometry import describe

MIN_PIXELS = 50  # a smaller patch is a speck (a bead of tea, a fringe of the arm), not an object
MIN_HEIGHT = 0.01  # m: its top at least this far above the table plane
CLAIM_PIXELS = 2  # pixels around a known object's own that are its rim
CLAIM_MARGIN = 0.01  # m around a known object's footprint and above its top that are its sides
ROBOT_PIXELS = 2  # pixels around the robot's mask left out (a fringe where the arm's edge meets the table)
TOUCH_PIXELS = 2  # a patch this close to those is the arm's business: not reported while it is there
WALL_BAND = 0.015  # m inside a container's rim that are its walls, and above its floor that is its floor
TRACK_REACH = 0.06  # m: an unknown seen this close to where one was seen last is that one
NOISE_SIGMAS = 4.0  # on a noisy frame, an unknown's top is at least this many times the depth noise up
PREFIX = "unknown_"


@dataclass(frozen=True)
class Claim:
    """What a known object seen in this frame explains: its pixels, its footprint, its top, a container's floor."""

    idx: np.ndarray  # flat pixel indices
    lo: np.ndarray  # x-y bounds of its points (m)
    hi: np.ndarray
    top: float
    floor: float | None = None


def dilate(mask: np.ndarray, pixels: int = 1) -> np.ndarray:
    """Grown by `pixels` in the 8-neighbourhood (a square of side 2 * pixels + 1), nothing from beyond the edges:
    what ndimage.binary_dilation with a 3x3 structure and that many iterations gives, as shifted ORs in a fraction
    of its time (perception does this on every frame)."""
    out = mask.copy()
    for _ in range(pixels):
        grown = out.copy()
        grown[1:] |= out[:-1]
        grown[:-1] |= out[1:]
        row = grown.copy()
        grown[:, 1:] |= row[:, :-1]
        grown[:, :-1] |= row[:, 1:]
        out = grown
    return out


def is_unknown(name: str) -> bool:
    return name.startswith(PREFIX)


class Unknowns:
    """Per episode: the unknown objects seen so far (where each was last), so each keeps its number."""

    def __init__(self) -> None:
        self.tracks: dict[str, np.ndarray] = {}
        self.count = 0

    def reset(self) -> None:
        self.tracks.clear()
        self.count = 0

    def find(
        self,
        fg: np.ndarray,
        robot: np.ndarray,
        claims: list[Claim],
        lift: Callable[[np.ndarray], np.ndarray],
        h: np.ndarray,
        shape: tuple[int, int],
        band: float,
        robust: int,
        sigma: float = 0.0,
    ) -> list[dict]:
        """The unknown objects of one frame. fg, robot, h: per pixel (flat) the foreground, the robot's mask and the
        height above the table plane; lift: world points of flat pixel indices."""
        H, W = shape
        eight = np.ones((3, 3), dtype=bool)
        claimed = np.zeros(H * W, dtype=bool)
        for c in claims:
            claimed[c.idx] = True
        claimed = dilate(claimed.reshape(H, W), CLAIM_PIXELS)
        near_robot = dilate(robot.reshape(H, W), ROBOT_PIXELS)
        left = fg.reshape(H, W) & ~claimed & ~near_robot
        # A patch that touches the arm's silhouette may be the part of something it hides (the rest of a shoe the
        # gripper is over, a held teapot's shaded side): it is reported once the arm is clear of it.
        by_robot = dilate(near_robot, TOUCH_PIXELS)
        idx = np.flatnonzero(left)
        if len(idx) < MIN_PIXELS:
            return []
        p = lift(idx)
        theirs = np.zeros(len(idx), dtype=bool)
        for c in claims:
            theirs |= _explained(p, c)
        left.reshape(-1)[idx[theirs]] = False
        lab, n = ndimage.label(left, structure=eight)
        if n == 0:
            return []
        found = []
        for i, sl in enumerate(ndimage.find_objects(lab)):
            if sl is None:
                continue
            rr, cc = np.nonzero(lab[sl] == i + 1)
            if len(rr) < MIN_PIXELS:
                continue
            if by_robot[sl][lab[sl] == i + 1].any():
                continue
            own = (rr + sl[0].start) * W + (cc + sl[1].start)
            heights = h[own]
            k = len(heights) - min(3, len(heights))
            tall = float(np.partition(heights, k)[k])  # the third highest: a stray point above does not count
            if tall < max(MIN_HEIGHT, NOISE_SIGMAS * sigma):  # on a noisy frame, not the noise's own bumps
                continue
            found.append((own, lift(own), tall))
        return self._named(found, band, robust)

    def _named(self, found: list[tuple[np.ndarray, np.ndarray, float]], band: float, robust: int) -> list[dict]:
        """Each patch under the name of the nearest unknown seen before (within TRACK_REACH), nearest pairs
        first, else under a new number."""
        xy = [pts[:, :2].mean(0) for _, pts, _ in found]
        pairs = sorted(
            (float(np.linalg.norm(xy[j] - t[:2])), j, name)
            for j in range(len(found))
            for name, t in self.tracks.items()
        )
        names: dict[int, str] = {}
        taken: set[str] = set()
        for d, j, name in pairs:
            if d <= TRACK_REACH and j not in names and name not in taken:
                names[j] = name
                taken.add(name)
        out = []
        for j, (own, pts, tall) in enumerate(found):
            if j not in names:
                self.count += 1
                names[j] = f"{PREFIX}{self.count}"
            seen = describe(names[j], "centre", tall / 2, len(own), pts, band=band, robust=robust)
            self.tracks[names[j]] = np.array([*xy[j], seen["top"]])
            out.append(seen)
        return out


def _explained(p: np.ndarray, c: Claim) -> np.ndarray:
    """Which of the points p a known object explains: its sides (in its footprint, no higher than its top); for a
    container, its walls and its floor only."""
    m = CLAIM_MARGIN
    x, y, z = p[:, 0], p[:, 1], p[:, 2]
    inside = (x >= c.lo[0] - m) & (x <= c.hi[0] + m) & (y >= c.lo[1] - m) & (y <= c.hi[1] + m) & (z <= c.top + m)
    if c.floor is None:
        return inside
    to_rim = np.minimum(np.minimum(x - c.lo[0], c.hi[0] - x), np.minimum(y - c.lo[1], c.hi[1] - y))
    return inside & ((to_rim < WALL_BAND) | (z < c.floor + WALL_BAND))
