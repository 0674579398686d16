"""A new process loads the numba engine's compiled code from numba's disk cache instead of
compiling it again: every kernel of a run, the drivers that numba makes per (joints, labels,
dtype) included, is found in the cache by the second process that runs the same variant.

numba keys a function's cache entry by its code and, for a closure, by the values it closes
over; the drivers close over numbers only, so that key is the same in every process. Processes
that save to one function's cache side by side lose nothing (``cache_lock``), and every cached
dispatcher of the package goes through that lock."""
import json
import subprocess
import sys

import pytest

from tests.waiting import HANG_GUARD_S

PROBE = r"""
import json
import numpy as np, torch
import neurofuzzy as nf
from neurofuzzy.sim.engines import kernels

F64 = torch.float64
c = nf.AdaptiveFuzzyController(2, batch_shape=(2,), dtype=F64, validate=False)
q0 = torch.tensor([[-1.5, -1.2]] * 2, dtype=F64)
nf.simulate(nf.TwoLinkArm(dtype=F64), c, nf.PaperTrajectory(dtype=F64), q0, torch.zeros_like(q0), t_end=0.01,
            engine="numba")
run_parallel, run_serial, run_packed = kernels.segment_kernels(2, 4, np.float64)
used = [d for d in (run_parallel, run_serial) if d.signatures]
print(json.dumps({"used": len(used), "misses": sum(sum(d.stats.cache_misses.values()) for d in used),
                  "hits": sum(sum(d.stats.cache_hits.values()) for d in used)}))
"""


def _run() -> dict:
    proc = subprocess.run([sys.executable, "-c", PROBE], capture_output=True, text=True,
                          timeout=HANG_GUARD_S)  # the timeout guards a hang only
    assert proc.returncode == 0, proc.stderr
    return json.loads(proc.stdout.strip().splitlines()[-1])


@pytest.mark.slow
def test_a_second_process_loads_the_compiled_drivers_from_the_disk_cache():
    """After one process has run a variant (compiling it, or loading it if the suite already had),
    the next process runs the same variant without compiling any of its drivers."""
    first = _run()
    assert first["used"] >= 1
    second = _run()
    assert second["used"] == first["used"]
    assert second["misses"] == 0, second
    assert second["hits"] >= 1, second


SAVER = r"""
import sys, time, types
from pathlib import Path
from numba.core.caching import IndexDataCacheFile
from neurofuzzy.sim.engines.cache_lock import guard

where, me, count, guarded = Path(sys.argv[1]), sys.argv[2], int(sys.argv[3]), sys.argv[4] == "1"
cache_file = IndexDataCacheFile(str(where), "probe", source_stamp=("stamp", 1))
if guarded:
    guard(types.SimpleNamespace(_cache=types.SimpleNamespace(_cache_file=cache_file)))
(where / f"ready-{me}").touch()
while len(list(where.glob("ready-*"))) < 2:  # both savers start together
    time.sleep(0.001)
for i in range(count):
    cache_file.save((me, i), f"{me}:{i}".encode())
"""


def test_two_processes_saving_one_functions_cache_side_by_side_lose_no_entry(tmp_path):
    """Two processes save 300 signatures each into one numba cache index at the same time through
    :func:`neurofuzzy.sim.engines.cache_lock.guard`: every signature is in the index and loads its
    own data (numba's unguarded read-modify-write of the index loses entries and can give one
    signature another's data file)."""
    from numba.core.caching import IndexDataCacheFile

    count = 300
    procs = [subprocess.Popen([sys.executable, "-c", SAVER, str(tmp_path), me, str(count), "1"],
                              stderr=subprocess.PIPE, text=True) for me in ("a", "b")]
    for p in procs:
        assert p.wait(timeout=HANG_GUARD_S) == 0, p.stderr.read()  # the timeout guards a hang only
    cache_file = IndexDataCacheFile(str(tmp_path), "probe", source_stamp=("stamp", 1))
    for me in ("a", "b"):
        for i in range(count):
            assert cache_file.load((me, i)) == f"{me}:{i}".encode(), (me, i)


def test_every_dispatcher_of_the_numba_modules_and_of_a_variant_saves_under_the_lock():
    """Each disk-cached dispatcher the package defines (its numba modules' functions and the
    drivers ``segment_kernels`` makes) has its cache saves and loads guarded."""
    import numpy as np
    from numba.core.dispatcher import Dispatcher

    from neurofuzzy.sim.engines import jit

    dispatchers = [v for name in jit.NUMBA_MODULES for v in vars(jit.load(name)).values() if isinstance(v, Dispatcher)]
    dispatchers += list(jit.load("kernels").segment_kernels(2, 4, np.float64))
    cached = [d for d in dispatchers if getattr(d._cache, "_cache_file", None) is not None]
    assert len(cached) > 20
    assert all(getattr(d._cache._cache_file, "_neurofuzzy_guarded", False) for d in cached)
