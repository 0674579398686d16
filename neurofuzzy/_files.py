"""Safe file operations (private): atomic writes and exclusive lock files.

Atomic writes: a temporary file in the same folder, fsync'd, then ``os.replace``. A crash, a
kill or a full disk during the write leaves the previous file (or no file) at ``path``, never a
partial one; the temporary file is removed on any error. Files get the ordinary mode of a new
file (``0o666`` less the umask, usually ``0o644``), the same as everything else a run writes.

Lock files (:func:`hold_lock`): an advisory ``flock`` on a small file that names its holder
(pid, host, start time). The operating system drops the lock when the holder's process ends,
however it ends (SIGKILL included), so a lock is never stale; the file itself stays behind,
informational only.
"""
from __future__ import annotations

import datetime
import os
import socket
import tempfile
from pathlib import Path
from typing import IO, Callable

from .errors import ConfigError

__all__ = ["atomic_write", "TEMP_SUFFIX", "remove_stale_temporaries", "HeldLock", "hold_lock"]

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


class HeldLock:
    """A lock taken by :func:`hold_lock`; :meth:`release` (or the end of the process) frees it."""

    def __init__(self, path: Path, fd: int):
        self.path, self._fd = path, fd

    def sign(self) -> None:
        """Write this process's name into the lock file (what a second process's message shows)."""
        stamp = datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ")
        line = f"pid {os.getpid()} on host {socket.gethostname()}, since {stamp}\n".encode()
        os.ftruncate(self._fd, 0)
        os.pwrite(self._fd, line, 0)

    def release(self) -> None:
        if self._fd is not None:
            os.close(self._fd)  # closing the descriptor drops the flock
            self._fd = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.release()
        return False


def _holder(path: Path) -> str:
    try:
        text = path.read_text().strip()
    except OSError:
        text = ""
    return text or "a process that has not written its name yet"


def hold_lock(path, what: str, *, exclusive_create: bool = False, wait: bool = False, sign: bool = True) -> HeldLock:
    """Take the lock file ``path`` for ``what`` (e.g. ``"run directory runs/x"``), or raise ``ConfigError``
    naming the process that holds it.

    ``exclusive_create``: the file must not exist yet (``O_EXCL``): the atomic claim of something new,
    which fails for the second of two processes that claim it at the same instant. ``wait``: wait for
    a lock that is held only briefly (instead of refusing). ``sign``: write this process's name into the
    file now (else call :meth:`HeldLock.sign` once the holder knows it goes ahead: a refused command
    then leaves the file as it was).
    """
    import fcntl

    path = Path(path)
    flags = os.O_RDWR | os.O_CREAT | (os.O_EXCL if exclusive_create else 0)
    try:
        fd = os.open(path, flags, 0o666 & ~_umask())
    except FileExistsError:
        raise ConfigError(f"{what} was claimed by another process at the same moment ({_holder(path)})") from None
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | (0 if wait else fcntl.LOCK_NB))
    except BlockingIOError:
        os.close(fd)
        raise ConfigError(f"{what} is in use by another process ({_holder(path)}); wait for it to end, or stop "
                          f"it first") from None
    except BaseException:
        os.close(fd)
        raise
    lock = HeldLock(path, fd)
    if sign:
        lock.sign()
    return lock
