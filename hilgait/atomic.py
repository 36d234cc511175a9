"""Files written so that a crash or a full disk never leaves a half-written one: temp file, fsync, rename."""

from __future__ import annotations

import os
import shutil
from pathlib import Path


def write_atomic(path: str | Path, text: str, backup: bool = True) -> None:
    """Replace ``path`` with ``text`` in one rename; the previous file (if any) is kept as ``<path>.bak``.

    The text goes to a temporary file beside ``path``, is flushed and fsynced, then
    renamed over it, and the directory is fsynced so the rename survives a power cut.
    A failure anywhere leaves the old file as it was.
    """
    path = Path(path)
    tmp = path.with_name(f".{path.name}.tmp")
    try:
        with open(tmp, "w", encoding="utf-8") as fh:
            fh.write(text)
            fh.flush()
            os.fsync(fh.fileno())
        if backup and path.exists():
            shutil.copy2(path, path.with_name(path.name + ".bak"))
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)
    dir_fd = os.open(path.parent, os.O_RDONLY)
    try:
        os.fsync(dir_fd)
    finally:
        os.close(dir_fd)
