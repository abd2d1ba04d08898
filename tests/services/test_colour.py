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


def test_the_tables_word_stands_where_the_objects_agree_and_none_is_given_where_they_say_too_little() -> None:
    assert colour.fit_scale(_faces(1.0), COLOURS, GAIN, TABLE) == 1.0
    assert colour.fit_scale(_faces(1.1), COLOURS, GAIN, TABLE) == 1.0  # within FIT_MARGIN
    assert colour.fit_scale(_faces(2.0, n=10), COLOURS, GAIN, TABLE) is None  # too few pixels: no word
    greys = np.full((500, 3), 120.0)  # a grey's chromaticity says nothing of the light
    assert colour.fit_scale(greys, COLOURS, GAIN, TABLE) is None


def test_another_tables_light_is_fitted_once_the_objects_say_enough_and_kept() -> None:
    """A darker table than the known-objects file's: the table alone takes the lamp for dimmer. A frame whose
    objects say nothing leaves the level unfitted (not fitted at 1); the first that says enough fits it, and it is
    kept while the table looks the same."""
    from services.perception.calibration import Calibration
    from services.perception.pipeline import RGBDPerception

    known = (0.72, 0.62, 0.5)
    p = RGBDPerception(Calibration.pinhole(8, 6, 60.0, np.eye(3), np.zeros(3)), known)
    dark = np.array([0.35, 0.3, 0.28]) * GAIN  # the table's pixels: a darker table under GAIN's light
    gain, _ = p._white_balance(dark, np.zeros((0, 3)), COLOURS, 0.0, False)
    assert p.light is None and gain[0] == pytest.approx(float(np.median(dark / np.asarray(known))))  # about half
    gain, _ = p._white_balance(dark, _faces(1.0), COLOURS, 0.0, False)  # the objects under GAIN's light
    assert p.light is not None and gain == pytest.approx(GAIN, rel=0.06)
    again, _ = p._white_balance(dark * 1.01, np.zeros((0, 3)), COLOURS, 0.0, False)  # the same table: kept
    assert again == pytest.approx(gain * 1.01)  # the fitted factor on the table's level of now
