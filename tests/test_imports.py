"""Every module of shared/, services/, sim/ and bench/ imports alone, each in a fresh interpreter.

An import circle, or a module that works only after another one was imported, fails here by name. The
interpreters run in parallel, a few per core, so the whole check takes seconds.
"""

from __future__ import annotations

import os
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import pytest

# Many modules import MuJoCo: the check runs with the simulator's tests, not with the fast unit tests.
pytestmark = pytest.mark.sim

REPO = Path(__file__).resolve().parent.parent
PACKAGES = ("shared", "services", "sim", "bench")


def module_names() -> list[str]:
    names = []
    for pkg in PACKAGES:
        for path in sorted((REPO / pkg).rglob("*.py")):
            parts = list(path.relative_to(REPO).with_suffix("").parts)
            if parts[-1] == "__main__":
                continue  # entry points run a service when imported; their package is imported instead
            if parts[-1] == "__init__":
                parts.pop()
            names.append(".".join(parts))
    return names


def _import_alone(module: str) -> tuple[str, int, str]:
    env = {**os.environ, "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}
    proc = subprocess.run(
        [sys.executable, "-c", f"import {module}"], cwd=REPO, env=env, capture_output=True, text=True, timeout=120
    )
    return module, proc.returncode, proc.stderr.strip().splitlines()[-1] if proc.stderr.strip() else ""


def test_the_list_covers_every_package() -> None:
    names = module_names()
    for pkg in PACKAGES:
        assert pkg in names
    assert "shared.program.parser.toplevel" in names and "services.executor.core" in names


def test_every_module_imports_alone_in_a_fresh_interpreter() -> None:
    with ThreadPoolExecutor(max_workers=2 * (os.cpu_count() or 2)) as pool:
        results = list(pool.map(_import_alone, module_names()))
    failed = [f"{m}: {err}" for m, rc, err in results if rc != 0]
    assert not failed, "modules that do not import alone:\n" + "\n".join(failed)
