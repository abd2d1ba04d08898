"""FrankenBot's Foxglove messages checked against Foxglove's own published JSON schemas (tests/foxglove_schemas)."""

from __future__ import annotations

import functools
import json
from collections import Counter
from pathlib import Path
from typing import Any

from jsonschema import Draft202012Validator
from mcap.reader import make_reader

SCHEMAS = Path(__file__).parent / "foxglove_schemas"


def vendored() -> list[str]:
    """The names of the schemas vendored here (foxglove.Log, ...)."""
    return sorted(p.name.removesuffix(".json") for p in SCHEMAS.glob("foxglove.*.json"))


@functools.cache
def validator(name: str) -> Draft202012Validator:
    path = SCHEMAS / f"{name}.json"
    if not path.is_file():
        raise AssertionError(f"no Foxglove schema for {name} in {SCHEMAS.name}/ (vendor it from @foxglove/schemas)")
    schema = json.loads(path.read_text())
    Draft202012Validator.check_schema(schema)
    assert schema["title"] == name
    return Draft202012Validator(schema)


def problems(name: str, message: Any) -> list[str]:
    """Where `message` (decoded JSON) breaks Foxglove's schema `name`: one line per error, none if it conforms."""
    errors = sorted(validator(name).iter_errors(message), key=lambda e: list(e.absolute_path))
    return [f"{'.'.join(str(p) for p in e.absolute_path) or '(message)'}: {e.message[:200]}" for e in errors]


def check_recording(path: Path) -> Counter[tuple[str, str]]:
    """Every message of every channel whose MCAP schema is one of Foxglove's, checked against that schema; the
    number checked by (schema, topic). AssertionError lists the first messages that do not conform."""
    checked: Counter[tuple[str, str]] = Counter()
    bad: list[str] = []
    with path.open("rb") as f:
        for schema, channel, message in make_reader(f).iter_messages():
            if schema is None or not schema.name.startswith("foxglove."):
                continue
            assert channel.message_encoding == "json", channel
            assert json.loads(schema.data)["title"] == schema.name  # Foxglove matches on the name
            found = problems(schema.name, json.loads(message.data))
            if found and len(bad) < 10:
                bad.append(f"{channel.topic} ({schema.name}) at {message.log_time}: {'; '.join(found[:3])}")
            checked[(schema.name, channel.topic)] += 1
    assert not bad, "\n".join(bad)
    return checked
