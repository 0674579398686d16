"""A SIGKILL at every write boundary of a small ``train``, ``eval --checkpoint`` and ``tune`` run, and
the recovery the documentation gives for each, ends exactly where the uninterrupted run ends.

How: :mod:`tests.fault_launcher` runs the command once uninterrupted and logs its write calls
(atomic writes, lock files, history parts, deletions, Optuna's database writes); then, for every
call K, once each with a SIGKILL right before K, right after K, and (atomic writes) with K's
temporary file complete but not yet renamed. After each kill, the recovery:

* ``train``: ``--resume DIR`` where a checkpoint was committed; where none was, the same command
  again (``--out DIR`` takes over a directory of a run killed before its first checkpoint);
* ``eval --checkpoint``: the same command again, into the same ``--out``;
* ``tune``: the same command again (the study in its SQLite storage continues).

Then every data file is compared with the uninterrupted run's, float64 bit for bit: the
checkpoint (all but the run id, a fresh UUID per run), every history part (its payload, and its
place in the digest chain), ``config.json``, the figures, ``metrics.json`` and ``results.md``, the
study's finished trials and the preset file (all but its date and the trial number, which failed
trials left by a kill shift); the set of files is the same. No temporary file is left in a run
directory (``--resume`` removes them); ``eval`` and ``tune`` leave at most the one of an atomic write
killed before its rename, hidden and harmless: they never delete temporary files in their output
folders, where another process may be writing at the same time. The checkpoint run that
``eval --checkpoint`` reads is never written to.

Informational files, not compared: TensorBoard event files (one per process, named by time and
pid; a resumed run adds its own and purges the events after its checkpoint) and the lock files'
holder lines (pid and time). Every other file in the run's folders must have been written
through a logged write call, so a new file that bypasses the atomic writers fails here.
"""
from __future__ import annotations

import json
import math
import os
import signal
from pathlib import Path

import pytest
import torch

from tests.launching import count_run, kill_points, run_plan

from neurofuzzy._files import TEMP_SUFFIX
from neurofuzzy.app.checkpoint import CHECKPOINT_NAME, load_checkpoint, read_data_and_header
from neurofuzzy.app.history import HISTORY_DIR, part_path, verify_parts

pytestmark = pytest.mark.slow  # a few launcher processes, each forking one child per kill

# 80 control steps in chunks of 40, a checkpoint (and a history part) after each: 12 write calls.
TRAIN = ["-m", "train", "--config", "quick", "--no-progress", "--chunk-steps", "40", "--set", "periods=0.01",
         "--set", "engine=eager", "--set", "checkpoint_every=0.005"]
EVAL = ["-m", "eval", "--quick", "--scenarios", "unseen", "--set", "engine=eager", "--set", "periods=0.01"]
# One trial per batch: a kill can only cut a batch before its one value is told (see the tuning docs).
TUNE = ["-m", "tune", "--controller", "pd", "--trials", "2", "--batch", "1", "--robots", "1", "--periods", "0.02",
        "--engine", "eager", "--storage", "sqlite:///tuning.db", "--preset-dir", "presets", "--tuner-seeds", "0"]
INFORMATIONAL = ("events.out.tfevents.",)
LOCK_SUFFIXES = ("run.lock", ".lock")


# ------------------------------------------------------------------------------ comparing
def assert_same(a, b, where: str) -> None:
    """Tensors equal in dtype and every bit; containers recursively; other values equal."""
    if isinstance(a, torch.Tensor):
        assert isinstance(b, torch.Tensor) and a.dtype == b.dtype and torch.equal(a, b), where
    elif isinstance(a, dict):
        assert isinstance(b, dict) and a.keys() == b.keys(), where
        for k in a:
            assert_same(a[k], b[k], f"{where}/{k}")
    elif isinstance(a, (list, tuple)):
        assert type(a) is type(b) and len(a) == len(b), where
        for i, (x, y) in enumerate(zip(a, b)):
            assert_same(x, y, f"{where}[{i}]")
    elif isinstance(a, float) and math.isnan(a):
        assert isinstance(b, float) and math.isnan(b), where
    else:
        assert a == b, f"{where}: {a!r} != {b!r}"


def data_files(folder: Path) -> dict[str, Path]:
    """The files under ``folder`` that are compared: all but the informational ones, lock files and
    temporary files (see :func:`assert_no_temporaries`)."""
    out = {}
    for p in sorted(folder.rglob("*")):
        rel = str(p.relative_to(folder))
        temporary = p.name.startswith(".") and p.name.endswith(TEMP_SUFFIX)
        if p.is_file() and not p.name.startswith(INFORMATIONAL) and not p.name.endswith(LOCK_SUFFIXES) \
                and not temporary:
            out[rel] = p
    return out


def assert_no_temporaries(folder: Path, spec: str = "", calls: list[dict] = ()) -> None:
    """No temporary file is left, except (``eval``, ``tune``) the one of an atomic write killed before its
    rename: those commands never delete temporaries in their output folders, where another process may be
    writing at the same time (its temporary file would be pulled from under it)."""
    stale = [p.name for p in folder.rglob(f".*{TEMP_SUFFIX}")]
    side, _, k = spec.partition(":")
    if side == "inside":
        name = Path(calls[int(k) - 1]["path"]).name
        stale = [p for p in stale if not p.startswith(f".{name}.")]
    assert stale == [], stale


def assert_written_through_the_logged_calls(folder: Path, calls: list[dict]) -> None:
    """Every file of the finished run but TensorBoard's came from a logged write call."""
    logged = {str(Path(c["path"]).resolve()) for c in calls}
    files = [p for p in folder.rglob("*") if p.is_file() and not p.name.startswith(INFORMATIONAL)]
    unlogged = [str(p) for p in files if str(p.resolve()) not in logged and p.name != "writes.log"]
    assert unlogged == [], f"written without a logged write call: {unlogged}"


def assert_same_run(run_dir: Path, ref_dir: Path) -> None:
    """Same files; checkpoint and history parts bit for bit (but the run id); the digest chain holds."""
    assert data_files(run_dir).keys() == data_files(ref_dir).keys()
    assert_no_temporaries(run_dir)
    ckpt, ref = load_checkpoint(run_dir), load_checkpoint(ref_dir)
    h = ckpt["history"]
    verify_parts(run_dir, h["parts"], h["rows"], ckpt["run"])
    assert_same(_comparable(ckpt), _comparable(ref), "checkpoint")
    for i in range(h["parts"]):
        (part, header), (ref_part, ref_header) = (read_data_and_header(part_path(d, i)) for d in (run_dir, ref_dir))
        assert header.pop("run") == ckpt["run"]["id"] and ref_header.pop("run") == ref["run"]["id"]
        assert header == ref_header, i
        assert_same(part, ref_part, f"part {i}")
    for name, p in data_files(ref_dir).items():
        if name != CHECKPOINT_NAME and not name.startswith(HISTORY_DIR):
            assert (run_dir / name).read_bytes() == p.read_bytes(), name  # config.json, figures


def _comparable(ckpt: dict) -> dict:
    """The checkpoint less its run id and the process's global RNG state (torch seeds that afresh in every
    process; a run's draws come from generators seeded from its config, so no result depends on it)."""
    return {**ckpt, "run": {**ckpt["run"], "id": None}, "rng": None}


def snapshot(folder: Path) -> dict[str, bytes]:
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


# ------------------------------------------------------------------------------ train
@pytest.fixture(scope="module")
def train_reference(tmp_path_factory):
    """The uninterrupted training run and its write calls."""
    folder = tmp_path_factory.mktemp("train-ref")
    calls = count_run(folder, [*TRAIN, "--out", str(folder / "run")])
    return folder / "run", calls


def test_train_killed_at_every_write_boundary_resumes_to_the_same_run(tmp_path, train_reference):
    ref_dir, calls = train_reference
    assert_written_through_the_logged_calls(ref_dir, calls)
    assert {c["call"] for c in calls} >= {"hold_lock", "sign", "atomic_write", "write_part"}
    specs = kill_points(calls)
    killed = run_plan(tmp_path / "kills", [{"spec": s, "argv": [*TRAIN, "--out", str(tmp_path / s)]} for s in specs])
    recoveries = []
    for spec, run in zip(specs, killed):
        assert run["code"] == -signal.SIGKILL, (spec, run["stderr"])
        run_dir = tmp_path / spec
        if (run_dir / CHECKPOINT_NAME).exists():
            ckpt = load_checkpoint(run_dir)  # what was committed before the kill verifies
            verify_parts(run_dir, ckpt["history"]["parts"], ckpt["history"]["rows"], ckpt["run"])
            recoveries.append({"spec": "count", "argv": resume_argv(run_dir)})
        else:
            recoveries.append({"spec": "count", "argv": [*TRAIN, "--out", str(run_dir)]})
    for spec, run in zip(specs, run_plan(tmp_path / "recoveries", recoveries)):
        assert run["code"] == 0, (spec, run["stderr"])
        assert_same_run(tmp_path / spec, ref_dir)


def test_resume_killed_at_every_write_boundary_resumes_to_the_same_run(tmp_path, train_reference):
    """A resume that is itself killed, at every write boundary up to its first checkpoint (while it clears what
    the first kill left: the later boundaries are those of a first run), and resumed again."""
    ref_dir, calls = train_reference
    first = next(c["n"] for c in calls if c["call"] == "write_part" and c["path"].endswith("part-000001.pt"))
    start = tmp_path / "start"
    # killed after the second history part, before the checkpoint that counts it: the resume deletes that part
    run_plan(tmp_path / "first", [{"spec": f"after:{first + 1}", "argv": [*TRAIN, "--out", str(start)]}])
    resume_calls = count_run(tmp_path / "count", resume_argv(_copy(start, tmp_path / "counted")))
    assert {"discard_uncommitted", "remove_stale_temporaries"} <= {c["call"] for c in resume_calls}
    first_checkpoint = next(c["n"] for c in resume_calls if c["path"].endswith(CHECKPOINT_NAME))
    specs = kill_points(resume_calls[:first_checkpoint])
    dirs = [_copy(start, tmp_path / s) for s in specs]
    killed = run_plan(tmp_path / "kills", [{"spec": s, "argv": resume_argv(d)} for s, d in zip(specs, dirs)])
    assert all(run["code"] == -signal.SIGKILL for run in killed), [r["stderr"] for r in killed]
    again = run_plan(tmp_path / "again", [{"spec": "count", "argv": resume_argv(d)} for d in dirs])
    for spec, d, run in zip(specs, dirs, again):
        assert run["code"] == 0, (spec, run["stderr"])
        assert_same_run(d, ref_dir)


def resume_argv(run_dir: Path) -> list[str]:
    return ["-m", "train", "--resume", str(run_dir), "--no-progress"]


def _copy(src: Path, dst: Path) -> Path:
    import shutil

    shutil.copytree(src, dst)
    return dst


# ------------------------------------------------------------------------------ eval --checkpoint
def test_eval_killed_at_every_write_boundary_reruns_to_the_same_report(tmp_path, train_reference):
    ref_dir, _ = train_reference
    checkpoint_files = snapshot(ref_dir)
    argv = [*EVAL, "--checkpoint", str(ref_dir)]
    calls = count_run(tmp_path / "ref", [*argv, "--out", str(tmp_path / "ref" / "out")])
    ref_out = tmp_path / "ref" / "out"
    assert_written_through_the_logged_calls(ref_out, calls)
    specs = kill_points(calls)
    runs = []
    for s in specs:
        runs += [{"spec": s, "argv": [*argv, "--out", str(tmp_path / s)]},
                 {"spec": "count", "argv": [*argv, "--out", str(tmp_path / s)]}]
    done = run_plan(tmp_path / "plan", runs)
    for spec, kill, rerun in zip(specs, done[::2], done[1::2]):
        assert kill["code"] == -signal.SIGKILL, (spec, kill["stderr"])
        assert rerun["code"] == 0, (spec, rerun["stderr"])
        out = tmp_path / spec
        assert data_files(out).keys() == data_files(ref_out).keys(), spec
        for name, p in data_files(ref_out).items():
            assert (out / name).read_bytes() == p.read_bytes(), (spec, name)
        assert_no_temporaries(out, spec, calls)
    assert snapshot(ref_dir) == checkpoint_files  # eval --checkpoint only reads the run


# ------------------------------------------------------------------------------ tune
def _study(folder: Path) -> tuple[dict, list[tuple]]:
    """The study's settings and its finished trials in order (params, value, user attributes); no trial
    is left running."""
    import optuna
    from optuna.trial import TrialState

    study = optuna.load_study(study_name="pd-tpe-s0-r0", storage=f"sqlite:///{folder / 'tuning.db'}")
    trials = study.get_trials(deepcopy=False)
    assert not [t.number for t in trials if t.state == TrialState.RUNNING]
    done = [(t.params, t.value, t.user_attrs) for t in trials if t.state == TrialState.COMPLETE]
    return study.user_attrs, done


def _preset(folder: Path) -> tuple[dict, list]:
    """The preset and its trial records, less what a kill may change: the date and the trial
    numbers (a failed trial left by a kill takes a number)."""
    data = json.loads((folder / "presets" / "pd.json").read_text())
    del data["date"], data["study"]["best_trial"]
    for seed in data["tuner_seeds"]:
        del seed["best_trial"]
    trials = json.loads((folder / "presets" / "pd.trials.json").read_text())
    return data, [{k: v for k, v in t.items() if k != "number"} for t in trials]


def test_tune_killed_at_every_write_boundary_reruns_into_the_same_trials(tmp_path):
    ref = tmp_path / "ref"
    calls = count_run(ref, TUNE, cwd=ref)
    assert any(c["call"].startswith("storage.") for c in calls) and any(c["call"] == "atomic_write" for c in calls)
    specs = kill_points(calls)
    runs = []
    for s in specs:
        (tmp_path / s).mkdir()
        runs += [{"spec": s, "argv": TUNE, "cwd": str(tmp_path / s)},
                 {"spec": "count", "argv": TUNE, "cwd": str(tmp_path / s)}]
    done = run_plan(tmp_path / "plan", runs)
    want_study, want_preset = _study(ref), _preset(ref)
    for spec, kill, rerun in zip(specs, done[::2], done[1::2]):
        assert kill["code"] == -signal.SIGKILL, (spec, kill["stderr"])
        assert rerun["code"] == 0, (spec, rerun["stderr"])
        folder = tmp_path / spec
        assert _study(folder) == want_study, spec
        assert _preset(folder) == want_preset, spec
        assert_no_temporaries(folder, spec, calls)
    assert sorted(os.listdir(ref / "presets")) == ["pd.json", "pd.trials.json"]
