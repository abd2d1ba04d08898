"""The supervisord configuration `make up` runs: `python -m deploy.hosts config` prints its path.

With one robot (FB_ROBOTS unset or 1) that is deploy/supervisord.conf itself, the one list of the processes. With
FB_ROBOTS=N it is a copy in the data dir with a robot-sim, a perception and an executor more for each robot beyond the
first (services.cluster.with_robots), each with its own FB_ROBOT_ID: the configured robot's id (FB_ROBOT_ID, default
ur5e-1) and the ids that follow it (ur5e-2, ur5e-3, ...). Every robot has its own simulated cell: its own scene,
camera and clock. The other services serve them all; the gateway allocates the tasks (services/gateway/fleet.py).
"""

from __future__ import annotations

import argparse
import os
import re
from pathlib import Path

from services.cluster import CONFIG, with_robots

MAX_ROBOTS = 16


def robot_ids(first: str, n: int) -> list[str]:
    """`n` robot ids beginning with `first`: its trailing number counted on (ur5e-1, ur5e-2, ...), else -2, -3 added."""
    m = re.fullmatch(r"(.*?)(\d+)", first)
    if m:
        prefix, start = m.group(1), int(m.group(2))
        return [first] + [f"{prefix}{start + i}" for i in range(1, n)]
    return [first] + [f"{first}-{i}" for i in range(2, n + 1)]


def count(text: str | None) -> int:
    """FB_ROBOTS as a number of robots; SystemExit with a readable message when it is not one."""
    if text is None or not text.strip():
        return 1
    try:
        n = int(text)
    except ValueError:
        raise SystemExit(f"FB_ROBOTS={text!r}: give a number of robots, 1 to {MAX_ROBOTS}") from None
    if not 1 <= n <= MAX_ROBOTS:
        raise SystemExit(f"FB_ROBOTS={n}: give a number of robots, 1 to {MAX_ROBOTS}")
    return n


def config(robots: int, data_dir: Path, first: str) -> Path:
    """The config for `robots` robots: deploy/supervisord.conf for one, else a copy with the others written there."""
    if robots == 1:
        return CONFIG
    data_dir.mkdir(parents=True, exist_ok=True)
    path = data_dir / "supervisord-fleet.conf"
    extra = tuple(robot_ids(first, robots)[1:])
    head = f"; written by `python -m deploy.hosts config` for FB_ROBOTS={robots}: {CONFIG.name} and robots {extra}\n"
    path.write_text(head + with_robots(CONFIG.read_text(), extra))
    return path


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("what", choices=["config"])
    ap.parse_args(argv)
    robots = count(os.environ.get("FB_ROBOTS"))
    data_dir = Path(os.environ.get("FB_DATA_DIR", "data"))
    path = config(robots, data_dir, os.environ.get("FB_ROBOT_ID", "ur5e-1"))
    print(path.relative_to(Path.cwd()) if path.is_relative_to(Path.cwd()) else path)


if __name__ == "__main__":
    main()
