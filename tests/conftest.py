"""Shared fixtures: the engines under test come from the registry, so a new engine is tested
by every engine-comparison test without editing them, and a missing one is a visible skip.

``NEUROFUZZY_TEST_COMPILES=1`` lists, after the run, every numba compilation of this process:
from a cold cache (a clean checkout, as on CI, or ``NUMBA_CACHE_DIR`` set to an empty
directory) each kernel variant the suite uses compiles once, ~30 s, and most of the suite's
time goes there; a new test should reuse a listed variant where its point allows.
Under pytest-xdist each worker's compilations are listed with the worker's id; subprocesses,
such as the CLI tests', compile in their own process and are not listed."""
import json
import os
import time

import pytest

from neurofuzzy.sim.engines import ENGINES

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
