"""The Ray backend of :mod:`neurofuzzy.sim.sweep`: every shard is a Ray task.

Ray is an optional extra (``pip install -e ".[distributed]"``); only this module imports
it, and only when a :class:`RayBackend` is made. Where to run is a spec string (the
``--ray`` option of ``python -m train`` and ``python -m eval``):

* ``local`` or ``local:N`` — start Ray in this process with ``N`` worker CPUs (default all);
* an address (``HOST:PORT``, ``ray://HOST:PORT``, ``auto``) — join that cluster;
* ``env`` — join the cluster in ``RAY_ADDRESS``.

If Ray is already initialised in this process (a notebook, a test session), that session
is used as it is and left running.

Joining a cluster is bounded, in two steps, each one ``ConfigError`` line when its time is up:

1. the address is probed (:func:`probe`: a TCP connection and a gRPC greeting, the protocol of
   Ray's GCS and client servers); nothing answering within ``connect_timeout``
   (:data:`CONNECT_TIMEOUT_S`, 10 s) is refused at once;
2. ``ray.init`` itself, with a first read of the cluster's resources, runs in a watched thread
   (:func:`join`) and is given up after ``join_timeout`` (:data:`JOIN_TIMEOUT_S`, 60 s): an address that greets like gRPC but is not a
   working Ray cluster, or a GCS that stops answering mid-join, otherwise keeps ``ray.init``
   retrying without end (its GCS client reconnects every few seconds, and the Ray Client of
   ``ray://`` waits in silence).

Why a watched thread and not Ray's own settings: Ray's GCS timeouts
(``gcs_rpc_server_reconnect_timeout_s``, ``gcs_server_request_timeout_seconds``, as ``RAY_…``
environment variables or ``_system_config``) bound single requests or reconnects of Ray's C++
clients, not the whole of ``ray.init``, whose Python side loops over them (node lookup, cluster
id); ``ray.init`` refuses ``_system_config`` when it joins a cluster (it is for one being
started); the Ray Client path of ``ray://`` has other settings again; and where a reconnect limit is reached the
C++ client ends the process with a crash report, not an exception. A deadline on the call as a
whole covers every path and every Ray version. A ``ray.init`` that is given up keeps running in
its (daemon) thread until the process exits, which the command lines do at once (exit 2); in a
long-lived process, Ray cannot be joined again after that.

Neither step touches signals (``ray.init`` in a thread other than the main one leaves SIGTERM
alone too), so SIGTERM ends the process while it waits, killed by the signal itself (status
143 in a shell, as for a SIGTERM at the end of a chunk), and Ctrl-C is the usual ``interrupted``
line and 130. The watching thread waits in slices of :data:`WAIT_SLICE_S`: the kernel may hand a
SIGINT to any of the process's threads (Ray's gRPC threads among them), and Python's handler then
only marks it, for the main thread to act on when it next runs Python code; a single long wait
would not end before the join timeout. Every node must have the same ``neurofuzzy`` and torch
installed; the numba kernels are compiled (and cached) on each node on first use.

Each task needs one CPU (Ray runs its workers with one torch thread), so ``workers`` is the
cluster's CPU count and :class:`~neurofuzzy.sim.sweep.Sweep` makes that many shards per job by
default. A task whose worker dies (killed, out of memory, node lost) is retried by Ray up to
``max_retries`` times; a task that raises is not (the code is deterministic, it would raise
again). Either way the shard is reported by the sweep with its element range.

Progress: each task sends its control-step count to a small actor at most every
``interval`` seconds; the driver reads it while it waits and passes it to the sweep.
"""
from __future__ import annotations

import contextlib
import logging
import os
import socket
import threading
import time
from typing import Callable, Sequence

from ..errors import ConfigError
from .sweep import Sweep, TaskFailed

__all__ = ["RayBackend", "INSTALL", "parse_spec", "open_sweep", "sweep_for", "probe", "join", "CONNECT_TIMEOUT_S",
           "JOIN_TIMEOUT_S"]

#: What to install for ``--ray``.
INSTALL = 'pip install -e ".[distributed]"  (or: pip install "ray>=2.9")'


def _ray():
    try:
        import ray
    except ImportError:
        raise ConfigError(f"--ray needs Ray, which is not installed; install the distributed extra: "
                          f"{INSTALL}") from None
    return ray


#: Seconds an address may take to answer the connection probe (:func:`probe`).
CONNECT_TIMEOUT_S = 10.0
#: Seconds ``ray.init`` may take to join a cluster whose address answered the probe (:func:`join`).
JOIN_TIMEOUT_S = 60.0
#: Seconds between two looks of :func:`join`'s waiting thread at the signals marked for it.
WAIT_SLICE_S = 0.1
#: The HTTP/2 connection preface and an empty SETTINGS frame: a gRPC server answers with its SETTINGS.
_GRPC_HELLO = b"PRI * HTTP/2.0\r\n\r\nSM\r\n\r\n" + b"\x00\x00\x00\x04\x00\x00\x00\x00\x00"


def _host_port(address: str) -> tuple[str, int] | None:
    """``HOST:PORT``, ``ray://HOST:PORT``, ``[IPv6]:PORT`` → ``(host, port)``; ``None`` where there is no port
    (``auto``, a bare host)."""
    rest = address.split("://", 1)[1] if "://" in address else address
    host, sep, port = rest.rpartition(":")
    if not sep or not port.isdigit():
        return None
    return host.strip("[]") or "127.0.0.1", int(port)


def probe(address: str, timeout: float = CONNECT_TIMEOUT_S) -> None:
    """Raise ``ConfigError`` unless something answers like a gRPC server at ``address`` within ``timeout`` s."""
    where = _host_port(address)
    if where is None:
        return
    deadline = time.monotonic() + timeout
    try:
        with socket.create_connection(where, timeout=timeout) as sock:
            sock.settimeout(max(0.001, deadline - time.monotonic()))
            sock.sendall(_GRPC_HELLO)
            if not sock.recv(9):
                raise ConnectionError("the connection was closed without an answer")
    except (OSError, ConnectionError) as err:
        why = "no answer" if isinstance(err, socket.timeout) else (err.strerror or str(err) or type(err).__name__)
        raise ConfigError(f"--ray {address}: no Ray cluster answers at {where[0]}:{where[1]} within {timeout:g} s "
                          f"({why}); start one there (ray start --head) or give another address, or --ray local[:N]"
                          ) from None


class _NoThreadWarning(logging.Filter):
    """Drops Ray's warning that a ``ray.init`` outside the main thread sets no SIGTERM handler (:func:`join`
    wants exactly that)."""

    def filter(self, record: logging.LogRecord) -> bool:
        return "SIGTERM handler is not set" not in record.getMessage()


def join(ray, address: str, timeout: float | None = None, **kw) -> dict:
    """``ray.init(address=address, **kw)`` and a first read of the cluster (its resources, returned), given
    up with a ``ConfigError`` after ``timeout`` s (default :data:`JOIN_TIMEOUT_S`); an error of either is
    raised as it is.

    The call runs in a daemon thread that the caller's thread waits on (see the module docstring for
    why): SIGTERM (its default action, left as it was) and Ctrl-C (``KeyboardInterrupt`` in the waiting
    thread, within :data:`WAIT_SLICE_S` s whichever thread the signal was handed to) both end that wait.
    """
    timeout = JOIN_TIMEOUT_S if timeout is None else float(timeout)
    outcome: list = []

    def init() -> None:
        try:
            ray.init(address=address, **kw)
            outcome.append(ray.cluster_resources())
        except BaseException as err:  # handed to the waiting thread
            outcome.append(err)

    quiet = _NoThreadWarning()
    worker_log = logging.getLogger("ray._private.worker")
    worker_log.addFilter(quiet)
    try:
        thread = threading.Thread(target=init, name=f"ray.init {address}", daemon=True)
        thread.start()
        deadline = time.monotonic() + timeout
        while thread.is_alive() and (left := deadline - time.monotonic()) > 0:
            thread.join(min(left, WAIT_SLICE_S))  # a SIGINT another thread took is acted on between slices
    finally:
        worker_log.removeFilter(quiet)
    if thread.is_alive():
        raise ConfigError(f"--ray {address}: the address answers, but ray.init did not join a Ray cluster there "
                          f"within {timeout:g} s; give the port of a running Ray head (its GCS port, or its client "
                          f"server port for ray://), or --ray local[:N]")
    if isinstance(outcome[0], BaseException):
        raise outcome[0]
    return outcome[0]


def parse_spec(spec: str) -> tuple[str | None, int | None]:
    """``spec`` → ``(address, num_cpus)``: ``local[:N]`` → ``(None, N or None)``, else ``(address, None)``."""
    spec = (spec or "").strip()
    if spec == "local" or spec.startswith("local:"):
        n = spec.partition(":")[2]
        if n == "":
            return None, None
        if not n.isdigit() or int(n) < 1:
            raise ConfigError(f"--ray local:N needs a positive number of workers N, got {spec!r}")
        return None, int(n)
    if spec == "env":
        address = os.environ.get("RAY_ADDRESS", "").strip()
        if not address:
            raise ConfigError("--ray env joins the cluster in RAY_ADDRESS, which is not set; "
                              "give --ray ADDRESS or --ray local[:N]")
        return address, None
    if "=" in spec:
        raise ConfigError(f"--ray got {spec!r}, a config override; put --ray after the KEY=VALUE overrides "
                          f"or give it a value (local, local:N, env or an address)")
    if not spec:
        raise ConfigError("--ray needs local, local:N, env or a cluster address (HOST:PORT, ray://HOST:PORT, auto)")
    return spec, None


class _Board:
    """Control steps done per task, written by the tasks, read by the driver (a Ray actor)."""

    def __init__(self):
        self.steps: dict[int, int] = {}

    def report(self, i: int, k: int) -> None:
        self.steps[i] = max(self.steps.get(i, 0), k)

    def read(self) -> dict[int, int]:
        return dict(self.steps)


def _task(fn: Callable, job, index: int, board, interval: float):
    """Runs on a worker: ``fn(job, report)``, reporting progress to ``board`` every ``interval`` s."""
    report = None
    if board is not None:
        last = [0.0]

        def report(k: int) -> None:
            now = time.monotonic()
            if now - last[0] >= interval:
                last[0] = now
                board.report.remote(index, k)
    return fn(job, report)


class RayBackend:
    """Run sweep shards as Ray tasks (see the module docstring for ``spec``).

    Args:
        spec: where to run: ``local``, ``local:N``, ``env`` or a cluster address.
        max_retries: Ray retries of a task whose worker died.
        interval: seconds between progress reports of a task (and polls of the driver).
        connect_timeout: seconds an address may take to answer (:func:`probe`) before joining it.
        join_timeout: seconds ``ray.init`` may take to join that address (:func:`join`; default
            :data:`JOIN_TIMEOUT_S`, read when the backend is made).

    Use it as a context manager (or call :meth:`close`): a Ray it started is shut down.
    """

    remote = True

    def __init__(self, spec: str = "local", *, max_retries: int = 3, interval: float = 0.5,
                 connect_timeout: float = CONNECT_TIMEOUT_S, join_timeout: float | None = None):
        address, num_cpus = parse_spec(spec)
        ray = _ray()
        self.owner = not ray.is_initialized()
        if self.owner and address is not None:
            probe(address, connect_timeout)
        resources = None
        if self.owner:
            kw = dict(include_dashboard=False, logging_level=logging.WARNING)
            try:
                if address is None:  # "local" starts a new Ray here even where RAY_ADDRESS is set
                    ray.init(address="local", num_cpus=num_cpus or os.cpu_count(), **kw)
                else:
                    resources = join(ray, address, join_timeout, **kw)
            except ConfigError:
                raise
            except (ConnectionError, RuntimeError, ValueError) as err:
                raise ConfigError(f"--ray {spec}: could not start or join Ray: {' '.join(str(err).split())}") from None
        self.ray = ray
        self.spec = spec
        self.max_retries = int(max_retries)
        self.interval = float(interval)
        resources = ray.cluster_resources() if resources is None else resources
        self.workers = max(1, int(resources.get("CPU", 1)))
        self._task = ray.remote(_task).options(num_cpus=1, max_retries=self.max_retries, retry_exceptions=False)

    def run(self, fn: Callable, tasks: Sequence, report: Callable[[int, int], None] | None = None) -> list:
        """``fn(task, report_k)`` on a worker for every task; results in task order (``TaskFailed`` for failures)."""
        ray = self.ray
        board = ray.remote(_Board).options(num_cpus=0).remote() if report is not None else None
        refs = [self._task.remote(fn, task, i, board, self.interval) for i, task in enumerate(tasks)]
        where = {ref: i for i, ref in enumerate(refs)}
        out: list = [None] * len(refs)
        pending = list(refs)
        try:
            while pending:
                ready, pending = ray.wait(pending, num_returns=1, timeout=self.interval)
                for ref in ready:
                    out[where[ref]] = self._outcome(ref)
                if board is not None:
                    for i, k in ray.get(board.read.remote()).items():
                        report(i, k)
        except BaseException:
            for ref in pending:
                ray.cancel(ref, force=True)
            raise
        finally:
            if board is not None:
                ray.kill(board)
        return out

    def _outcome(self, ref):
        ray = self.ray
        try:
            return ray.get(ref)
        except ray.exceptions.RayTaskError as err:  # the task raised: not retried
            cause = err.cause if isinstance(getattr(err, "cause", None), BaseException) else err
            return TaskFailed(f"{type(cause).__name__}: {' '.join(str(cause).split())[:300]}", 1)
        except ray.exceptions.RayError as err:  # the worker or its node died, each retry too
            name = type(err).__name__
            return TaskFailed(f"its worker died ({name}), also in each of {self.max_retries} retries",
                              self.max_retries + 1)

    def close(self) -> None:
        """Shut Ray down if this backend started it."""
        if self.owner and self.ray.is_initialized():
            self.ray.shutdown()
        self.owner = False

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
        return False


def sweep_for(spec: str | None, **kw) -> Sweep | None:
    """A :class:`~neurofuzzy.sim.sweep.Sweep` on Ray for ``spec``, or ``None`` (nothing imported) without one.

    For a command line: a Ray it starts stays up until the process exits (Ray shuts it
    down then); in a long-lived process use :func:`open_sweep`.
    """
    return None if spec is None else Sweep(RayBackend(spec, **kw))


@contextlib.contextmanager
def open_sweep(spec: str | None, **kw):
    """``with open_sweep("local:2") as sweep:``: a :class:`~neurofuzzy.sim.sweep.Sweep` on Ray (``None`` without a spec);
    a Ray it started is shut down at the end of the block."""
    if spec is None:
        yield None
        return
    with RayBackend(spec, **kw) as backend:
        yield Sweep(backend)
