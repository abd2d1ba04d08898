"""The known-objects file: what perception can name, the same for every task, with readable errors."""

from __future__ import annotations

import json

import pytest

from shared import known_objects
from shared.errors import ConfigError


def test_the_shipped_file_names_each_object_once() -> None:
    known = known_objects.load()
    assert len(known.names()) == len(set(known.names())) >= 22
    assert known.get("red_block") is not None and known.get("obstacle_1") is None  # an injected prop is not known
    assert known.named_in("put the red_block on the blue_block, not the red block") == ["red_block", "blue_block"]


@pytest.mark.parametrize(
    ("text", "expect"),
    [
        ("{", "not JSON"),
        ('{"table": {"rgb": [0.7, 0.6, 0.5]}, "objects": [{"name": "x"}]}', "the first at objects.0.kind"),
        ('{"objects": []}', "the first at table"),
        (
            json.dumps(
                {"table": {"rgb": [0.7, 0.6, 0.5]}, "objects": [known_objects.load().objects[0].model_dump()] * 2}
            ),
            "named twice: red_block",
        ),
    ],
)
def test_a_bad_file_gets_a_readable_error(text: str, expect: str) -> None:
    with pytest.raises(ConfigError, match=expect):
        known_objects.parse(text, "f.json")


def test_a_missing_file_says_so(tmp_path) -> None:
    with pytest.raises(ConfigError, match=r"known objects file .*missing\.json"):
        known_objects.load(tmp_path / "missing.json")
