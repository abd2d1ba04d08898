"""What the skills know from perception: a Belief per located object, the Grasp of the held one."""

from __future__ import annotations

import json
import math

import pytest

from services.executor.skills.beliefs import Belief

CUP = {
    "name": "cup",
    "position": [0.1, 0.5, 0.06],
    "yaw": 0.2,
    "pixels": 300,
    "top": 0.06,
    "extent": [0.07, 0.07],
    "bbox": [0.06, 0.46, 0.14, 0.54],
    "floor": 0.008,
}
PEN = {"name": "pen", "position": [0.3, 0.4, 0.01], "yaw": 0.5, "pixels": 80, "top": 0.02, "extent": [0.14, 0.02]}
PEN["bbox"] = [0.24, 0.38, 0.36, 0.42]


def test_from_one_perceive_and_as_the_state_reports_it() -> None:
    b = Belief.perceived({"cup": CUP, "pen": PEN}, "cup", 1.5)
    assert b.to_dict() == {
        "position": CUP["position"],
        "yaw": 0.2,
        "top": 0.06,
        "extent": CUP["extent"],
        "bbox": CUP["bbox"],
        "floor": 0.008,
        "time": 1.5,
        "around": {"pen": {"bbox": PEN["bbox"]}},
    }
    json.dumps(b.to_dict())
    pen = Belief.perceived({"cup": CUP, "pen": PEN}, "pen", 2.0)
    assert "floor" not in pen.to_dict() and pen.floor is None  # no container: no floor


def test_long_axis_and_floor() -> None:
    pen = Belief.perceived({"pen": PEN}, "pen", 0.0)
    assert pen.long_axis() == pytest.approx(0.5)
    assert Belief([0, 0, 0], 0.5, 0.0, [0.02, 0.14], [0, 0, 0, 0]).long_axis() == pytest.approx(0.5 + math.pi / 2)
    cup = Belief.perceived({"cup": CUP}, "cup", 0.0)
    assert cup.long_axis() is None and cup.long_axis(1.03) is None
    assert cup.floor_z() == 0.008
    assert pen.floor_z() == pytest.approx(0.02 - 0.05)  # not seen: 5 cm below the top
