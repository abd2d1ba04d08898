"""The white balance's light level from the objects' lit faces (services.perception.colour.fit_scale), on pixels
made from the catalogue's own colours: no camera, no simulator."""

from __future__ import annotations

import numpy as np
import pytest

from services.perception import colour

COLOURS = [("red_block", (0.8, 0.1, 0.1)), ("green_block", (0.1, 0.7, 0.15)), ("white_box", (0.9, 0.9, 0.9))]
GAIN = np.full(3, 120.0)  # dim enough that twice as much light clips no channel
TABLE = (0.72, 0.62, 0.5)


def _faces(light: float, n: int = 200) -> np.ndarray:
    """n lit-face pixels of each coloured object, and as many of its shaded sides (half as bright), under `light`
    times the light GAIN says."""
    rng = np.random.default_rng(0)
    px = []
    for _, rgb in COLOURS[:2]:
        lit = colour.predicted(rgb, GAIN * light)
        px += [lit * rng.uniform(0.97, 1.03, (n, 1)), 0.5 * lit * rng.uniform(0.9, 1.1, (n // 2, 1))]
    return np.minimum(255.0, np.concatenate(px))


@pytest.mark.parametrize("light", [0.5, 2.0])
def test_the_objects_say_how_far_off_the_tables_light_is(light: float) -> None:
    assert colour.fit_scale(_faces(light), COLOURS, GAIN, TABLE) == pytest.approx(light, rel=0.06)


def test_the_tables_word_stands_where_the_objects_agree_or_say_too_little() -> None:
    assert colour.fit_scale(_faces(1.0), COLOURS, GAIN, TABLE) == 1.0
    assert colour.fit_scale(_faces(1.1), COLOURS, GAIN, TABLE) == 1.0  # within FIT_MARGIN
    assert colour.fit_scale(_faces(2.0, n=10), COLOURS, GAIN, TABLE) == 1.0  # too few pixels
    greys = np.full((500, 3), 120.0)  # a grey's chromaticity says nothing of the light
    assert colour.fit_scale(greys, COLOURS, GAIN, TABLE) == 1.0
