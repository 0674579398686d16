"""Atomic file writes (private): a temporary file in the same folder, fsync'd, then ``os.replace``.

A crash, a kill or a full disk during the write leaves the previous file (or no file)
at ``path``, never a partial one; the temporary file is removed on any error. Files get
the ordinary mode of a new file (``0o666`` less the umask, usually ``0o644``), the same
as everything else a run writes.
"""
from __future__ import annotations

import os
import tempfile
from pathlib import Path
from typing import IO, Callable

__all__ = ["atomic_write", "TEMP_SUFFIX", "remove_stale_temporaries"]

#: Suffix of the temporary files; :func:`remove_stale_temporaries` clears those a kill left behind.
TEMP_SUFFIX = ".tmp"


def _umask() -> int:
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def atomic_write(path, write: Callable[[IO[bytes]], None]) -> Path:
    """Call ``write(f)`` on a temporary binary file next to ``path``, then rename it to ``path``."""
    path = Path(path)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=TEMP_SUFFIX, dir=path.parent)
    try:
        os.fchmod(fd, 0o666 & ~_umask())
        with os.fdopen(fd, "wb") as f:
            write(f)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        raise
    _fsync_dir(path.parent)
    return path


def _fsync_dir(folder: Path) -> None:
    """Make the rename itself durable (best effort: some file systems refuse a directory fsync)."""
    try:
        fd = os.open(folder, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def remove_stale_temporaries(folder, name: str) -> list[Path]:
    """Delete the temporary files of ``name`` that a killed writer left in ``folder``."""
    removed = []
    for p in Path(folder).glob(f".{name}.*{TEMP_SUFFIX}"):
        try:
            p.unlink()
            removed.append(p)
        except OSError:
            pass
    return removed
