"""Shared fixtures: the engines under test come from the registry, so a new engine is tested
by every engine-comparison test without editing them, and a missing one is a visible skip.

``NEUROFUZZY_TEST_COMPILES=1`` lists, after the run, every numba compilation of this process:
from a cold cache (a clean checkout, as on CI, or ``NUMBA_CACHE_DIR`` set to an empty
directory) each kernel variant the suite uses compiles once, ~30 s, and most of the suite's
time goes there; a new test should reuse a listed variant where its point allows.
Under pytest-xdist each worker's compilations are listed with the worker's id; subprocesses,
such as the CLI tests', compile in their own process and are not listed.

One compilation per kernel variant, however many processes need it: the test processes (the
xdist workers, or pytest runs of this checkout side by side) compile a cached numba function
for one signature one at a time (:func:`_one_process_compiles_each_variant`); whoever waited
then loads it from numba's disk cache instead of compiling it a second time."""
import hashlib
import json
import os
import tempfile
import time
from pathlib import Path

import pytest

from neurofuzzy.sim.engines import ENGINES
from neurofuzzy.sim.engines.cache_lock import file_lock

#: ``torch.compile`` takes ~15 s per configuration: its engine runs in the shared tests only
#: with NEUROFUZZY_TEST_COMPILE=1 (``tests/test_engines.py`` always checks it once).
COMPILE = os.environ.get("NEUROFUZZY_TEST_COMPILE") == "1"


def _fast_engine_params():
    for name in ENGINES:
        if name == "eager":
            continue  # the reference every other engine is compared with
        marks = [pytest.mark.skipif(not COMPILE, reason="torch.compile is slow; set NEUROFUZZY_TEST_COMPILE=1")] \
            if name == "compile" else []
        yield pytest.param(name, marks=marks, id=name)


@pytest.fixture(params=list(_fast_engine_params()))
def fast_engine(request) -> str:
    """Every registered engine but the eager reference (see ``neurofuzzy.sim.engines.ENGINES``)."""
    return request.param


def _one_process_compiles_each_variant() -> None:
    """Make numba's ``Dispatcher.compile`` of a disk-cached function hold a file lock named by the
    function (module, name, line, closure constants) and the signature while it looks the variant
    up in the cache and compiles it: a second process that needs it waits, then finds it in the
    cache. Locks nest only down the call graph (a kernel, then what it calls), so they cannot
    deadlock; numba's own in-process compiler lock is taken first, so threads cannot either."""
    try:
        from numba.core import dispatcher
        from numba.core.caching import NullCache
        from numba.core.compiler_lock import global_compiler_lock
    except ImportError:
        return
    real = dispatcher.Dispatcher.compile
    root = Path(__file__).resolve().parent.parent
    locks = Path(tempfile.gettempdir()) / f"neurofuzzy-numba-{hashlib.sha256(str(root).encode()).hexdigest()[:12]}"

    def compile(self, sig):
        if isinstance(self._cache, NullCache):  # not cached on disk: nothing another process could reuse
            return real(self, sig)
        f = self.py_func
        cells = tuple(repr(c.cell_contents) for c in f.__closure__ or ())
        name = hashlib.sha256(repr((f.__module__, f.__qualname__, f.__code__.co_firstlineno, cells,
                                    str(sig))).encode()).hexdigest()[:24]
        with global_compiler_lock, file_lock(locks / name):  # waits for the process that compiles it
            return real(self, sig)

    locks.mkdir(exist_ok=True)
    dispatcher.Dispatcher.compile = compile


_one_process_compiles_each_variant()


def _share_the_cores() -> None:
    """Under pytest-xdist each worker runs torch's intra-op pool on its share of the cores
    (``os.cpu_count() // PYTEST_XDIST_WORKER_COUNT``, at least 1). With a pool as wide as the
    machine in every worker, each parallel region waits for threads whose cores the other
    workers hold (a test of hybrid TSK fits took 48 s instead of 16 s with the other core busy). Results
    do not depend on it (the engines give the same bits on any thread split); a test about
    threads sets its own count. The tests' subprocesses get the same share (``OMP_NUM_THREADS``,
    unless it is set)."""
    workers = int(os.environ.get("PYTEST_XDIST_WORKER_COUNT", "0"))
    if workers > 1:
        import torch

        share = max(1, (os.cpu_count() or 1) // workers)
        torch.set_num_threads(share)
        os.environ.setdefault("OMP_NUM_THREADS", str(share))  # the tests' subprocesses (CLI runs) too


_share_the_cores()

#: The dtypes of the kernel variant most of the suite runs on: the paper's (two joints, four labels
#: per input). Under pytest-xdist worker ``gw<i>`` compiles the one of dtype ``i`` before its first
#: test (:func:`_compile_side_by_side`).
SHARED_DTYPES = ("float64", "float32")
#: A session with tests from at least this many files is taken for a run of the whole suite (or of
#: its quick or slow part), which runs on both.
WHOLE_SUITE_FILES = 10


@pytest.fixture(scope="session", autouse=True)
def _compile_side_by_side(request):
    """From a cold cache the first tests of every worker need the same kernel: one worker
    compiles it and the others wait for its lock, then all of them need the next one. In a run of
    the whole suite on several workers, worker ``i`` first runs the paper setup for a few steps
    in ``SHARED_DTYPES[i]`` on the numba engine (compiling its serial driver and all it calls),
    so the two compile side by side; from a warm cache that loads them from disk. A smaller
    selection compiles what it needs as it goes."""
    worker, count = os.environ.get("PYTEST_XDIST_WORKER", ""), int(os.environ.get("PYTEST_XDIST_WORKER_COUNT", "1"))
    index = int(worker[2:]) if worker.startswith("gw") and worker[2:].isdigit() else -1
    files = {item.path for item in request.session.items}
    if count < 2 or not 0 <= index < len(SHARED_DTYPES) or len(files) < WHOLE_SUITE_FILES:
        return
    import torch

    import neurofuzzy as nf

    dtype = getattr(torch, SHARED_DTYPES[index])
    q0 = torch.zeros(2, 2, dtype=dtype)
    nf.simulate(nf.TwoLinkArm(dtype=dtype), nf.AdaptiveFuzzyController(2, batch_shape=(2,), dtype=dtype, validate=False),
                nf.PaperTrajectory(dtype=dtype), q0, q0, t_end=0.002, engine="numba")


class _CompileLog:
    """Every outermost numba compilation (a kernel and all it calls) with its seconds and test."""

    def __init__(self):
        from numba.core import event

        self.rows, self._starts, self.test = [], [], "(collection)"
        listener = type("Listener", (event.Listener,), {"on_start": self._start, "on_end": self._end})()
        event.register("numba:compile", listener)

    def _start(self, ev):
        self._starts.append(time.perf_counter())

    def _end(self, ev):
        seconds = time.perf_counter() - self._starts.pop()
        if self._starts:  # nested: counted in the outermost one
            return
        f = ev.data["dispatcher"].py_func
        cells = zip(f.__code__.co_freevars, f.__closure__ or ())
        consts = " ".join(f"{k}={c.cell_contents}" for k, c in cells if isinstance(c.cell_contents, int))
        dtypes = sorted({t for t in ("float32", "float64") if t in str(ev.data["args"])})
        what = " ".join(x for x in (f.__qualname__.split(".")[-1], consts, "/".join(dtypes)) if x)
        self.rows.append((seconds, what, self.test, os.environ.get("PYTEST_XDIST_WORKER", "")))


_COMPILES = _CompileLog() if os.environ.get("NEUROFUZZY_TEST_COMPILES") == "1" else None


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_protocol(item, nextitem):
    if _COMPILES is not None:
        _COMPILES.test = item.nodeid
    yield


def pytest_sessionfinish(session):
    if _COMPILES is not None and hasattr(session.config, "workeroutput"):  # an xdist worker
        session.config.workeroutput["neurofuzzy_compiles"] = json.dumps(_COMPILES.rows)


@pytest.hookimpl(optionalhook=True)
def pytest_testnodedown(node, error):  # the xdist controller, once per worker
    if _COMPILES is not None:
        _COMPILES.rows.extend(map(tuple, json.loads(getattr(node, "workeroutput", {}).get("neurofuzzy_compiles", "[]"))))


def pytest_terminal_summary(terminalreporter):
    if _COMPILES is None:
        return
    rows = sorted(_COMPILES.rows, reverse=True)
    terminalreporter.section(f"numba compilations: {len(rows)}, {sum(r[0] for r in rows):.0f} s")
    for seconds, what, test, worker in rows:
        terminalreporter.write_line(f"{seconds:7.1f} s  {what}  ({test}{' ' + worker if worker else ''})")


@pytest.fixture
def one_torch_thread():
    """One intra-op torch thread for the test (small tensors: no OpenMP barrier stalls on a busy
    2-core machine; bitwise comparisons see one summation order)."""
    import torch

    n = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(n)
