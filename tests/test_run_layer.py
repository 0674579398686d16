"""The run layer in process: bad settings are one ``error:`` line and exit 2 before anything is written,
a run directory stays inside ``--runs-dir``, is claimed atomically and locked against a second writer,
history parts are bound to their run, and a finished run can be extended (never cut)."""
import math
import shlex
import shutil
import threading

import pytest
import torch

from neurofuzzy._files import hold_lock
from neurofuzzy.app.checkpoint import CHECKPOINT_NAME, CheckpointError, load_checkpoint
from neurofuzzy.app.cli import eval_main, train_main
from neurofuzzy.app.evaluate import trained_from_checkpoint
from neurofuzzy.app.history import part_path, read_history
from neurofuzzy.app.train import LOCK_NAME, resume_command, train
from neurofuzzy.errors import ConfigError
from neurofuzzy.experiments.config import ExperimentConfig, apply_overrides, load_config

TINY = ["periods=0.0105", "engine=eager", "checkpoint_every=0.002", "record_every=10"]  # 84 steps, 5 parts
CLI = ["--config", "quick", "--no-progress", *[a for item in TINY for a in ("--set", item)]]


def tiny(*more):
    return apply_overrides(load_config("quick"), [*TINY, *more])


def one_error_line(capsys, code, needle):
    err = capsys.readouterr().err
    lines = err.strip().splitlines()
    assert code == 2 and len(lines) == 1 and lines[0].startswith("error:") and needle in lines[0], err
    assert "Traceback" not in err
    return lines[0]


@pytest.fixture(scope="module")
def finished(tmp_path_factory):
    """A finished tiny run (84 control steps: it ends between two records) and its result."""
    d = tmp_path_factory.mktemp("finished") / "run"
    return d, train(tiny(), run_dir=d, figures=False)


def copy_run(src, dst):
    shutil.copytree(src, dst)
    return dst


# ------------------------------------------------------------------ settings refused before any file
FLOATS = ["periods", "dt", "control_period", "q_weight", "radius", "eps_star", "ridge", "consequent_range",
          "uncertainty", "payload_factor", "checkpoint_every", "tolerance"]


@pytest.mark.parametrize("key", FLOATS + ["d0"])
@pytest.mark.parametrize("value", ["NaN", "Infinity", "-Infinity"])
def test_float_settings_refuse_nan_and_infinity(key, value):
    """Every float setting refuses NaN and ±inf, except d0=inf (documented: a dead zone that never ends)."""
    if key == "d0" and value == "Infinity":
        assert math.isinf(apply_overrides(ExperimentConfig(), [f"{key}={value}"]).d0)
        return
    with pytest.raises(ConfigError, match=key):
        apply_overrides(ExperimentConfig(), [f"{key}={value}"])


@pytest.mark.parametrize("when", ["NaN", "-5", "40", "1e9"])
def test_a_payload_change_outside_the_run_is_refused(when):
    """payload_time must fall inside the run (default 5 periods = 40 s), or the change would silently never happen."""
    with pytest.raises(ConfigError, match="payload_time"):
        apply_overrides(ExperimentConfig(), ["payload_factor=2", f"payload_time={when}"])
    assert apply_overrides(ExperimentConfig(), ["payload_factor=2", "payload_time=0"]).payload_time == 0.0


@pytest.mark.parametrize("seed, batch", [(2 ** 62, 1), (-1, 1), (2 ** 61 - 1, 2)])
def test_seeds_out_of_range_are_refused_with_the_range(seed, batch):
    """The run's seeds seed … seed + batch - 1 must lie in [0, 2**61); the message names the seed and the range."""
    with pytest.raises(ConfigError, match=rf"seed={seed} is out of range.*\[0, 2\*\*61\)"):
        apply_overrides(ExperimentConfig(), [f"seed={seed}", f"batch={batch}"])
    apply_overrides(ExperimentConfig(), [f"seed={2 ** 61 - batch}", f"batch={batch}"])


TRAVERSALS = ["../../escape", "..", ".", "a/../../b", "/tmp/abs", "a/b", "a\\b", "a\x00b", "", ".hidden", " x",
              "x" * 101]


@pytest.mark.parametrize("name", TRAVERSALS)
def test_experiment_names_that_are_not_one_folder_name_are_refused(name):
    """The experiment name becomes a folder under --runs-dir: traversal, absolute paths, separators, NUL,
    a leading dot, spaces and over-long names are refused."""
    with pytest.raises(ConfigError, match="experiment="):
        ExperimentConfig.from_dict({"experiment": name})


@pytest.mark.parametrize("name", ["../../escape", "/tmp/abs-escape", "a\x00b"])
def test_train_writes_nothing_outside_runs_dir(tmp_path, capsys, name):
    """``--set experiment=<traversal>`` is one error line and writes nothing, inside --runs-dir or outside it."""
    runs = tmp_path / "deep" / "runs"
    runs.mkdir(parents=True)
    code = train_main([*CLI, "--set", f"experiment={name}", "--runs-dir", str(runs)])
    one_error_line(capsys, code, "experiment=")
    assert [p for p in tmp_path.rglob("*") if p != runs and p != runs.parent] == []


@pytest.mark.parametrize("argv, needle", [
    (["--set", "q_weight=1e308"], "linear algebra"),
    (["--set", "consequent_range=NaN"], "consequent_range"),
    (["--set", "payload_factor=2", "--set", "payload_time=NaN"], "payload_time"),
    (["--set", "payload_factor=2", "--set", "payload_time=-5"], "payload_time"),
    (["--seed", "4611686018427387904"], "seed=4611686018427387904"),
])
def test_bad_settings_are_one_line_and_leave_no_directory(tmp_path, capsys, argv, needle):
    """Each is refused with one error line, exit 2 and no traceback, and no run directory is left."""
    code = train_main([*CLI, *argv, "--out", str(tmp_path / "r")])
    one_error_line(capsys, code, needle)
    assert not (tmp_path / "r").exists()


@pytest.mark.parametrize("spec", [",", ", ,", ""])
def test_eval_with_no_scenario_named_is_an_error(tmp_path, capsys, spec):
    """``--scenarios ,`` names nothing: an error, and no empty results.md or metrics path is written."""
    code = eval_main(["--scenarios", spec, "--out", str(tmp_path / "e")])
    one_error_line(capsys, code, "names no scenario")
    assert not (tmp_path / "e").exists()


# ------------------------------------------------------------------ resume: extend, never cut
def test_a_run_that_ended_between_two_records_can_be_extended_bit_for_bit(tmp_path, finished):
    """Extending a finished run whose step count is not a multiple of record_every gives the history and
    parameters of one run of the longer length."""
    src, first = finished
    assert first.steps_done % first.cfg.record_every != 0
    ext = train(resume=copy_run(src, tmp_path / "ext"), overrides={"periods": 0.02}, figures=False)
    whole = train(tiny("periods=0.02"), run_dir=tmp_path / "whole", figures=False)
    assert ext.steps_done == whole.steps_done == 160
    a, b = read_history(tmp_path / "ext"), read_history(tmp_path / "whole")
    assert a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)
    sa, sb = ext.controller.state_dict(), whole.controller.state_dict()
    assert all(torch.equal(sa[k], sb[k]) for k in sa)


def test_a_shorter_periods_on_resume_is_refused(tmp_path, finished, capsys):
    """A resumed run can only be continued or extended: a smaller periods is one error line, the run untouched."""
    run = copy_run(finished[0], tmp_path / "r")
    before = load_checkpoint(run)["plant"]["step"]
    code = train_main(["--resume", str(run), "--set", "periods=0.005", "--no-progress"])
    one_error_line(capsys, code, "shorter than the run's periods")
    assert load_checkpoint(run)["plant"]["step"] == before and ExperimentConfig.from_dict(
        load_checkpoint(run)["config"]).periods == 0.0105


def test_the_continue_command_is_shell_quoted(tmp_path, capsys):
    """The printed 'continue with:' command can be pasted for a path with spaces and quotes."""
    out = tmp_path / "a dir with 'quotes' and spaces"
    code = train_main([*CLI, "--max-chunks", "1", "--out", str(out)])
    err = capsys.readouterr().err
    assert code == 130
    line = next(x for x in err.splitlines() if "continue with: " in x)
    assert shlex.split(line.split("continue with: ", 1)[1]) == ["python", "-m", "train", "--resume", str(out)]
    assert resume_command(out) == line.split("continue with: ", 1)[1]


def test_resume_removes_every_temporary_a_kill_left(tmp_path, finished):
    """Temporaries of the figures, config and checkpoint (a kill during their write) are removed on resume."""
    run = copy_run(finished[0], tmp_path / "r")
    leftovers = [run / ".fig4.png.x1.tmp", run / ".learning.png.x2.tmp", run / ".config.json.x3.tmp",
                 run / f".{CHECKPOINT_NAME}.x4.tmp", run / "history" / ".part-000009.pt.x5.tmp"]
    for p in leftovers:
        p.write_bytes(b"partial")
    train(resume=run, figures=False)
    assert not any(p.exists() for p in leftovers)


# ------------------------------------------------------------------ run identity
def assert_refused_everywhere(run, needle):
    """``--resume`` and ``eval --checkpoint`` of ``run`` both raise a ``CheckpointError`` matching ``needle``."""
    with pytest.raises(CheckpointError, match=needle):
        train(resume=run, figures=False)
    with pytest.raises(CheckpointError, match=needle):
        trained_from_checkpoint(run)


def test_swapped_history_parts_are_refused(tmp_path, finished):
    """Two parts swapped: resume and eval --checkpoint refuse it, naming the part."""
    run = copy_run(finished[0], tmp_path / "r")
    a, b = part_path(run, 1), part_path(run, 2)
    tmp = a.with_suffix(".swap")
    a.rename(tmp), b.rename(a), tmp.rename(b)
    assert_refused_everywhere(run, "swapped or renamed")


def test_a_part_from_another_run_of_the_same_config_is_refused(tmp_path, finished):
    """A part copied in from another run of the same config (same rows, same index) is refused."""
    run = copy_run(finished[0], tmp_path / "r")
    other = tmp_path / "other"
    train(tiny(), run_dir=other, figures=False)
    shutil.copy(part_path(other, 2), part_path(run, 2))
    assert_refused_everywhere(run, "belongs to another run")


def test_another_runs_checkpoint_is_refused(tmp_path, finished):
    """Another run's checkpoint next to these parts is refused (the parts belong to another run)."""
    run = copy_run(finished[0], tmp_path / "r")
    other = tmp_path / "other"
    train(tiny(), run_dir=other, figures=False)
    shutil.copy(other / CHECKPOINT_NAME, run / CHECKPOINT_NAME)
    assert_refused_everywhere(run, "another run")


# ------------------------------------------------------------------ claim and lock
def _at_once(claim, n: int = 4) -> None:
    """Run ``claim(barrier)`` in ``n`` threads that a barrier releases together, and wait for them all."""
    barrier = threading.Barrier(n)
    threads = [threading.Thread(target=claim, args=(barrier,)) for _ in range(n)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()


def test_two_claims_of_one_lock_file_at_once_give_exactly_one_winner(tmp_path):
    """Of several threads that claim one new lock file at the same instant, exactly one gets it."""
    for trial in range(5):
        path, wins, errors = tmp_path / f"lock{trial}", [], []

        def claim(barrier):
            barrier.wait()
            try:
                wins.append(hold_lock(path, "x", exclusive_create=True))
            except ConfigError as err:
                errors.append(str(err))

        _at_once(claim)
        assert len(wins) == 1 and len(errors) == 3 and all("another process" in e for e in errors)
        wins[0].release()


@pytest.mark.parametrize("exists", [False, True])
def test_two_runs_claiming_one_out_at_once_give_exactly_one_winner(tmp_path, exists):
    """Several runs claim one --out (new, or an existing empty directory) at the same instant: exactly one
    gets it, the others get a one-line ConfigError."""
    from types import SimpleNamespace

    from neurofuzzy.app.train import _claim_run_dir

    for trial in range(5):
        out, wins, errors = tmp_path / f"r{trial}", [], []
        if exists:
            out.mkdir()

        def claim(barrier):
            run = SimpleNamespace(cfg=tiny(), lock=None)
            barrier.wait()
            try:
                _claim_run_dir(run, out, None)
                wins.append(run.lock)
            except ConfigError as err:
                errors.append(str(err))

        _at_once(claim)
        assert len(wins) == 1 and len(errors) == 3, errors
        wins[0].release()


def test_a_live_run_is_locked_against_a_second_resume(tmp_path, finished, capsys):
    """While a process holds a run's lock, --resume of that run is one line naming the holder, and nothing changes."""
    run = copy_run(finished[0], tmp_path / "r")
    before = {p: p.stat().st_mtime_ns for p in run.rglob("*")}
    with hold_lock(run / LOCK_NAME, "test"):
        code = train_main(["--resume", str(run), "--set", "periods=0.02", "--no-progress"])
        line = one_error_line(capsys, code, "is in use by another process")
        assert "pid " in line and " on host " in line
    assert {p: p.stat().st_mtime_ns for p in run.rglob("*") if p.name != LOCK_NAME} == \
           {p: t for p, t in before.items() if p.name != LOCK_NAME}
    assert train_main(["--resume", str(run), "--set", "periods=0.02", "--no-progress"]) == 0  # free again


def test_out_of_a_directory_another_run_is_claiming_is_refused(tmp_path, capsys):
    """--out of a directory whose lock another process holds (a run before its first checkpoint) is refused."""
    out = tmp_path / "r"
    out.mkdir()
    with hold_lock(out / LOCK_NAME, "test"):
        code = train_main([*CLI, "--out", str(out)])
        one_error_line(capsys, code, "in use by another process")
    assert [p.name for p in out.iterdir()] == [LOCK_NAME]


def test_a_run_killed_before_its_first_checkpoint_can_be_restarted_with_out(tmp_path, capsys):
    """What a run killed before its first checkpoint leaves (config.json, events, the free lock file): --resume
    says to start it again with --out, and --out of that directory does so."""
    out = tmp_path / "r"
    out.mkdir()
    (out / LOCK_NAME).write_text("pid 1 on host gone\n")
    (out / "config.json").write_text("{}")
    (out / "events.out.tfevents.1.host.1.0").write_bytes(b"")
    (out / ".config.json.x.tmp").write_bytes(b"")
    code = train_main(["--resume", str(out), "--no-progress"])
    one_error_line(capsys, code, "stopped before its first checkpoint")
    assert train_main([*CLI, "--out", str(out)]) == 0
    assert load_checkpoint(out)["done"] and not (out / ".config.json.x.tmp").exists()


def test_out_still_refuses_a_directory_with_other_files(tmp_path, capsys):
    """A directory holding anything a run does not write before its first checkpoint is never reused."""
    out = tmp_path / "r"
    out.mkdir()
    (out / LOCK_NAME).write_text("")
    (out / "notes.txt").write_text("mine")
    code = train_main([*CLI, "--out", str(out)])
    one_error_line(capsys, code, "never reused")
    assert (out / "notes.txt").read_text() == "mine"


# ------------------------------------------------------------------ sizes checked before allocating
@pytest.mark.parametrize("argv, needle", [
    (["--set", "batch=100000000"], "batch=100000000 (200000000 elements"),
    (["--set", "trajectory_samples=2000000000"], "trajectory_samples=2000000000"),
    (["--chunk-steps", "100000000000", "--set", "periods=2000000", "--set", "checkpoint_every=2000000"],
     "needs about"),
])
def test_sizes_that_cannot_fit_are_refused_before_allocating(tmp_path, capsys, argv, needle):
    """A size that asks for more memory than is available is one line with both byte counts, before anything
    of that size is built, and leaves no directory."""
    code = train_main([*CLI, *argv, "--out", str(tmp_path / "r")])
    line = one_error_line(capsys, code, needle)
    assert "needs about" in line and "is available" in line
    assert not (tmp_path / "r").exists()


def test_eval_sizes_are_checked_before_any_scenario_runs(tmp_path, capsys):
    """eval refuses a batch that cannot fit before it runs or writes anything."""
    code = eval_main(["--scenarios", "paper", "--set", "batch=100000000", "--out", str(tmp_path / "e")])
    one_error_line(capsys, code, "needs about")
    assert not (tmp_path / "e").exists()


def test_the_size_check_uses_the_available_memory(monkeypatch):
    """The same run passes or is refused depending only on the memory available (the estimate is fixed)."""
    from neurofuzzy.app import sizes

    need, _ = sizes.run_bytes(tiny())
    monkeypatch.setattr(sizes, "available_bytes", lambda device=None: need + 1)
    sizes.check_run(tiny())
    monkeypatch.setattr(sizes, "available_bytes", lambda device=None: need - 1)
    with pytest.raises(ConfigError, match=f"needs about {sizes.human(need)}"):
        sizes.check_run(tiny())
    monkeypatch.setattr(sizes, "available_bytes", lambda device=None: None)  # unknown: nothing is refused
    sizes.check_run(apply_overrides(tiny(), ["batch=100000000"]))


# ------------------------------------------------------------------ Ray: a bounded connect
def test_a_ray_address_where_nothing_listens_is_one_error_line():
    """Nothing listening at the address: refused at once (connection refused), naming the address."""
    import socket

    from neurofuzzy.sim.sweep_ray import probe

    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    for address in (f"127.0.0.1:{port}", f"ray://127.0.0.1:{port}"):
        with pytest.raises(ConfigError, match=rf"no Ray cluster answers at 127.0.0.1:{port} within 10 s"):
            probe(address)


def test_a_ray_address_that_accepts_but_never_answers_fails_within_the_connect_timeout():
    """A port that accepts connections but never answers like Ray is refused when the connect timeout ends."""
    import socket

    from neurofuzzy.sim.sweep_ray import probe

    with socket.socket() as listener:
        listener.bind(("127.0.0.1", 0))
        listener.listen()
        port = listener.getsockname()[1]
        with pytest.raises(ConfigError, match=r"within 0.2 s \(no answer\)"):
            probe(f"127.0.0.1:{port}", 0.2)


@pytest.mark.slow
@pytest.mark.parametrize("command", ["train", "eval"])
def test_sigterm_ends_a_wait_for_a_ray_address(tmp_path, command):
    """While ``--ray ADDRESS`` waits for an address that accepts but never answers, SIGTERM ends the process."""
    import signal
    import socket
    import subprocess
    import sys
    from pathlib import Path

    pytest.importorskip("ray")
    from tests.waiting import HANG_GUARD_S, wait_until

    root = Path(__file__).resolve().parent.parent
    with socket.socket() as listener:
        listener.bind(("127.0.0.1", 0))
        listener.listen()
        listener.setblocking(False)
        args = ["--scenarios", "paper", "--quick"] if command == "eval" else ["--config", "quick"]
        proc = subprocess.Popen([sys.executable, "-m", command, *args, "--out", str(tmp_path / "o"), "--ray",
                                 f"127.0.0.1:{listener.getsockname()[1]}"], cwd=root, stderr=subprocess.PIPE,
                                stdout=subprocess.DEVNULL, text=True)

        def accepted():
            try:
                return listener.accept()[0]
            except BlockingIOError:
                return None

        conn = wait_until(accepted, proc, "the connection to the address")
        proc.send_signal(signal.SIGTERM)
        proc.wait(timeout=HANG_GUARD_S)  # a hang guard only
        conn.close()
    assert proc.returncode in (-signal.SIGTERM, 128 + signal.SIGTERM), proc.stderr.read()
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize("name", ["../../escape", "/abs/path", "a\x00b", "..", "a/b"])
def test_a_study_lock_file_stays_beside_its_database(tmp_path, name):
    """Whatever the study name, its lock file is one file in the database's folder."""
    pytest.importorskip("optuna")
    from neurofuzzy.experiments.tuning.study import _study_lock

    (tmp_path / "db").mkdir()
    with _study_lock(f"sqlite:///{tmp_path / 'db' / 't.db'}", name):
        locks = [p for p in tmp_path.rglob("*") if p.is_file()]
    assert len(locks) == 1 and locks[0].parent == tmp_path / "db" and locks[0].name.startswith("t.db.")


KILL_AT_FIRST_CHECKPOINT = """
import os, runpy, signal, sys
import neurofuzzy.app.checkpoint as ck

real = ck.atomic_write

def dying(path, write):
    if path.name == "checkpoint.pt":  # the run's first checkpoint, before a byte of it is written
        os.kill(os.getpid(), signal.SIGKILL)
    return real(path, write)

ck.atomic_write = dying
sys.argv = ["train", *sys.argv[1:]]
runpy.run_module("train", run_name="__main__", alter_sys=True)
"""


@pytest.mark.slow
def test_a_run_sigkilled_before_its_first_checkpoint_is_restarted_by_out(tmp_path, capsys):
    """A real SIGKILL just before the first checkpoint (its first history part already written): --resume
    says nothing was learned, and --out of the same directory runs it from the start."""
    import signal
    import subprocess
    import sys
    from pathlib import Path

    from tests.waiting import HANG_GUARD_S

    out = tmp_path / "r"
    proc = subprocess.run([sys.executable, "-c", KILL_AT_FIRST_CHECKPOINT, *CLI, "--out", str(out)],
                          cwd=Path(__file__).resolve().parent.parent, capture_output=True, text=True,
                          timeout=HANG_GUARD_S)  # a hang guard only
    assert proc.returncode == -signal.SIGKILL, proc.stderr
    assert part_path(out, 0).exists() and not (out / CHECKPOINT_NAME).exists() and (out / LOCK_NAME).exists()
    code = train_main(["--resume", str(out), "--no-progress"])
    one_error_line(capsys, code, "stopped before its first checkpoint")
    assert train_main([*CLI, "--out", str(out)]) == 0
    assert load_checkpoint(out)["done"] and read_history(out)["t"].shape[0] == 9
