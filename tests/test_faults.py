"""Fault injection: ``python -m train`` as a subprocess through SIGKILL at random points (during a
checkpoint or history write included), a full disk, a read-only directory and corrupted files.

After every fault: what was committed before it is still there and verifies (checkpoint and
history parts), the CLI said one ``error:`` line (no traceback) where it could still speak, and
``--resume`` finishes the run bit for bit as a run that never saw the fault.

The corruption sweep damages every file a finished run directory holds, whatever files that is (a new
file is covered without a change here). The checkpoint and the history parts are verified data: a
damaged one is refused by name. The others are informational and rewritten, never read by
``--resume`` or ``eval --checkpoint``: ``config.json`` (written again from the checkpoint's config at
every start of the run), ``fig4.png`` and ``learning.png`` (drawn again from the history at the end
of every run), TensorBoard's event files (each process adds its own; a resume hides the events after
its checkpoint) and ``run.lock`` (the lock file: only its OS lock counts; it names the last holder).

Every wait is on a condition (a checkpoint at some step, a process exit), never on a delay
or the first line of output. The full-disk and read-only cases mount a small tmpfs (root only;
they are skipped where mounting is not allowed).
"""
import io
import os
import random
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch

from tests.launching import count_run, run_plan
from tests.sampling import EXHAUSTIVE
from tests.waiting import HANG_GUARD_S, wait_until

from neurofuzzy.app.checkpoint import CHECKPOINT_NAME, MAGIC, CheckpointError, load_checkpoint
from neurofuzzy.experiments.config import apply_overrides, load_config
from neurofuzzy.app.history import HISTORY_DIR, part_path, read_history, verify_parts
from neurofuzzy.app.train import LOCK_NAME, train

pytestmark = pytest.mark.slow  # subprocesses of python -m train, killed, starved of disk, resumed

ROOT = Path(__file__).resolve().parent.parent
PNG_END = b"IEND\xaeB`\x82"
# 400 control steps in chunks of 40, a checkpoint (and a history part) after every chunk.
OVERRIDES = ["periods=0.05", "engine=eager", "checkpoint_every=0.005"]
TRAIN = ["-m", "train", "--config", "quick", "--no-progress", "--chunk-steps", "40",
         *[a for o in OVERRIDES for a in ("--set", o)]]
TOTAL = 400
EVAL = ["-m", "eval", "--quick", "--scenarios", "unseen", "--set", "engine=eager", "--set", "periods=0.005"]


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """The same run, never interrupted (in-process)."""
    r = train(apply_overrides(load_config("quick"), OVERRIDES), run_dir=tmp_path_factory.mktemp("ref") / "run",
              chunk_steps=40, figures=False)
    return {"history": r.load_history(), "checkpoint": load_checkpoint(r.run_dir)}


def python(*args, **kwargs):
    """``python args`` in the checkout, run to its end (the timeout is a hang guard only)."""
    return subprocess.run([sys.executable, *args], cwd=ROOT, capture_output=True, text=True, timeout=HANG_GUARD_S,
                          **kwargs)


def start(*args):
    return subprocess.Popen([sys.executable, *args], cwd=ROOT, text=True, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE)


def committed_step(run_dir: Path) -> int:
    """The checkpoint's step, after checking it and every history part it counts (-1: no checkpoint)."""
    if not (run_dir / CHECKPOINT_NAME).exists():
        return -1
    ckpt = load_checkpoint(run_dir)
    verify_parts(run_dir, ckpt["history"]["parts"], ckpt["history"]["rows"], ckpt["run"])
    return ckpt["plant"]["step"]


def wait_for_step(run_dir: Path, proc, at_least: int) -> int:
    """Wait until a verified checkpoint at step >= ``at_least`` is committed; fail if ``proc`` ends first."""
    def reached():
        try:
            step = committed_step(run_dir)
        except CheckpointError:
            return None  # a part the checkpoint counts may be read while the next one is replaced: retry
        return step if step >= at_least else None

    return wait_until(reached, proc, f"a checkpoint at step >= {at_least}")


def assert_resumes_to_reference(run_dir: Path, reference, *extra):
    proc = python("-m", "train", "--resume", str(run_dir), "--no-progress", *extra)
    assert proc.returncode == 0, proc.stderr
    ckpt = load_checkpoint(run_dir)
    assert ckpt["done"]
    history = read_history(run_dir)
    assert history.keys() == reference["history"].keys()
    for key, v in reference["history"].items():
        assert torch.equal(history[key], v), key
    for key, v in reference["checkpoint"]["controller"].items():
        assert torch.equal(ckpt["controller"][key], v), key
    assert torch.equal(ckpt["plant"]["q"], reference["checkpoint"]["plant"]["q"])
    stale = [p.name for p in run_dir.rglob(".*.tmp")]
    assert stale == [], stale


def snapshot(run_dir: Path) -> dict[str, bytes]:
    return {str(p.relative_to(run_dir)): p.read_bytes() for p in sorted(run_dir.rglob("*")) if p.is_file()}


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_sigkill_at_a_random_point_loses_nothing_committed(tmp_path, reference, seed):
    rng = random.Random(seed)
    target = 40 * rng.randint(1, 5)  # a checkpoint in the first half, then a random moment after it
    run_dir = tmp_path / "run"
    proc = start(*TRAIN, "--out", str(run_dir))
    try:
        seen = wait_for_step(run_dir, proc, target)
        time.sleep(rng.uniform(0.0, 0.03))  # the random point: inside a chunk, a write, or between
    finally:
        proc.kill()
    proc.communicate(timeout=HANG_GUARD_S)  # waits for the killed child's exit; the timeout guards a hang only
    assert proc.returncode == -signal.SIGKILL, f"the run ended by itself before the kill (seed {seed})"
    after = committed_step(run_dir)  # readable, verified, and not older than what was seen committed
    assert seen <= after < TOTAL, (seed, seen, after)
    assert_resumes_to_reference(run_dir, reference)


KILL_DURING_WRITE = """
import io, os, runpy, signal, sys
import neurofuzzy.app.checkpoint as ck

name, nth = sys.argv[1], int(sys.argv[2])
real, count = ck.atomic_write, [0]

def dying(path, write):
    if path.name.startswith(name):
        count[0] += 1
        if count[0] == nth:  # write half of the file, make it reach the disk, then die
            def half(f):
                buf = io.BytesIO()
                write(buf)
                f.write(buf.getvalue()[: len(buf.getvalue()) // 2])
                f.flush()
                os.fsync(f.fileno())
                os.kill(os.getpid(), signal.SIGKILL)
            return real(path, half)
    return real(path, write)

ck.atomic_write = dying
sys.argv = ["train", *sys.argv[3:]]
runpy.run_module("train", run_name="__main__", alter_sys=True)
"""


@pytest.mark.parametrize("name", [CHECKPOINT_NAME, "part-"])
def test_sigkill_while_writing_keeps_the_previous_checkpoint(tmp_path, reference, name):
    run_dir = tmp_path / "run"
    nth = 4  # the 4th checkpoint (or history part) of the run: three are committed before it
    proc = python("-c", KILL_DURING_WRITE, name, str(nth), *TRAIN[2:], "--out", str(run_dir))
    assert proc.returncode == -signal.SIGKILL, proc.stderr
    assert list(run_dir.rglob(".*.tmp")), "the half-written temporary file should be there"
    assert committed_step(run_dir) == 40 * (nth - 1)  # the previous checkpoint survived intact
    if name == "part-":
        assert not part_path(run_dir, nth - 1).exists()
    else:  # the 4th part was written, but no checkpoint counts it: the resume drops and redoes it
        assert part_path(run_dir, nth - 1).exists()
    assert_resumes_to_reference(run_dir, reference)


@pytest.fixture(scope="module")
def finished_run(tmp_path_factory):
    """A finished small run with everything a run directory holds (figures and TensorBoard events too)."""
    folder = tmp_path_factory.mktemp("finished")
    count_run(folder, [*TRAIN, "--set", "periods=0.01", "--out", str(folder / "run")])
    return folder / "run"


def damaged(data: bytes, damage: str) -> bytes | None:
    """``data`` after ``damage`` (None: the file is deleted)."""
    if damage == "flip":  # one byte in the middle: for a data file, inside its payload
        mid = len(data) // 2
        return data[:mid] + bytes([data[mid] ^ 0xFF]) + data[mid + 1:]
    if damage == "truncate":
        return data[: len(data) // 2]
    if damage == "empty":
        return b""
    if damage == "old-format":  # format 1: a plain torch.save without the data-file header
        buf = io.BytesIO()
        torch.save({"format": 1}, buf)
        return buf.getvalue()
    return None


def damage_cases(run_dir: Path) -> list[tuple[str, str]]:
    """Every file of the run directory: the verified data files with each damage and format 1; the
    informational files with one damage each, in turn (each of them with every damage where
    ``NEUROFUZZY_TEST_EXHAUSTIVE=1``, ``tests/sampling.py``)."""
    cases, turn = [], 0
    for p in sorted(run_dir.rglob("*")):
        if p.is_file():
            kinds = ["flip", "truncate", "empty", "delete"]
            if p.read_bytes().startswith(MAGIC):
                kinds.append("old-format")
            elif not EXHAUSTIVE:
                kinds, turn = [kinds[turn % len(kinds)]], turn + 1
            cases += [(str(p.relative_to(run_dir)), kind) for kind in kinds]
    return cases


def test_corrupted_files_are_refused_before_anything_is_used(tmp_path, finished_run):
    """Every file of a finished run directory, flipped, truncated, emptied, deleted (and the verified data
    files replaced by a format-1 file): ``--resume`` and ``eval --checkpoint`` refuse the checkpoint and the
    history parts by name, in one error line, exit 2, before anything is written; the informational files
    (config.json, the figures, TensorBoard events, run.lock) are not read, the run resumes and is evaluated
    as if they were intact, and the resume writes config.json and the figures again as they were."""
    cases = damage_cases(finished_run)
    names = {name for name, _ in cases}
    assert {CHECKPOINT_NAME, "config.json", "fig4.png", "learning.png", LOCK_NAME} <= names
    assert any(n.startswith(HISTORY_DIR + "/part-") for n in names) and any("tfevents" in n for n in names)
    runs, dirs = [], []
    for i, (name, kind) in enumerate(cases):
        run_dir = tmp_path / f"{i}" / "run"
        shutil.copytree(finished_run, run_dir)
        data = damaged((run_dir / name).read_bytes(), kind)
        if data is None:
            (run_dir / name).unlink()
        else:
            (run_dir / name).write_bytes(data)
        dirs.append(run_dir)
        runs += [{"spec": "count", "argv": [*EVAL, "--checkpoint", str(run_dir), "--out", str(run_dir.parent / "eval")]},
                 {"spec": "count", "argv": ["-m", "train", "--resume", str(run_dir), "--no-progress"]}]
    befores = [snapshot(d) for d in dirs]
    done = run_plan(tmp_path / "plan", runs)
    for (name, kind), run_dir, before, ev, resume in zip(cases, dirs, befores, done[::2], done[1::2]):
        if name == CHECKPOINT_NAME or name.startswith(HISTORY_DIR + "/"):
            for what, run in (("eval", ev), ("resume", resume)):
                assert run["code"] == 2 and run["stdout"] == "", (name, kind, what, run["stderr"])
                errors = run["stderr"].splitlines()
                assert errors[-1:] == [e for e in errors if not e.startswith("note:")], (name, kind, what, errors)
                assert errors[-1].startswith("error:") and Path(name).name in errors[-1], (name, kind, what, errors)
            assert snapshot(run_dir) == before, (name, kind)  # nothing written, nothing trained on
        else:
            assert ev["code"] == 0, (name, kind, ev["stderr"])
            assert resume["code"] == 0, (name, kind, resume["stderr"])
            for rewritten in ("config.json", "fig4.png", "learning.png"):
                assert (run_dir / rewritten).read_bytes() == (finished_run / rewritten).read_bytes(), (name, kind)
            assert (run_dir / LOCK_NAME).is_file()


# ------------------------------------------------------------------------------ a real small disk
class SmallDisk:
    def __init__(self, path: Path):
        self.path = path

    def mount(self, size: str) -> None:
        subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={size},mode=0755", "tmpfs", str(self.path)],
                       check=True, capture_output=True)

    def remount(self, options: str) -> None:
        subprocess.run(["mount", "-o", f"remount,{options}", str(self.path)], check=True, capture_output=True)


@pytest.fixture
def disk(tmp_path):
    d = SmallDisk(tmp_path / "disk")
    d.path.mkdir()
    try:
        d.mount("16m")
    except (OSError, subprocess.CalledProcessError) as err:
        pytest.skip(f"cannot mount a tmpfs here (needs root): {getattr(err, 'stderr', err)!r}")
    try:
        yield d
    finally:
        subprocess.run(["umount", "-l", str(d.path)], capture_output=True)


def assert_complete_pngs(run_dir: Path):
    for png in run_dir.glob("*.png"):
        data = png.read_bytes()
        assert data.startswith(b"\x89PNG") and data.endswith(PNG_END), f"{png} is partial ({len(data)} bytes)"


@pytest.mark.parametrize("size", ["160k", "480k"])
def test_full_disk_is_one_error_line_and_loses_nothing(disk, reference, size):
    """A full disk is one "error: ... No space left on device" line and exit 2 (no traceback, from the
    TensorBoard thread neither); every PNG left is complete, what was committed verifies, and after
    the disk grows --resume ends as the uninterrupted run."""
    disk.remount(f"size={size}")
    run_dir = disk.path / "run"
    proc = python(*TRAIN, "--out", str(run_dir))
    assert proc.returncode == 2, (size, proc.returncode, proc.stderr)
    assert "Traceback" not in proc.stderr and "Exception in thread" not in proc.stderr, proc.stderr
    errors = [line for line in proc.stderr.splitlines() if line.startswith("error:")]
    assert errors == [proc.stderr.strip().splitlines()[-1]] and "No space left on device" in errors[0], proc.stderr
    if not run_dir.exists():  # the disk was full before the first checkpoint: no stray directory
        return
    step = committed_step(run_dir)  # what was committed verifies
    assert 0 < step <= TOTAL
    assert_complete_pngs(run_dir)
    disk.remount("size=64m")
    assert_resumes_to_reference(run_dir, reference)
    assert_complete_pngs(run_dir)


def test_read_only_directory_is_one_error_line_and_changes_nothing(disk, reference):
    run_dir = disk.path / "run"
    proc = python(*TRAIN, "--max-chunks", "3", "--out", str(run_dir))
    assert proc.returncode == 130, proc.stderr
    before = snapshot(run_dir)
    disk.remount("ro")
    for args in (["--resume", str(run_dir)], ["--config", "quick", "--runs-dir", str(disk.path / "runs")]):
        proc = python("-m", "train", "--no-progress", *args)
        assert proc.returncode == 2 and proc.stdout == "", proc.stderr
        assert proc.stderr.count("\n") == 1 and "Read-only file system" in proc.stderr, proc.stderr
    assert snapshot(run_dir) == before and not (disk.path / "runs").exists()
    disk.remount("rw")
    assert_resumes_to_reference(run_dir, reference)


def test_magic_marks_every_data_file(reference, tmp_path):
    """Every file under history/ and the checkpoint is a verified data file (the fault tests rely on it)."""
    r = train(apply_overrides(load_config("quick"), OVERRIDES), run_dir=tmp_path / "run", chunk_steps=400,
              max_chunks=1, figures=False)
    files = [r.checkpoint, *sorted((r.run_dir / HISTORY_DIR).iterdir())]
    assert len(files) == 2 and all(p.read_bytes().startswith(MAGIC) for p in files)
    assert os.stat(r.checkpoint).st_mode & 0o777 == os.stat(r.run_dir / "config.json").st_mode & 0o777
