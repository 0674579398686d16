"""Test-only launcher: ``python -m MODULE ARGS`` with every write boundary counted, and a SIGKILL at one.

Usage::

    python tests/fault_launcher.py SPEC LOG -m MODULE ARGS...   # one run
    python tests/fault_launcher.py --plan PLAN.json             # many runs, one import of torch

``SPEC`` is ``count`` (never die), ``before:K``, ``inside:K`` or ``after:K``: the process SIGKILLs
itself right before the K-th write call (1-based) starts, after an atomic write's temporary file
is complete but before it is renamed into place (``inside``, atomic writes only), or right after
the K-th call returned. Every call is appended to ``LOG`` (JSON lines: ``{"n", "call", "path"}``)
before anything else happens, so the log of a ``count`` run lists every boundary of that run.

The write calls are the package's write primitives and the history-part writer, wrapped here and
nowhere in the package:

* ``neurofuzzy._files``: ``atomic_write``, ``hold_lock`` (creates the lock file),
  ``HeldLock.sign`` (writes the holder's name), ``remove_stale_temporaries`` (deletes);
* ``neurofuzzy.app.history``: ``write_part`` and ``discard_uncommitted`` (deletes);
* Optuna's SQL storage (``RDBStorage``): every method of the storage API that writes (each one a
  committed transaction), so a ``tune`` study is cut between any two of its database writes.

``neurofuzzy._files`` is patched before anything else of the package is imported, so the modules
that import its functions by name get the wrappers. TensorBoard's event files are written by
TensorBoard's own thread, not through these calls; they are informational (see ``tests/test_fault_sweep.py``).

``--plan``: ``PLAN.json`` is ``{"results": PATH, "runs": [{"spec", "log", "argv", "stdout", "stderr", "cwd"?}]}``;
the runs go one after the other, each in a child forked from this process once it has imported
the heavy modules (torch, matplotlib, TensorBoard, Optuna) and before it ran anything; ``PATH``
receives ``[exit code or -signal, ...]``. A forked child is the same process ``python -m MODULE``
would be, less the seconds of imports.
"""
from __future__ import annotations

import functools
import json
import os
import runpy
import signal
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

import neurofuzzy._files as files  # the first of the package: patched before the rest imports it

#: This process's kill spec and its write log (set per run).
STATE = {"spec": ("count", 0), "log": None, "n": 0}


def _note(call: str, path) -> int:
    STATE["n"] += 1
    n = STATE["n"]
    if STATE["log"] is not None:
        line = json.dumps({"n": n, "call": call, "path": str(path)}) + "\n"
        fd = os.open(STATE["log"], os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o644)
        try:
            os.write(fd, line.encode())
        finally:
            os.close(fd)
    return n


def _die_if(side: str, n: int) -> None:
    if STATE["spec"] == (side, n):
        sys.stdout.flush()
        sys.stderr.flush()
        os.kill(os.getpid(), signal.SIGKILL)


def _boundary(call: str, fn, path_of):
    """``fn`` with a boundary before and after each call (``path_of(args, kwargs)`` names the file)."""
    @functools.wraps(fn)
    def wrapped(*args, **kwargs):
        n = _note(call, path_of(args, kwargs))
        _die_if("before", n)
        out = fn(*args, **kwargs)
        _die_if("after", n)
        return out

    return wrapped


def _atomic_write(real):
    @functools.wraps(real)
    def wrapped(path, write):
        n = _note("atomic_write", path)
        _die_if("before", n)

        def write_then_maybe_die(f):
            write(f)
            if STATE["spec"] == ("inside", n):  # the temporary file is complete and on disk, not yet renamed
                f.flush()
                os.fsync(f.fileno())
                _die_if("inside", n)

        out = real(path, write_then_maybe_die)
        _die_if("after", n)
        return out

    return wrapped


def _first(args, kwargs):
    return args[0] if args else next(iter(kwargs.values()), "")


def _install() -> None:
    files.atomic_write = _atomic_write(files.atomic_write)
    files.hold_lock = _boundary("hold_lock", files.hold_lock, _first)
    files.remove_stale_temporaries = _boundary("remove_stale_temporaries", files.remove_stale_temporaries, _first)
    files.HeldLock.sign = _boundary("sign", files.HeldLock.sign, lambda a, k: a[0].path)
    import neurofuzzy.app.history as history

    history.write_part = _boundary("write_part", history.write_part,
                                   lambda a, k: history.part_path(a[0], a[1]))
    history.discard_uncommitted = _boundary("discard_uncommitted", history.discard_uncommitted, _first)
    try:
        from optuna.storages import BaseStorage, RDBStorage
    except ImportError:
        return
    for name in sorted(vars(BaseStorage)):
        if name.startswith(("create_", "set_", "delete_")) and name in vars(RDBStorage):
            setattr(RDBStorage, name, _boundary(f"storage.{name}", getattr(RDBStorage, name), lambda a, k: a[0].url))


def _parse_spec(spec: str) -> tuple[str, int]:
    if spec == "count":
        return ("count", 0)
    side, _, k = spec.partition(":")
    if side not in ("before", "inside", "after") or not k.isdigit() or int(k) < 1:
        raise SystemExit(f"error: bad SPEC {spec!r}: count, before:K, inside:K or after:K (K >= 1)")
    return (side, int(k))


def _run_module(spec: str, log, argv: list[str]) -> int:
    """Run ``python -m MODULE ARGS`` (``argv = ["-m", MODULE, *ARGS]``) here; return its exit code."""
    if len(argv) < 2 or argv[0] != "-m":
        raise SystemExit("error: expected -m MODULE ARGS...")
    STATE.update(spec=_parse_spec(spec), log=log, n=0)
    sys.argv = [argv[1], *argv[2:]]
    try:
        runpy.run_module(argv[1], run_name="__main__", alter_sys=True)
    except SystemExit as done:
        code = done.code
        return code if isinstance(code, int) else (0 if code is None else 1)
    return 0


def _child(run: dict) -> None:
    """In a forked child: the run, with its output in files; never returns."""
    code = 1
    try:
        for stream, key in ((1, "stdout"), (2, "stderr")):
            fd = os.open(run[key], os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
            os.dup2(fd, stream)
            os.close(fd)
        if run.get("cwd"):
            os.chdir(run["cwd"])
        code = _run_module(run["spec"], run["log"], run["argv"])
    except BaseException:  # noqa: BLE001 - the child reports any failure as its exit code and stderr
        import traceback

        traceback.print_exc()
    finally:
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(code)


def _plan(path: str) -> None:
    plan = json.loads(Path(path).read_text())
    import matplotlib

    matplotlib.use("Agg")
    for module in ("torch", "matplotlib.pyplot", "torch.utils.tensorboard", "optuna", "neurofuzzy.app.cli",
                   "neurofuzzy.app.train", "neurofuzzy.app.evaluate", "neurofuzzy.app.tune",
                   "neurofuzzy.experiments.report.figures", "neurofuzzy.experiments.tuning.study",
                   "neurofuzzy.sim.sweep_ray"):
        __import__(module)
    codes = []
    for run in plan["runs"]:
        pid = os.fork()
        if pid == 0:
            _child(run)
        _, status = os.waitpid(pid, 0)
        codes.append(os.waitstatus_to_exitcode(status))
        Path(plan["results"]).write_text(json.dumps(codes))


def main(argv: list[str]) -> int:
    _install()
    if argv[:1] == ["--plan"] and len(argv) == 2:
        _plan(argv[1])
        return 0
    if len(argv) < 4:
        raise SystemExit(__doc__.split("\n\n")[1])
    return _run_module(argv[0], argv[1], argv[2:])


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
