"""Writing user-visible files safely: never overwrite without ``force``, never half a file.

Each output is written to a temporary file in the same directory and renamed
over the target (``os.replace`` is atomic on POSIX), so a crash leaves either
the old file or the new one, never a truncated report.
"""

from __future__ import annotations

import json
import os
import tempfile
from contextlib import contextmanager
from pathlib import Path

from .errors import MavfdiError, OutputExists


def check_writable(path: str | Path, force: bool) -> Path:
    """Raise :class:`OutputExists` if ``path`` exists and ``force`` is false."""
    p = Path(path)
    if p.exists() and not force:
        raise OutputExists(f"{p} exists; use --force to overwrite it")
    if p.exists() and p.is_dir():
        raise OutputExists(f"{p} is a directory")
    parent = p.parent if str(p.parent) else Path(".")
    if not parent.exists():
        raise MavfdiError(f"cannot write {p}: directory {parent} does not exist")
    return p


@contextmanager
def atomic_path(path: str | Path, force: bool = False):
    """Yield a temporary path next to ``path``; rename it over ``path`` on success."""
    p = check_writable(path, force)
    fd, tmp = tempfile.mkstemp(prefix=f".{p.name}.", suffix=".tmp", dir=str(p.parent or "."))
    os.close(fd)
    # mkstemp makes the file 0600; give it the mode a plain open() would.
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(tmp, 0o666 & ~umask)
    try:
        yield Path(tmp)
        if p.exists() and not force:  # appeared meanwhile
            raise OutputExists(f"{p} exists; use --force to overwrite it")
        os.replace(tmp, p)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)


def write_text(path: str | Path, text: str, force: bool = False) -> Path:
    with atomic_path(path, force) as tmp:
        tmp.write_text(text, encoding="utf-8")
    return Path(path)


def write_json(path: str | Path, obj, force: bool = False) -> Path:
    return write_text(path, json.dumps(obj, indent=2, allow_nan=False) + "\n", force)
