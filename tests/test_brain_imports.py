"""No brain service, and nothing the brain shares, imports the simulator: what the planner, the executor (its
skills and their perception requests), the anomaly expert, the memory and shared/ know of the robot comes over the
bus, as from a real arm. Read from the source (every import statement, at any depth), so a late import counts."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parent.parent
BRAIN = (
    "services/planner",
    "services/executor",
    "services/perception",
    "services/anomaly_expert",
    "services/memory",
    "shared",
)


def sim_imports(path: Path) -> list[str]:
    """The imports of sim or sim.* in one file: 'line: module'."""
    found = []
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            names = [node.module]
        else:
            continue
        found += [f"{node.lineno}: {n}" for n in names if n == "sim" or n.startswith("sim.")]
    return found


@pytest.mark.parametrize("package", BRAIN)
def test_the_brain_imports_nothing_of_the_simulator(package: str) -> None:
    files = sorted((REPO / package).rglob("*.py"))
    assert files, package
    offending = {str(f.relative_to(REPO)): sim_imports(f) for f in files if sim_imports(f)}
    assert offending == {}


def test_the_check_sees_an_import_of_the_simulator(tmp_path: Path) -> None:
    f = tmp_path / "m.py"
    f.write_text("import os\n\ndef late():\n    from sim.world import World\n    import sim\n")
    assert sim_imports(f) == ["4: sim.world", "5: sim"]
