"""The supervisord configuration `make up` runs on this host: `python -m deploy.hosts config` prints its path.

FB_HOST_ROLE says what the host is (docs/fleet.md):
  all    (the default) everything on one machine;
  brain  the brain host: the router (the hub), the gateway, planner, memory, anomaly expert and recorder;
  robot  a robot host: its router, which joins the brain host's (FB_ZENOH_UPLINK), and each robot's robot-sim,
         perception and executor.
With one robot (FB_ROBOTS unset or 1) and everything on one machine that is deploy/supervisord.conf itself, the one
list of the processes; otherwise a copy in the data dir with the role's processes, and a robot-sim, a perception
and an executor more for each robot beyond the first (services.cluster.with_robots), each with its own FB_ROBOT_ID:
the configured robot's id (FB_ROBOT_ID, default ur5e-1) and the ids that follow it (ur5e-2, ur5e-3, ...). Every
robot has its own simulated cell: its own scene, camera and clock. The brain's services serve them all; the gateway
allocates the tasks (services/gateway/fleet.py).
"""

from __future__ import annotations

import argparse
import os
import re
from pathlib import Path

from services.cluster import CONFIG, OPTIONAL, ROBOT_PROGRAMS, config_subset, with_robots

MAX_ROBOTS = 16
ROLES = {
    "all": (),
    "brain": ("router", "gateway", "planner", "memory", "anomaly-expert", "recorder", *OPTIONAL),
    "robot": ("router", *ROBOT_PROGRAMS),
}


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


def config(robots: int, data_dir: Path, first: str, role: str = "all") -> Path:
    """The config of a host of `role` with `robots` robots: deploy/supervisord.conf for everything and one robot,
    else a copy with the role's processes and the other robots written in the data dir."""
    if role not in ROLES:
        raise SystemExit(f"FB_HOST_ROLE={role!r}: give one of {', '.join(ROLES)}")
    if robots == 1 and role == "all":
        return CONFIG
    data_dir.mkdir(parents=True, exist_ok=True)
    path = data_dir / ("supervisord-fleet.conf" if role == "all" else f"supervisord-{role}.conf")
    text = CONFIG.read_text()
    if role != "all":
        text = config_subset(text, ROLES[role])
    if role == "robot":  # named after their robot, as the others are: several robot hosts are no restarts
        text = name_robot_processes(text, first)
    extra = tuple(robot_ids(first, robots)[1:]) if role != "brain" else ()
    head = f"; written by `python -m deploy.hosts config` for a {role} host: {CONFIG.name}'s {role} processes"
    path.write_text(head + (f" and robots {extra}" if extra else "") + "\n" + with_robots(text, extra))
    return path


def name_robot_processes(text: str, robot: str) -> str:
    """The config with the first robot's processes named after it (FB_ROBOT_ID and FB_INSTANCE)."""
    out = []
    for line in text.splitlines(keepends=True):
        out.append(line)
        if line.strip() in {f"[program:{name}]" for name in ROBOT_PROGRAMS}:
            out.append(f'environment=FB_ROBOT_ID="{robot}",FB_INSTANCE="{robot}"\n')
    return "".join(out)


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("what", choices=["config"])
    ap.parse_args(argv)
    robots = count(os.environ.get("FB_ROBOTS"))
    data_dir = Path(os.environ.get("FB_DATA_DIR", "data"))
    role = os.environ.get("FB_HOST_ROLE", "all").strip() or "all"
    path = config(robots, data_dir, os.environ.get("FB_ROBOT_ID", "ur5e-1"), role)
    print(path.relative_to(Path.cwd()) if path.is_relative_to(Path.cwd()) else path)


if __name__ == "__main__":
    main()
