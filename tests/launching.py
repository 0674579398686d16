"""Driving :mod:`tests.fault_launcher` from a test: an uninterrupted run with its write calls logged, the
kill points they give, and a plan of runs forked from one launcher process (one import of torch)."""
from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

from tests.sampling import spread
from tests.waiting import HANG_GUARD_S

ROOT = Path(__file__).resolve().parent.parent
LAUNCHER = str(ROOT / "tests" / "fault_launcher.py")


def count_run(folder: Path, argv: list[str], cwd: Path | None = None) -> list[dict]:
    """The uninterrupted run (``fault_launcher.py count``); returns its logged write calls."""
    folder.mkdir(parents=True, exist_ok=True)
    log = folder / "writes.log"
    proc = subprocess.run([sys.executable, LAUNCHER, "count", str(log), *argv], cwd=cwd or ROOT,
                          capture_output=True, text=True, timeout=HANG_GUARD_S)  # the timeout guards a hang only
    assert proc.returncode == 0, proc.stderr
    return [json.loads(line) for line in log.read_text().splitlines()]


def kill_points(calls: list[dict]) -> list[str]:
    """Both sides of every write call, and the renaming of every atomic write. (The end of a history-part
    write is the end of the atomic write it ends with: that moment is killed once.) A spread-out subset
    unless ``NEUROFUZZY_TEST_EXHAUSTIVE=1`` (:func:`tests.sampling.spread`)."""
    specs = []
    for c, nxt in zip(calls, [*calls[1:], None]):
        same_end = c["call"] == "write_part" and nxt is not None and nxt["path"] == c["path"]
        specs += [f"before:{c['n']}"] + ([f"inside:{c['n']}"] if c["call"] == "atomic_write" else []) + \
                 ([] if same_end else [f"after:{c['n']}"])
    return spread(specs)


def run_plan(folder: Path, runs: list[dict]) -> list[dict]:
    """Run ``runs`` (each ``{"spec", "argv", "cwd"?}``) one after the other through one launcher;
    returns each with ``code`` (exit code, or ``-signal``), ``stdout`` and ``stderr`` added."""
    folder.mkdir(parents=True, exist_ok=True)
    for i, run in enumerate(runs):
        run.update(log=None, stdout=str(folder / f"{i}.out"), stderr=str(folder / f"{i}.err"))
    plan = folder / "plan.json"
    results = folder / "codes.json"
    plan.write_text(json.dumps({"results": str(results), "runs": runs}))
    proc = subprocess.run([sys.executable, LAUNCHER, "--plan", str(plan)], cwd=ROOT, capture_output=True,
                          text=True, timeout=HANG_GUARD_S)  # the timeout guards a hang only
    assert proc.returncode == 0, proc.stderr
    codes = json.loads(results.read_text())
    assert len(codes) == len(runs), proc.stderr
    for run, code in zip(runs, codes):
        run.update(code=code, stdout=Path(run["stdout"]).read_text(), stderr=Path(run["stderr"]).read_text())
    return runs
