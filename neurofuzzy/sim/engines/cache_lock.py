"""numba's disk cache, shared by processes that compile side by side.

numba saves a compiled overload of a function by reading the function's cache index (one
``.nbi`` file per function: a closure's variants share it), choosing a free data file name,
writing the index back and then the data (``numba.core.caching.IndexDataCacheFile.save``). Two
processes that save two signatures of one function at the same time can both read the old
index and choose the same data file: one index is written last and one data file, so the index
can name the other process's overload for a signature; and a process that loads while another
saves can read an index entry whose data file is not yet written (or still holds an older
overload of that name). numba's issues #4807 and #10128 report such races; a process that later
loads the wrong overload refuses the call ("Invalid use of type(CPUDispatcher(...)) with
parameters ... Known signatures: ..." naming another dtype). A study's workers on one machine
(Ray's, or runs side by side) compile the kernels from a cold cache together.

:func:`guard` makes a dispatcher's cache saves hold an exclusive lock on a file beside its
index, ``<index>.lock`` (POSIX ``fcntl.flock``; it is released when the holder exits, even on a
crash), and its loads a shared one: each save's read-modify-write of the index and its data
file happens whole, between other processes' loads. Where ``fcntl`` is missing (Windows) or
the dispatcher has no disk cache, nothing changes. The numba modules guard every dispatcher
they define (:func:`guard_all`); the drivers that ``kernels.segment_kernels`` makes per variant
are guarded as they are made.
"""
from __future__ import annotations

import contextlib
import os

try:
    import fcntl
except ImportError:  # not POSIX: numba's own behaviour
    fcntl = None

__all__ = ["file_lock", "guard", "guard_all"]


@contextlib.contextmanager
def file_lock(path, shared: bool = False):
    """An exclusive (``shared``: a shared) ``fcntl.flock`` on the file ``path`` (created, with its
    directory) for the block: it waits for the holder of a conflicting lock, which the system
    releases when that process exits, even on a crash. Where the file cannot be made (a
    read-only cache directory) or ``fcntl`` is missing, the block runs unlocked."""
    f = None
    if fcntl is not None:
        try:
            os.makedirs(os.path.dirname(os.fspath(path)) or ".", exist_ok=True)
            f = open(path, "a")
        except OSError:
            pass
    if f is None:
        yield
        return
    with f:
        fcntl.flock(f, fcntl.LOCK_SH if shared else fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(f, fcntl.LOCK_UN)


def guard(dispatcher) -> None:
    """Make ``dispatcher``'s disk-cache saves exclusive and its loads shared across processes
    (see the module's docstring); a dispatcher already guarded, or without a disk cache, is
    left as it is."""
    cache_file = getattr(getattr(dispatcher, "_cache", None), "_cache_file", None)
    if fcntl is None or cache_file is None or getattr(cache_file, "_neurofuzzy_guarded", False):
        return
    lock = cache_file._index_path + ".lock"  # noqa: SLF001 - numba keeps the index path there
    save, load = cache_file.save, cache_file.load

    def locked_save(key, data):
        with file_lock(lock):
            save(key, data)

    def locked_load(key):
        with file_lock(lock, shared=True):
            return load(key)

    cache_file.save, cache_file.load = locked_save, locked_load
    cache_file._neurofuzzy_guarded = True


def guard_all(namespace: dict) -> None:
    """:func:`guard` every numba dispatcher among the values of ``namespace`` (a module's globals)."""
    from numba.core.dispatcher import Dispatcher

    for value in list(namespace.values()):
        if isinstance(value, Dispatcher):
            guard(value)
