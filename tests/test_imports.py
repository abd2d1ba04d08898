"""Every module of shared/, services/, sim/ and bench/ imports alone: none of the project's modules imported before.

An import circle, or a module that works only after another one was imported, fails here by name. One
interpreter imports the third-party libraries once (MuJoCo, NumPy, FastAPI, Zenoh ... take seconds), then forks a
child per module; each child starts with none of the project's modules loaded and imports one.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

# Many modules import MuJoCo: the check runs with the simulator's tests, not with the fast unit tests.
pytestmark = pytest.mark.sim

REPO = Path(__file__).resolve().parent.parent
PACKAGES = ("shared", "services", "sim", "bench")
# scipy's submodules too: perception's, a third of what each simulator module's child imported.
THIRD_PARTY = (
    "numpy", "mujoco", "mink", "pydantic", "pydantic_settings", "fastapi", "starlette", "uvicorn", "httpx",
    "zenoh", "mcap", "prometheus_client", "scipy", "scipy.optimize", "scipy.ndimage", "scipy.spatial", "PIL.Image",
)  # fmt: skip

# Run in a fresh interpreter: preload the libraries, then one forked child per module, a few at a time.
FORKER = """
import importlib, json, os, sys, traceback
for lib in json.loads(sys.argv[1]):
    try:
        importlib.import_module(lib)
    except ImportError:
        pass
assert not any(m.split(".")[0] in {"shared", "services", "sim", "bench"} for m in sys.modules), "preloaded ours"
names, width, running, failed = json.loads(sys.argv[2]), 2 * (os.cpu_count() or 2), {}, {}
def reap():
    pid, status = os.wait()
    name, r = running.pop(pid)
    err = os.read(r, 1 << 16).decode(errors="replace").strip()
    os.close(r)
    if status != 0:
        failed[name] = err.splitlines()[-1] if err else f"exit status {status}"
for name in names:
    while len(running) >= width:
        reap()
    r, w = os.pipe()
    pid = os.fork()
    if pid == 0:
        os.close(r)
        try:
            importlib.import_module(name)
        except BaseException:
            os.write(w, traceback.format_exc().encode()[-4000:])
            os._exit(1)
        os._exit(0)
    os.close(w)
    running[pid] = (name, r)
while running:
    reap()
print(json.dumps(failed))
"""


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


def test_the_list_covers_every_package() -> None:
    names = module_names()
    for pkg in PACKAGES:
        assert pkg in names
    assert "shared.program.parser.toplevel" in names and "services.executor.core" in names


@pytest.mark.timeout(600)  # a loaded machine: 190 children, each importing its module (45 s when quiet)
def test_every_module_imports_alone() -> None:
    env = {**os.environ, "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}
    args = [json.dumps(THIRD_PARTY), json.dumps(module_names())]
    proc = subprocess.run(
        [sys.executable, "-c", FORKER, *args], cwd=REPO, env=env, capture_output=True, text=True, timeout=570
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    failed = json.loads(proc.stdout.strip().splitlines()[-1])
    assert not failed, "modules that do not import alone:\n" + "\n".join(f"{m}: {e}" for m, e in failed.items())


def test_a_module_that_needs_another_imported_first_is_caught(tmp_path: Path) -> None:
    """The check can fail: a package whose module uses a sibling it never imports is named."""
    pkg = tmp_path / "shared_probe"
    pkg.mkdir()
    (pkg / "__init__.py").write_text("")
    (pkg / "a.py").write_text("import shared_probe\nVALUE = shared_probe.b.VALUE\n")  # b only as a side effect
    (pkg / "b.py").write_text("VALUE = 1\n")
    env = {**os.environ, "PYTHONPATH": str(tmp_path)}
    proc = subprocess.run(
        [sys.executable, "-c", FORKER, "[]", json.dumps(["shared_probe.b", "shared_probe.a"])],
        cwd=tmp_path, env=env, capture_output=True, text=True, timeout=60,
    )  # fmt: skip
    failed = json.loads(proc.stdout.strip().splitlines()[-1])
    assert list(failed) == ["shared_probe.a"] and "AttributeError" in failed["shared_probe.a"]
