"""Colour classes per pixel against the catalogue's colours, robust to the lighting.

White balance: the table's known colour against its median pixel colour gives each channel's gain, so a
catalogue rgba predicts what a lit upward face of that colour looks like (clipped at 255: bright whites all
saturate). A pixel is compared by chromaticity (r, g, b over their sum: the same on a lit top face and on a
shaded side) and, for greys and whites, whose chromaticity says nothing, by brightness against the lit
prediction (so a shaded side of a white box is not taken for a black port). Catalogue colours that predict
the same appearance share one class; the components of a shared class are told apart by size and position.

The table's colour alone cannot tell a dim lamp from a darker table (both make it darker): where the objects'
lit faces say the light is brighter or dimmer than the table's colour implies, `fit_scale` finds by how much.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

SPECULAR = 0.03  # lit faces look this much (of full scale) brighter than albedo x gain
CHROMA_TOL = 0.075  # largest chromaticity distance of a coloured class's pixel
NEUTRAL_TOL = 0.035  # largest chromaticity distance of a grey or white pixel
NEUTRAL_SPREAD = 0.05  # chromaticity spread (max - min) below which a colour is a grey or white
COLOURED_BRIGHTNESS = (0.15, 1.4)  # brightness of a coloured class's pixel, over its lit prediction
NEUTRAL_BRIGHTNESS = (0.78, 1.25)  # the same for greys and whites: lit faces only
NOISE_SIGMAS = 1.5
LIT_BAND = (0.8, 1.25)  # a lit face's brightness over its class's prediction
LIT_QUANTILE = 0.75  # the share of a class's pixels darker than its lit faces (shaded sides, edges)
FIT_MIN_PIXELS = 60  # pixels of coloured classes below which the table's colour has the last word
FIT_CLASS_PIXELS = 20  # a class with fewer pixels says nothing of the light
FIT_MARGIN = 1.2  # the table's colour stands unless the objects say the light is this much brighter or dimmer
MERGE_CHROMA = 0.04  # catalogue colours this close in chromaticity and brightness share a class
MERGE_BRIGHTNESS = 0.12


@dataclass
class ColourClass:
    """Pixels of one appearance; `members` are the catalogue names that look like this."""

    expected: np.ndarray  # (3,) predicted lit rgb, 0-255
    neutral: bool
    members: list[str] = field(default_factory=list)

    @property
    def chroma(self) -> np.ndarray:
        return self.expected / max(float(self.expected.sum()), 1.0)

    @property
    def brightness(self) -> float:
        return float(self.expected.sum())


def predicted(rgb: tuple[float, float, float], gain: np.ndarray) -> np.ndarray:
    """The rgb (0-255) a lit upward face of albedo `rgb` shows under per-channel `gain` (255 / unit albedo)."""
    return np.minimum(255.0, gain * (np.asarray(rgb) + SPECULAR))


def is_neutral(expected: np.ndarray) -> bool:
    c = expected / max(float(expected.sum()), 1.0)
    return float(c.max() - c.min()) < NEUTRAL_SPREAD


def build_classes(colours: list[tuple[str, tuple[float, float, float]]], gain: np.ndarray) -> list[ColourClass]:
    """Group (name, albedo) pairs into classes of indistinguishable appearance, in the order given: each joins the
    first class whose first member it looks like. (Every frame builds them under its own white balance: the
    predictions and their distances are computed at once, the grouping reads them.)"""
    if not colours:
        return []
    e = np.minimum(255.0, gain * (np.asarray([rgb for _, rgb in colours], dtype=np.float64) + SPECULAR))
    bright = e.sum(1)
    chroma = e / np.maximum(bright, 1.0)[:, None]
    near = (np.linalg.norm(chroma[:, None, :] - chroma[None, :, :], axis=2) < MERGE_CHROMA).tolist()
    alike = (np.abs(bright[None, :] / bright[:, None] - 1.0) < MERGE_BRIGHTNESS).tolist()  # [first][other]
    classes: list[ColourClass] = []
    firsts: list[int] = []
    for i, (name, _) in enumerate(colours):
        for k, f in zip(classes, firsts, strict=True):
            if near[f][i] and alike[f][i]:
                k.members.append(name)
                break
        else:
            classes.append(ColourClass(e[i], is_neutral(e[i]), [name]))
            firsts.append(i)
    return classes


def classify(rgb: np.ndarray, classes: list[ColourClass], background: np.ndarray, sigma: float = 0.0) -> np.ndarray:
    """(N,) class index of each pixel of rgb (N, 3) (float, 0-255), or -1: no class, or closer to `background`
    (the table's own colour) than to any class. sigma: the frame's colour noise (0-255 per channel), which
    widens each class's tolerances by NOISE_SIGMAS of the scatter it makes at that class's brightness."""
    s = rgb.sum(1)
    chroma = rgb / np.maximum(s, 1.0)[:, None]
    n = len(rgb)
    best = np.full(n, -1, dtype=np.int32)
    best_d = np.full(n, np.inf)
    for i, k in enumerate(classes):
        d = np.linalg.norm(chroma - k.chroma, axis=1)
        b = s / k.brightness
        widen = NOISE_SIGMAS * sigma * np.sqrt(3.0) / k.brightness  # chromaticity and brightness scatter
        if k.neutral:
            lo, hi = NEUTRAL_BRIGHTNESS
            ok = (d < NEUTRAL_TOL + widen) & (b > lo - widen) & (b < hi + widen)
            d = d + 0.1 * np.abs(np.log(np.maximum(b, 1e-3)))  # between two greys, the nearer brightness
        else:
            lo, hi = COLOURED_BRIGHTNESS
            ok = (d < CHROMA_TOL + widen) & (b > lo) & (b < hi + widen)
        take = ok & (d < best_d)
        best[take], best_d[take] = i, d[take]
    bg = background / max(float(background.sum()), 1.0)
    best[np.linalg.norm(chroma - bg, axis=1) < best_d] = -1
    return best


def fit_scale(
    rgb: np.ndarray,
    colours: list[tuple[str, tuple[float, float, float]]],
    gain: np.ndarray,
    background: tuple[float, float, float],
    sigma: float = 0.0,
) -> float | None:
    """The factor on the table's white balance `gain` that the objects' lit faces say the light needs: the table's
    colour cannot tell a dim lamp from a darker table, the objects' can. Each foreground pixel of rgb (N, 3) that
    looks like a coloured class by chromaticity alone (which no brightness changes) says how much brighter it is
    than that class's prediction; an overhead camera sees mostly lit top faces, so each class's upper quantile is
    its lit faces' word, and the classes' median (by pixels) the light's. 1.0 when the table's level is right
    within FIT_MARGIN, or when the fitted light does not make more of the pixels look like lit faces than the
    table's own word does; None when too few pixels say anything (FIT_MIN_PIXELS, FIT_CLASS_PIXELS)."""
    classes = [k for k in build_classes(colours, gain) if not k.neutral]  # a grey's chromaticity says nothing
    if not classes or len(rgb) < FIT_MIN_PIXELS:
        return None
    bright = rgb.sum(1)
    chroma = rgb / np.maximum(bright, 1.0)[:, None]
    d = np.linalg.norm(chroma[:, None, :] - np.array([k.chroma for k in classes])[None], axis=2)
    near, d_near = d.argmin(1), d.min(1)
    bg = predicted(background, gain)
    ok = (d_near < CHROMA_TOL) & (np.linalg.norm(chroma - bg / max(float(bg.sum()), 1.0), axis=1) > d_near)
    if np.count_nonzero(ok) < FIT_MIN_PIXELS:
        return None
    ratio = bright[ok] / np.array([k.brightness for k in classes])[near[ok]]
    words, weights = [], []
    for i in np.unique(near[ok]):
        mine = ratio[near[ok] == i]
        if len(mine) >= FIT_CLASS_PIXELS:
            words.append(float(np.quantile(mine, LIT_QUANTILE)))
            weights.append(len(mine))
    if not words:
        return None
    order = np.argsort(words)
    cum = np.cumsum(np.asarray(weights)[order])
    k = words[order[int(np.searchsorted(cum, cum[-1] / 2))]]
    if abs(np.log(k)) < np.log(FIT_MARGIN) or lit_faces(rgb, colours, gain * k, background, sigma) <= lit_faces(
        rgb, colours, gain, background, sigma
    ):
        return 1.0
    return float(k)


def lit_faces(
    rgb: np.ndarray,
    colours: list[tuple[str, tuple[float, float, float]]],
    gain: np.ndarray,
    background: tuple[float, float, float],
    sigma: float = 0.0,
) -> int:
    """How many pixels of rgb (N, 3) look like a lit face of some class under `gain`."""
    classes = build_classes(colours, gain)
    labels = classify(rgb, classes, predicted(background, gain), sigma)
    expected = np.array([c.brightness for c in classes] + [np.inf])[labels]  # -1: no class, no brightness
    ratio = rgb.sum(1) / expected
    return int(np.count_nonzero((labels >= 0) & (ratio > LIT_BAND[0]) & (ratio < LIT_BAND[1])))
