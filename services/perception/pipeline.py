"""A tabletop RGB-D pipeline: objects from the colour and depth images, the calibration and the catalogue.

Per frame (RGBDPerception.perceive):
 1. lift every pixel to the world with the calibration; fit the table plane (RANSAC + least squares, plane.py);
    depth_noise = the robust scatter of the points near it (the frame-quality signal);
 2. foreground = points more than max(FG_MIN, FG_SIGMAS sigma) above the plane, less the robot's own pixels
    (the self-filter: a mask rendered from the robot's model at its joint state, grown by a pixel);
    a noisy frame's depth (sigma from the table itself) is median-filtered (3x3) for the geometry;
 3. white balance from the table's pixels; a colour class per foreground pixel (services.perception.colour), its
    tolerances widened by the colour noise measured on the table;
 4. connected components per class, each with its unclassified rim at its own height (edge pixels whose
    colour is mixed with the table's); each matched to a catalogue entry of its class by size, height and,
    for entries that look alike (two white papers), the tint of their shaded sides and their position: a
    Hungarian assignment whose cost includes the distance to where the entry was last seen (its track), so
    look-alikes keep their names from frame to frame; components left over join an entry's if together
    they still fit its size (an object split by the arm across it);
 5. each entry's points through the same geometry as the oracle (services.perception.geometry); a drawer's handle is
    found by its own colour class next to the drawer;
 6. what is left of the foreground that no known object explains, in patches: each an unknown object
    (services.perception.unknown), `unknown_<n>`, its number kept from frame to frame by where it was.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import ndimage
from scipy.optimize import linear_sum_assignment

from services.perception import colour, plane
from services.perception.calibration import Calibration
from services.perception.catalogue import Entry
from services.perception.geometry import TOP_FACE_BAND, describe
from services.perception.unknown import Claim, Unknowns, dilate
from shared.program.predicates import NOISY_FRAME

FG_MIN = 0.004  # m above the table plane
FG_SIGMAS = 2.5
PLANE_STRIDE = 6  # the plane is fitted on every 6th pixel of every 6th row
RESIDUAL_STRIDE = 3
MIN_PIXELS = 6  # smaller components are speckle
NOISY_DEPTH = NOISY_FRAME  # m: above this scatter the depth is median-filtered before the geometry
NOISY_RGB = 6.0  # 0-255: above this scatter of the table's colour, a white's faint tint is not read
TRACK_SCALE = 0.03  # m of distance from its track that cost as much as one unit of mismatch
TRACK_CAP = 8.0
HEIGHT_SCALE = 0.02  # m: a never-seen entry prefers components whose top is at its resting height
FIRST_SIGHT_HEIGHT = 0.015  # m: ... and takes none whose top is further from it
FIRST_SIGHT_PIXELS = 0.35  # ... nor one of fewer pixels than this share of what its top face shows
# An object seen before, wherever it went, is likelier what this is than a look-alike never seen in this episode:
# the catalogue holds every known object, and something not in view at the start rarely comes into it.
FIRST_SIGHT_COST = TRACK_CAP + 1.0
HANDLE_REACH = 0.04  # m: how far from the drawer's pixels its handle may be
BODY_REACH = 0.03  # m: how far from an object's pixels its body (a drawer's cabinet) may be
PIECE_REACH = 0.02  # m: a piece of an object's colour this close to it is a piece of it
HANDLE_SHOWN = 0.3  # a handle shows at least this share of its top face's pixels (less: a dark corner, not it)
# The share of a white's blueness its shaded sides show: all of it (shading scales the channels alike, and an
# unsampled frame mixes no table into a side's pixels; measured 0.9-1.05 on trash_sorting's papers and cans).
TINT_GAIN = 1.0
TINT_SCALE = 0.002  # blueness (chromaticity) worth one unit of cost: a tint tells two whites apart
TINT_REACH = 2  # pixels around a component whose shaded colour counts for its tint
GROW_HEIGHT = 0.005  # m: a rim pixel joins a component when this close to its neighbours' height
INFEASIBLE = 1e6
LEFTOVER_GAP = 0.03  # m: a component this close to an assigned one of its colour may be a piece of it
CLIPPED = 250.0  # 0-255: a channel of the table's median this bright is clipped, and says nothing of the light
TABLE_CHROMA_TOL = 0.01  # chromaticity distance beyond which the table is not the colour the known-objects file says
LIGHT_REFIT = 0.08  # the table's look changed by this share in a channel: the light's level is fitted again
SPECK_SHARE = 0.25  # a speck at a component's foot has fewer pixels than this share of it


@dataclass
class Component:
    cls: int
    idx: np.ndarray  # flat pixel indices
    p: np.ndarray  # (N, 3) world points
    rgb: np.ndarray  # (3,) mean colour
    tint: np.ndarray | None = None  # chromaticity of its unsaturated pixels and shaded sides (look-alikes)
    _diameter: float | None = None

    def __post_init__(self) -> None:
        xy = self.p[:, :2]
        self.xy = xy.mean(0)
        self.lo, self.hi = xy.min(0), xy.max(0)
        z = self.p[:, 2]
        k = len(z) - min(3, len(z))
        self.top = float(np.partition(z, k)[k])  # the third highest: a stray point above does not count

    def diameter(self, other: Component | None = None) -> float:
        """Twice the largest x-y distance of a point from the centroid: about the footprint's longest extent."""
        if other is None and self._diameter is not None:
            return self._diameter
        xy = self.p[:, :2] if other is None else np.vstack([self.p[:, :2], other.p[:, :2]])
        d = 2.0 * float(np.sqrt(((xy - xy.mean(0)) ** 2).sum(1).max()))
        if other is None:
            self._diameter = d
        return d

    def gap(self, other: Component) -> float:
        """Distance between their x-y bounding boxes (0 when they overlap)."""
        d = np.maximum(np.maximum(self.lo - other.hi, other.lo - self.hi), 0.0)
        return float(np.hypot(d[0], d[1]))


def _albedo(table: np.ndarray, gain: np.ndarray) -> np.ndarray:
    """The albedo that shows as the table's pixels (0-255) under `gain` (colour.predicted's inverse)."""
    return np.maximum(table / gain - colour.SPECULAR, 0.0)


class RGBDPerception:
    """Stateful per episode: the tracks (where each entry was last seen: x, y and its top) carry names from frame to
    frame."""

    def __init__(self, calib: Calibration, table_rgb: tuple[float, float, float]) -> None:
        self.calib = calib
        self._rays = calib.rays().reshape(-1, 3) @ calib.R.T  # world direction per pixel, per unit depth
        self.table_rgb = np.asarray(table_rgb)
        self.tracks: dict[str, np.ndarray] = {}
        self.unknowns = Unknowns()
        self.depth_noise: float | None = None
        self.plane: plane.Plane | None = None
        self.light: tuple[float, np.ndarray] | None = None  # colour.fit_scale's factor, and the table's look it fits

    def reset(self) -> None:
        self.tracks.clear()
        self.unknowns.reset()
        self.plane = None
        self.light = None

    def _white_balance(
        self,
        table: np.ndarray,
        rgb: np.ndarray,
        colours: list[tuple[str, tuple[float, float, float]]],
        sigma: float,
        noisy: bool,
    ) -> tuple[np.ndarray, np.ndarray]:
        """Each channel's gain (255 / unit albedo), and the table's albedo under it. Where the table looks like its
        known colour, its colour against its median pixel (table, 0-255). Where it does not (another table, or a
        channel clipped under a bright lamp), the camera is taken as white-balanced under a white light (one gain
        for every channel), its level from the table's unclipped channels; and for another table, whose brightness
        says nothing of the lamp's and whose colour is what the camera shows, from the objects' lit faces
        (colour.fit_scale), fitted on a clean frame where they say enough, and kept until the table looks other than
        it did at the fit."""
        ratio = table / np.maximum(self.table_rgb, 1e-3)
        clipped = table >= CLIPPED
        known = self.table_rgb / max(float(self.table_rgb.sum()), 1e-3)
        other = float(np.linalg.norm(table / max(float(table.sum()), 1.0) - known)) > TABLE_CHROMA_TOL
        if not other and not clipped.any():
            return ratio, self.table_rgb
        gain = np.full(3, float(np.median(ratio[~clipped])) if not clipped.all() else float(ratio.max()))
        if clipped.any() and not clipped.all():
            # The unclipped channels alone: does the table look like its colour in them?
            k = known[~clipped] / known[~clipped].sum()
            t = table[~clipped] / max(float(table[~clipped].sum()), 1.0)
            other = float(np.linalg.norm(t - k)) > TABLE_CHROMA_TOL
        if not other:
            return gain, self.table_rgb
        fresh = self.light is not None and np.abs(table / np.maximum(self.light[1], 1.0) - 1.0).max() < LIGHT_REFIT
        if not fresh and not noisy:
            k = colour.fit_scale(rgb, colours, gain, tuple(_albedo(table, gain)), sigma)  # this table, at its level
            if k is not None:  # the objects said enough (else: the table's level, this frame)
                self.light, fresh = (k, table), True
        level = gain * (self.light[0] if fresh and self.light is not None else 1.0)
        return level, _albedo(table, level)

    def lift(self, depth: np.ndarray, idx: np.ndarray) -> np.ndarray:
        """(N, 3) world points of the pixels idx (flat indices) of a depth image (distance along the axis, m)."""
        return self._rays[idx] * depth.reshape(-1)[idx, None].astype(np.float64) + self.calib.t

    def perceive(self, rgb: np.ndarray, depth: np.ndarray, robot: np.ndarray, catalogue: list[Entry]) -> list[dict]:
        H, W = depth.shape
        robot = dilate(robot).reshape(-1)
        strided = self._grid(H, W, PLANE_STRIDE)
        sample = strided[~robot[strided]]
        fit = plane.fit_plane(self.lift(depth, sample), prior=self.plane)
        if fit is None:
            self.depth_noise, self.plane = None, None
            return []
        pl = self.plane = fit[0]
        # Height of every pixel above the plane: linear in its depth along its ray.
        n = float(np.sqrt(1.0 + pl.a**2 + pl.b**2))
        k = self._rays @ np.array([-pl.a, -pl.b, 1.0]) / n
        k0 = (float(self.calib.t @ np.array([-pl.a, -pl.b, 1.0])) - pl.c) / n
        h = depth.reshape(-1).astype(np.float64) * k + k0
        resid = self._grid(H, W, RESIDUAL_STRIDE)
        resid = resid[~robot[resid]]
        sigma = plane.residual_sigma(h[resid])
        self.depth_noise = sigma
        sig = sigma or 0.0
        noisy = sig > NOISY_DEPTH
        if noisy:  # the geometry from a median-filtered depth; the threshold from the raw scatter
            depth = ndimage.median_filter(depth, size=3)
            h = depth.reshape(-1).astype(np.float64) * k + k0
        fg = (h > max(FG_MIN, FG_SIGMAS * sig)) & ~robot
        table = resid[np.abs(h[resid]) < max(0.003, 2 * sig)]
        if len(table) < plane.MIN_TABLE_POINTS:
            return []
        flat = rgb.reshape(-1, 3)
        tab = flat[table].astype(np.float64)
        tab_med = np.array([plane.median(tab[:, i]) for i in range(3)])
        rgb_sigma = plane.MAD_TO_SIGMA * plane.median(np.abs(tab - tab_med).reshape(-1))  # per channel, 0-255
        rgb_noisy = rgb_sigma > NOISY_RGB
        entries = {e.name: e for e in catalogue}
        colours = [(e.name, e.rgba) for e in catalogue] + [(e.part.name, e.part.rgba) for e in catalogue if e.part]
        colours += [(e.body.name, e.body.rgba) for e in catalogue if e.body]
        fg_idx = np.flatnonzero(fg)
        gain, table_albedo = self._white_balance(
            tab_med, flat[fg_idx].astype(np.float64), colours, rgb_sigma, rgb_noisy
        )
        classes = colour.build_classes(colours, gain)
        labels = np.full(H * W, -1, dtype=np.int32)
        labels[fg_idx] = colour.classify(
            flat[fg_idx].astype(np.float64), classes, colour.predicted(tuple(table_albedo), gain), rgb_sigma
        )
        comps = self._components(labels.reshape(H, W), len(classes), depth, flat, fg, h)
        # The pixels of a grey or white class, any: a white's shaded side may look like another white of the
        # catalogue, and still shows its tint.
        neutral = np.isin(labels, [k for k, cl in enumerate(classes) if cl.neutral]).reshape(H, W)
        if not rgb_noisy:
            for c in comps:
                if len(classes[c.cls].members) > 1:
                    c.tint = _tint(c, labels.reshape(H, W), fg.reshape(H, W), flat.reshape(H, W, 3), neutral)
        found = self._match(comps, classes, entries, gain)
        seen = []
        claims: list[Claim] = []
        band = max(TOP_FACE_BAND, 2.0 * sig) if noisy else TOP_FACE_BAND
        for e in catalogue:
            if e.name not in found:
                continue
            parts = found[e.name]
            pts = seen_pts = np.vstack([c.p for c in parts])
            if e.fixed:  # nothing of a fixture is above its top: what is, is something on or in it
                below = pts[:, 2] < self._table_z(pts) + e.rest_top + TOP_FACE_BAND
                if below.sum() >= MIN_PIXELS:
                    pts = pts[below]
            own = [c.idx for c in parts]
            body = self._body(e, parts, comps, classes)
            whole = np.vstack([pts, *(c.p for c in body)])
            own += [c.idx for c in body]
            lo, hi = whole[:, :2].min(0), whole[:, :2].max(0)
            npx = sum(len(c.idx) for c in parts)
            ref = None
            if e.part is not None:
                handle = self._handle(e, parts, comps, classes, (H, W))
                if handle is not None:
                    ref, npx = handle.p, npx + len(handle.idx)
                    own.append(handle.idx)
            seen.append(describe(e.name, e.locate, e.half_z, npx, pts, ref, band=band, robust=3 if noisy else 1))
            floor = seen[-1].get("floor")
            top = max([float(seen_pts[:, 2].max()), *(float(c.p[:, 2].max()) for c in body)])
            claims.append(Claim(np.concatenate(own), lo, hi, top, floor))
            xy = seen[-1]["position"][:2]
            self.tracks[e.name] = np.array([xy[0], xy[1], max(c.top for c in parts)])
        claims += self._strays(comps, found, classes, catalogue)
        # What no known object explains is still reported, under a name of its own (services.perception.unknown).
        seen += self.unknowns.find(
            fg, robot, claims, lambda i: self.lift(depth, i), h, (H, W), band, 3 if noisy else 1, sig
        )
        return seen

    def _table_z(self, pts: np.ndarray) -> np.ndarray:
        assert self.plane is not None
        return self.plane.a * pts[:, 0] + self.plane.b * pts[:, 1] + self.plane.c

    _grids: dict[tuple[int, int, int], np.ndarray] = {}

    @classmethod
    def _grid(cls, H: int, W: int, stride: int) -> np.ndarray:
        key = (H, W, stride)
        if key not in cls._grids:
            v, u = np.meshgrid(np.arange(0, H, stride), np.arange(0, W, stride), indexing="ij")
            cls._grids[key] = (v * W + u).ravel()
        return cls._grids[key]

    def _components(self, labels: np.ndarray, n_classes: int, depth: np.ndarray, rgb: np.ndarray, fg, h):
        """Connected pixels of each class, each grown by its unclassified rim (services.perception.pipeline._grow)."""
        out: list[Component] = []
        W = labels.shape[1]
        free = fg.reshape(labels.shape) & (labels == -1)
        h = h.reshape(labels.shape)
        eight = np.ones((3, 3))
        classified = np.flatnonzero(labels.reshape(-1) >= 0)
        of_class = labels.reshape(-1)[classified]
        for k in range(n_classes):
            rr, cc = np.divmod(classified[of_class == k], W)
            if len(rr) == 0:
                continue
            r0, c0 = rr.min(), cc.min()  # label within the class's bounding box only
            lab, _ = ndimage.label(labels[r0 : rr.max() + 1, c0 : cc.max() + 1] == k, structure=eight)
            for i, sl in enumerate(ndimage.find_objects(lab)):
                if sl is None:
                    continue
                rr, cc = np.nonzero(lab[sl] == i + 1)
                if len(rr) < MIN_PIXELS:
                    continue
                idx = (rr + sl[0].start + r0) * W + (cc + sl[1].start + c0)
                core_rgb = rgb[idx].astype(np.float64).mean(0)
                idx = _grow(idx, labels, free, h)
                out.append(Component(k, idx, self.lift(depth, idx), core_rgb))
        return out

    def _cost(self, c: Component, e: Entry, k: colour.ColourClass, gain: np.ndarray, body_seen: bool = True) -> float:
        """What naming component `c` after entry `e` costs (INFEASIBLE: it cannot be `e`). `body_seen`: whether a
        component of `e`'s body colour (a button's housing, a drawer's cabinet) lies at `c`."""
        if c.diameter() > e.max_extent:
            return INFEASIBLE
        cost = 0.0
        if len(k.members) > 1:  # look-alikes: the nearer predicted colour and tint, the size, the track
            cost += float(np.linalg.norm(c.rgb - colour.predicted(e.rgba, gain))) / 20.0
            if c.tint is not None:  # shaded sides keep about TINT_GAIN of a white's blueness (or yellowness)
                tint = float(c.tint[2]) - 1.0 / 3.0
                cost += min(abs(tint - TINT_GAIN * _blueness(e.rgba)) / TINT_SCALE, 4.0)
        track = self.tracks.get(e.name)
        if track is not None:  # in 3-D: what rises from where a resting object was seen is likelier what was lifted
            far = np.hypot(np.linalg.norm(c.xy - track[:2]), c.top - track[2])
            cost += min(float(far) / TRACK_SCALE, TRACK_CAP)
        else:
            # Never seen: it must look like the object standing as it rests, its top at its resting height and about
            # its top face's pixels. The catalogue holds every known object, in view or not, so anything of a
            # catalogue colour (a container's shaded inside, a pile of beads) would otherwise take a name.
            # The bounds stay on a noisy frame, though noise leaves many pixels unclassified and a top less sure:
            # wider ones name noise's pieces of tracked objects after look-alikes never seen (bench.perception, noise
            # after clean: false names 55 -> 73 with the height bound 3 sigma wider, -> 156 with a pixel share of 0.12).
            if abs(c.top - e.rest_top) > FIRST_SIGHT_HEIGHT:
                return INFEASIBLE
            # A fixture with a body of its own colour is seen with it the first time: a red cube a little larger
            # than the red block, its top near the button cap's height, is no button without the button's housing.
            if e.fixed and e.body is not None and not body_seen:
                return INFEASIBLE
            # (A drawer shows far less than its box, open or shut: it is known by its handle.)
            if e.part is None and len(c.idx) < FIRST_SIGHT_PIXELS * self._top_pixels(e.half, c):
                return INFEASIBLE
            cost += FIRST_SIGHT_COST + min(abs(c.top - e.rest_top) / HEIGHT_SCALE, 4.0)
        # A speck of the right colour loses to the object itself: fewer pixels than its top face would show.
        cost += min(max(0.0, float(np.log(self._top_pixels(e.half, c) / len(c.idx)))), 3.0)
        return cost

    def _match(self, comps: list[Component], classes, entries: dict[str, Entry], gain: np.ndarray):
        found: dict[str, list[Component]] = {}
        for k, cl in enumerate(classes):
            names = [n for n in cl.members if n in entries]
            mine = [c for c in comps if c.cls == k]
            if not names or not mine:
                continue
            # A speck at the foot of a larger, taller piece of its colour (the rim of a white teapot at the table) is a
            # piece of that: it takes no name in the assignment, where the one name it could take (a tracked
            # object's) would push the larger piece to a look-alike, but only as a leftover below.
            rows_of = [r for r, c in enumerate(mine) if not any(_at_the_foot(c, o) for o in mine if o is not c)]
            cost = np.array(
                [
                    [
                        self._cost(mine[r], entries[n], cl, gain, self._body_seen(mine[r], entries[n], comps, classes))
                        for n in names
                    ]
                    for r in rows_of
                ]
            )
            rows, cols = linear_sum_assignment(cost)
            taken = set()
            for i, j in zip(rows, cols, strict=True):
                if cost[i, j] < INFEASIBLE:
                    found[names[j]] = [mine[rows_of[i]]]
                    taken.add(rows_of[i])
            # Leftovers: part of an assigned object (split by the arm across it), if together they still fit.
            for r in sorted(set(range(len(mine))) - taken, key=lambda r: -len(mine[r].idx)):
                c = mine[r]
                best, best_gap = None, LEFTOVER_GAP
                for n in names:
                    if n not in found:
                        continue
                    union = found[n][0] if len(found[n]) == 1 else _merged(found[n])
                    g = min(c.gap(part) for part in found[n])
                    if g < best_gap and c.diameter(union) <= entries[n].max_extent:
                        best, best_gap = n, g
                if best is not None:
                    found[best].append(c)
        return found

    def _body_seen(self, c: Component, e: Entry, comps: list[Component], classes) -> bool:
        """Whether a component of `e`'s body colour lies within BODY_REACH of `c` (True for an entry with none)."""
        if e.body is None:
            return True
        k = next((i for i, cl in enumerate(classes) if e.body.name in cl.members), None)
        return k is not None and any(o.cls == k and o.gap(c) < BODY_REACH for o in comps)

    def _handle(
        self, e: Entry, parts: list[Component], comps: list[Component], classes, shape: tuple[int, ...]
    ) -> Component | None:
        assert e.part is not None
        k = next((i for i, cl in enumerate(classes) if e.part.name in cl.members), None)
        hx, hy, hz = e.part.half
        reach = 2.0 * float(np.sqrt(hx * hx + hy * hy + hz * hz)) * 1.05 + 0.012
        near = []
        for comp in comps:
            if comp.cls != k or min(comp.gap(part) for part in parts) >= HANDLE_REACH:
                continue
            # A face in its own shade, seen edge-on, can be a strip of the handle's colour touching it: the handle is
            # then what is left without strips a pixel or two wide.
            c = _core(comp, shape) if comp.diameter() > reach else comp
            if (
                c is not None
                and c.diameter() <= reach
                and len(c.idx) >= HANDLE_SHOWN * self._top_pixels(e.part.half, c)
            ):
                near.append(c)
        best = max(near, key=lambda c: len(c.idx), default=None)
        return best if best is not None and len(best.idx) >= 4 else None

    def _strays(
        self, comps: list[Component], found: dict[str, list[Component]], classes, catalogue: list[Entry]
    ) -> list[Claim]:
        """Components no entry took that are a known object's all the same: a piece of its colour next to it (cut
        off by the arm across it), or its body (a drawer's cabinet) where it was last seen while the rest of it is
        hidden."""
        taken = {id(c) for parts in found.values() for c in parts}
        out = []
        # A known object not found in this frame that was seen before: what is where it was is likely it, hidden in
        # part (by the arm above it), and so are the pieces of its colour there.
        hidden = {e.name: (e, self.tracks[e.name]) for e in catalogue if e.name not in found and e.name in self.tracks}
        for e, track in hidden.values():
            r = float(max(e.half[0], e.half[1]))
            out.append(Claim(np.zeros(0, dtype=np.int64), track[:2] - r, track[:2] + r, float(track[2])))
        for c in comps:
            if id(c) in taken:
                continue
            piece = any(part.cls == c.cls and part.gap(c) < PIECE_REACH for ps in found.values() for part in ps)
            if piece or any(_where_it_was(c, e, track, classes[c.cls].members) for e, track in hidden.values()):
                out.append(Claim(c.idx, c.lo, c.hi, float(c.p[:, 2].max())))
        return out

    def _body(self, e: Entry, parts: list[Component], comps: list[Component], classes) -> list[Component]:
        """The components of an object's body colour (a drawer's cabinet) touching what was seen of it."""
        if e.body is None:
            return []
        k = next((i for i, cl in enumerate(classes) if e.body.name in cl.members), None)
        hx, hy, hz = e.body.half
        reach = 2.0 * float(np.sqrt(hx * hx + hy * hy + hz * hz)) * 1.05 + 0.012
        return [
            c for c in comps if c.cls == k and c.diameter() <= reach and min(c.gap(part) for part in parts) < BODY_REACH
        ]

    def _top_pixels(self, half: tuple[float, float, float], c: Component) -> float:
        """About how many pixels a top face of these half extents shows at the component's height."""
        f = self.calib.fx / max(float(self.calib.t[2]) - c.top, 0.1)
        return max(4.0 * half[0] * half[1] * 0.7 * f * f, MIN_PIXELS)


def _at_the_foot(c: Component, o: Component) -> bool:
    """Whether c is a speck at the foot of o: far fewer pixels, beside it, and its top well below o's."""
    return len(c.idx) < SPECK_SHARE * len(o.idx) and c.top < o.top - FIRST_SIGHT_HEIGHT and c.gap(o) < LEFTOVER_GAP


def _core(c: Component, shape: tuple[int, ...]) -> Component | None:
    """The largest piece of a component eroded by a pixel (3x3): strips up to two pixels wide are gone, and what
    touched a blob wider than that no longer does. None if fewer than 4 pixels are left."""
    mask, r0, _, c0, _ = _window(c.idx, shape, 0)
    eight = np.ones((3, 3), dtype=bool)
    lab, n = ndimage.label(ndimage.binary_erosion(mask, structure=eight), structure=eight)
    if n == 0:
        return None
    rr, cc = np.divmod(c.idx, shape[1])
    keep = lab[rr - r0, cc - c0] == 1 + int(np.argmax(np.bincount(lab.ravel())[1:]))
    if keep.sum() < 4:
        return None
    return Component(c.cls, c.idx[keep], c.p[keep], c.rgb)


def _merged(parts: list[Component]) -> Component:
    return Component(
        parts[0].cls, np.concatenate([c.idx for c in parts]), np.vstack([c.p for c in parts]), parts[0].rgb
    )


def _tint(c: Component, labels: np.ndarray, fg: np.ndarray, rgb: np.ndarray, neutral: np.ndarray) -> np.ndarray | None:
    """Mean chromaticity of a grey or white component's unsaturated pixels and of the unclassified foreground
    around it (its shaded sides): saturated lit faces all read 255, but the sides keep the colour's tint."""
    own, r0, r1, c0, c1 = _window(c.idx, labels.shape, TINT_REACH)
    near = ndimage.binary_dilation(own, iterations=TINT_REACH)
    near &= fg[r0:r1, c0:c1] & ((labels[r0:r1, c0:c1] == -1) | neutral[r0:r1, c0:c1] | own)
    px = rgb[r0:r1, c0:c1][near].astype(np.float64)
    px = px[(px.max(1) < 250) & (px.sum(1) > 60)]
    if len(px) < 8:
        return None
    chroma = px / px.sum(1, keepdims=True)
    # Pixels mixed with the (tan) table lean red over green; a grey's own tint keeps red and green equal.
    chroma = chroma[(chroma.max(1) - chroma.min(1) < 0.08) & (np.abs(chroma[:, 0] - chroma[:, 1]) < 0.004)]
    return chroma.mean(0) if len(chroma) >= 8 else None


def _blueness(rgba: tuple[float, float, float]) -> float:
    """Blue chromaticity above a grey's third: + bluish, - yellowish."""
    return float(rgba[2]) / max(float(sum(rgba)), 1e-6) - 1.0 / 3.0


def _grow(idx: np.ndarray, labels: np.ndarray, free: np.ndarray, h: np.ndarray) -> np.ndarray:
    """A component with the unclassified foreground pixels next to it at its own height (within GROW_HEIGHT of
    its neighbours there): the rim pixels whose colour is mixed with what lies beyond the object's edge."""
    W = labels.shape[1]
    own, r0, r1, c0, c1 = _window(idx, labels.shape, 1)
    hh = h[r0:r1, c0:c1]
    count = _box3(own.astype(np.float64))
    mean_h = _box3(np.where(own, hh, 0.0)) / np.maximum(count, 1.0)
    rim = (count > 0) & ~own & free[r0:r1, c0:c1] & (np.abs(hh - mean_h) < GROW_HEIGHT)
    if not rim.any():
        return idx
    gr, gc = np.nonzero(rim)
    return np.concatenate([idx, (gr + r0) * W + (gc + c0)])


def _window(idx: np.ndarray, shape: tuple[int, ...], pad: int) -> tuple[np.ndarray, int, int, int, int]:
    """The pixels idx (flat indices into an image of `shape`) as a mask of their bounding box grown by `pad`, within
    the image: (mask, r0, r1, c0, c1), the window being rows r0:r1 and columns c0:c1."""
    H, W = shape[:2]
    rr, cc = np.divmod(idx, W)
    r0, r1 = max(int(rr.min()) - pad, 0), min(int(rr.max()) + pad + 1, H)
    c0, c1 = max(int(cc.min()) - pad, 0), min(int(cc.max()) + pad + 1, W)
    own = np.zeros((r1 - r0, c1 - c0), dtype=bool)
    own[rr - r0, cc - c0] = True
    return own, r0, r1, c0, c1


def _box3(a: np.ndarray) -> np.ndarray:
    """The sum over each element's 3x3 neighbourhood (zero outside): ndimage.convolve with a box of ones, as nine
    shifted adds, a fraction of its cost on a component's small window."""
    H, W = a.shape
    p = np.zeros((H + 2, W + 2))
    p[1:-1, 1:-1] = a
    out = np.zeros((H, W))
    for i in range(3):
        for j in range(3):
            out += p[i : i + H, j : j + W]
    return out


def _where_it_was(c: Component, e: Entry, track: np.ndarray, members: list[str]) -> bool:
    """Whether c, of a class with these members, lies where the hidden entry e was last seen: within its extent for
    its own colour, within its body's for its body's colour (a drawer's cabinet)."""
    d = float(np.linalg.norm(c.xy - track[:2]))
    if e.name in members:
        return d < e.max_extent
    if e.body is not None and e.body.name in members:
        return d < 2.0 * float(np.hypot(e.body.half[0], e.body.half[1]))
    return False
