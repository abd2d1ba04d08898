"""The known-objects file describes every object the simulated workcell's ten tasks put on the table, as the
simulator builds it (colour, size, how it is located), so perception's catalogue can be that file alone."""

from __future__ import annotations

import pytest

from shared import known_objects
from sim.perception import catalogue_entry, table_rgb
from sim.scenes import scene_names

pytestmark = pytest.mark.sim


def test_each_scene_object_is_in_the_file_as_the_simulator_builds_it(bs) -> None:
    known = known_objects.load()
    for scene in scene_names():
        bs.reset(scene, 0)
        for spec in bs.world.objects.values():
            e, k = catalogue_entry(spec, bs.world.model), known.get(spec.name)
            assert k is not None, f"{scene}: {spec.name} is not in the known-objects file"
            assert k.rgb == pytest.approx(e.rgba, abs=1e-4) and k.half == pytest.approx(e.half, abs=1e-4), spec.name
            assert (k.locate, k.fixed) == (e.locate, e.fixed) and k.rest_top == pytest.approx(e.rest_top, abs=1e-4)


def test_the_table_in_the_file_is_the_simulated_workcell_s(bs) -> None:
    """Perception's white-balance reference is the file's table colour: the simulator's table top is that colour."""
    bs.reset(scene_names()[0], 0)
    assert known_objects.load().table.rgb == pytest.approx(table_rgb(bs.world.model), abs=1e-4)
