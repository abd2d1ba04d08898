"""Secrets kept in a file of the data folder: written once, atomically, mode 0600, and read by whoever needs them.

The seal's key (shared.bus.seal) and the bus's credentials (shared.bus.access) are kept so: the first process
that needs one writes it, the others on the same machine read it, and a new data folder has new ones.
"""

from __future__ import annotations

import contextlib
import os
from pathlib import Path


def write_once(path: Path, text: str) -> bool:
    """Write `text` to `path`, mode 0600, unless the file is there already; True if this call wrote it.

    Atomic: the text goes to a temporary file beside it, linked to `path` only if nothing is there, so of two
    processes writing at once, one's file is the file and the other reads it; nobody reads a half-written one.
    """
    if path.exists():
        return False
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.parent / f".{path.name}.{os.getpid()}"
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    with os.fdopen(fd, "w") as f:
        f.write(text)
    try:
        os.link(tmp, path)  # fails if another process wrote it first: then its file is the file
    except FileExistsError:
        return False
    finally:
        with contextlib.suppress(FileNotFoundError):
            tmp.unlink()
    return True


def readable_by_others(path: Path) -> bool:
    """Whether the file's group or anyone else may read it (a secret's file should be its owner's alone)."""
    return bool(path.stat().st_mode & 0o044)
