"""End to end: ``python -m train`` and ``python -m eval`` in a subprocess, the files they write,
SIGINT + ``--resume``, exit codes, and one-line errors for bad input."""
import json
import signal
import subprocess
import sys
from pathlib import Path

import pytest
import torch

from tests.waiting import HANG_GUARD_S, wait_until

from neurofuzzy.app.checkpoint import CHECKPOINT_NAME, CheckpointError, load_checkpoint
from neurofuzzy.app.cli import EXIT_DIVERGED, divergence_lines, eval_main, train_main
from neurofuzzy.experiments.config import ExperimentConfig

ROOT = Path(__file__).resolve().parent.parent
PNG = b"\x89PNG\r\n\x1a\n"
SHORT = ["--config", "quick", "--set", "periods=0.03", "--set", "engine=eager", "--no-progress"]


def python(*args, **kwargs):
    """``python args`` in the checkout, run to its end (the timeout is a hang guard only)."""
    return subprocess.run([sys.executable, *args], cwd=ROOT, capture_output=True, text=True, timeout=HANG_GUARD_S,
                          **kwargs)


def run_dir_of(stdout: str) -> Path:
    return Path(next(line for line in stdout.splitlines() if line.startswith("run directory:")).split(": ", 1)[1]
                .split(" (")[0])


def events(path: Path):
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    acc = EventAccumulator(str(path), size_guidance={"scalars": 0})
    acc.Reload()
    return acc


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    runs = tmp_path_factory.mktemp("runs")
    proc = python("-m", "train", *SHORT, "--runs-dir", str(runs))
    assert proc.returncode == 0, proc.stderr
    return run_dir_of(proc.stdout), proc


@pytest.mark.slow
def test_train_writes_checkpoint_config_events_and_figures(trained):
    run_dir, proc = trained
    assert run_dir.name.startswith("quick__0__")  # runs/<experiment>__<seed>__<time>
    assert str(run_dir / CHECKPOINT_NAME) in proc.stdout and "tensorboard --logdir" in proc.stdout
    ckpt = load_checkpoint(run_dir)
    assert ckpt["done"] and ckpt["version"] and "implication.theta_c" in ckpt["controller"]
    assert ExperimentConfig.from_dict(ckpt["config"]).periods == 0.03
    assert ExperimentConfig.from_dict(json.loads((run_dir / "config.json").read_text())).to_dict() == ckpt["config"]
    for name in ("fig4.png", "learning.png"):
        assert (run_dir / name).read_bytes()[:8] == PNG
    tags = events(run_dir).Tags()
    assert "track/fuzzy_rho_0.5/e_joint1" in tags["scalars"] and "figures/fig4" in tags["images"]


EVAL = ["--quick", "--scenarios", "paper,unseen", "--set", "periods=0.02", "--set", "engine=eager"]


@pytest.mark.slow
def test_eval_writes_metrics_table_figures_and_events(trained, tmp_path, capsys):
    run_dir, _ = trained
    # The same evaluation in this process first: its numba kernels (the baselines' and the fuzzy
    # entries', the "auto" engine) are then in numba's disk cache, and the subprocess loads them instead
    # of compiling them again while a test worker compiles the same ones.
    eval_main([*EVAL, "--checkpoint", str(run_dir), "--out", str(tmp_path / "warm")])
    capsys.readouterr()
    readme = tmp_path / "README.md"
    readme.write_text("# x\n<!-- results:start -->\nold numbers\n<!-- results:end -->\ntail\n")
    out = tmp_path / "eval"
    proc = python("-m", "eval", *EVAL, "--checkpoint", str(run_dir), "--out", str(out), "--update-readme", str(readme))
    assert proc.returncode == 0, proc.stderr

    def no_nan(token):
        raise AssertionError(f"non-strict JSON constant {token}")

    metrics = json.loads((out / "metrics.json").read_text(), parse_constant=no_nan)
    assert set(metrics) == {"paper", "unseen"}
    for scenario, res in metrics.items():
        assert res["config"]["periods"] == 0.02
        for label, row in res["metrics"].items():
            rms = row["rms_last_period"]  # (S, n): per seed and joint, over the last period
            assert len(rms[0]) == 2 and all(v is None or v >= 0 for v in rms[0]), (scenario, label)
            # every entry records its seed count, and every interval says how many seeds it is over
            assert row["seeds"] == len(rms) == len(row["seed_list"]) == len(row["diverged"]), (scenario, label)
            assert all(iv["seeds"] == row["seeds"] and iv["lo"] <= iv["median"] <= iv["hi"]
                       for iv in row["summary"]["rms_last_period"]), (scenario, label)
            assert len(row["curve"]["median"]) > 1  # --quick still draws a curve, not one point
    assert {"trained, adaptation frozen", "trained, adaptation on"} <= set(metrics["unseen"]["metrics"])
    assert "PD (no model)" in metrics["paper"]["metrics"]
    table = (out / "results.md").read_text()
    assert "**paper**" in table and "| controller |" in table
    assert metrics["paper"]["metrics"]["fuzzy ρ=0.5"]["seeds"] == 4  # --quick: 4 seeds per entry
    pd = metrics["paper"]["metrics"]["PD (no model)"]  # no seed changes a baseline on the paper's one plant
    assert pd["seeds"] == 1 and pd["deterministic"] and "| PD (no model) | 1 run |" in table
    for name in ("fig4_paper.png", "learning_paper.png", "learning_unseen.png", "boxes_paper.png"):
        assert (out / name).read_bytes()[:8] == PNG
    tags = events(out / "tb").Tags()
    assert "eval/paper/PD/rms_last_period_joint1" in tags["scalars"] and "eval/paper/fig4" in tags["images"]
    text = readme.read_text()
    assert "old numbers" not in text and "**unseen**" in text and text.endswith("<!-- results:end -->\ntail\n")


def wait_for_checkpoint(path: Path, proc, at_least: int = 1) -> dict:
    """Wait until ``path`` holds a checkpoint at control step >= ``at_least`` (a condition, not a delay);
    fail if ``proc`` ends first."""
    def reached():
        try:
            ckpt = load_checkpoint(path)
        except CheckpointError:
            return None  # not written yet (the writes are atomic, so never half-written)
        return ckpt if ckpt["plant"]["step"] >= at_least else None

    return wait_until(reached, proc, f"a checkpoint at step >= {at_least}", poll_s=0.01)


@pytest.mark.slow
def test_sigint_then_resume_equals_uninterrupted(tmp_path):
    """SIGINT after the first checkpoint (step > 0) stops the run with exit 130 and a --resume hint, and
    the resumed run ends bit for bit as the uninterrupted one. The signal waits for that checkpoint
    on disk (the first line of output can come before any chunk has run)."""
    from neurofuzzy.experiments.config import apply_overrides, load_config
    from neurofuzzy.app.train import train

    overrides = ["periods=0.25", "engine=eager", "checkpoint_every=0.005"]  # 2000 steps, a checkpoint per 40
    args = ["-m", "train", "--config", "quick", "--no-progress", "--chunk-steps", "40", *overrides]
    proc = subprocess.Popen([sys.executable, *args, "--out", str(tmp_path / "cut")], cwd=ROOT, text=True,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    try:
        wait_for_checkpoint(tmp_path / "cut", proc)
    finally:
        proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=HANG_GUARD_S)  # waits for the exit; the timeout guards a hang only
    assert proc.returncode == 130, err
    assert "--resume" in err and "Traceback" not in err
    cut = load_checkpoint(tmp_path / "cut")
    assert not cut["done"] and 0 < cut["plant"]["step"] < 2000
    resumed = python("-m", "train", "--resume", str(tmp_path / "cut"), "--no-progress")
    assert resumed.returncode == 0, resumed.stderr
    full = train(apply_overrides(load_config("quick"), overrides), run_dir=tmp_path / "full", figures=False)
    a, b = load_checkpoint(tmp_path / "full"), load_checkpoint(tmp_path / "cut")
    assert b["done"]
    ha, hb = full.load_history(), load_history(tmp_path / "cut")
    assert ha.keys() == hb.keys()
    for key in ha:
        assert torch.equal(ha[key], hb[key]), key
    for key in a["controller"]:
        assert torch.equal(a["controller"][key], b["controller"][key]), key
    assert torch.equal(a["plant"]["q"], b["plant"]["q"]) and a["plant"]["t"] == b["plant"]["t"]


def load_history(run_dir):
    from neurofuzzy.app.history import read_history

    return read_history(run_dir)


@pytest.mark.slow
def test_divergence_is_a_summary_line_and_exit_3(tmp_path):
    """Every robot frozen at step 0 (q0 = [1e6, 0]) is one "diverged:" line per variant and exit 3, not "complete"
    with exit 0."""
    proc = python("-m", "train", *SHORT, "--set", "q0=[1e6,0]", "--out", str(tmp_path / "r"))
    assert proc.returncode == EXIT_DIVERGED == 3, proc.stderr
    lines = [line for line in proc.stdout.splitlines() if line.startswith("diverged:")]
    assert len(lines) == 2  # one per variant
    assert all("1 of 1 robots" in line and "control step 0" in line and "state limit" in line for line in lines)
    assert "every robot diverged" in proc.stdout and "complete:" in proc.stdout
    assert load_checkpoint(tmp_path / "r")["done"] and (tmp_path / "r" / "fig4.png").is_file()


def test_divergence_lines_count_per_variant_and_keep_the_others():
    from types import SimpleNamespace

    from neurofuzzy.experiments.config import ExperimentConfig

    r = SimpleNamespace(cfg=ExperimentConfig(batch=3), groups={"a": slice(0, 3), "b": slice(3, 6)},
                        diverged=torch.tensor([False, True, True, False, False, False]),
                        diverged_step=torch.tensor([-1, 120, 4000, -1, -1, -1]),
                        diverged_reason=torch.tensor([0, 3, 1, 0, 0, 0]))
    (line,) = divergence_lines(r)
    assert line.startswith("diverged: 2 of 3 robots of a at control steps 120 to 4000 (t = 0.120 to 4.000 s)")
    assert "non-finite state (1)" in line and "non-finite torque (singular gain D) (1)" in line


@pytest.mark.slow
@pytest.mark.parametrize("launch", ["runpy.run_module('train', run_name='__main__', alter_sys=True)",
                                    "from neurofuzzy.app import entry; sys.exit(entry.train())",
                                    "from neurofuzzy.app import entry; sys.exit(entry.eval())",
                                    "from neurofuzzy.app import entry; sys.exit(entry.tune())"],
                         ids=["python -m train", "neurofuzzy-train", "neurofuzzy-eval", "neurofuzzy-tune"])
def test_ctrl_c_during_imports_is_one_line_and_exit_130(tmp_path, launch):
    """A KeyboardInterrupt while torch is imported is the one line "interrupted" and exit 130, no traceback,
    from ``python -m train`` and from each console script (what pyproject's [project.scripts] name, which
    call neurofuzzy.app.entry). The interrupt is delivered where a real Ctrl-C lands: inside the import of torch."""
    hook = ("import sys, runpy\n"
            "class Interrupt:\n"
            "    def find_spec(self, name, path=None, target=None):\n"
            "        if name == 'torch': raise KeyboardInterrupt\n"
            "sys.meta_path.insert(0, Interrupt())\n"
            "sys.argv = ['train', '--help']\n"
            f"{launch}\n")
    proc = python("-c", hook)
    assert proc.returncode == 130 and "Traceback" not in proc.stderr
    assert proc.stderr.strip() == "interrupted"


@pytest.mark.slow
def test_bad_input_in_a_subprocess_is_one_line_and_exit_2(tmp_path):
    proc = python("-m", "train", "--set", "no_such_key=1")
    assert proc.returncode == 2 and proc.stdout == ""
    assert proc.stderr.count("\n") == 1 and proc.stderr.startswith("error:") and "no_such_key" in proc.stderr


def _corrupt(tmp_path):
    (tmp_path / CHECKPOINT_NAME).write_bytes(b"garbage")
    return str(tmp_path)


def _not_a_dir(tmp_path):
    (tmp_path / "file").write_text("")
    return str(tmp_path / "file" / "runs")


@pytest.mark.slow  # in-process, but on the run the `trained` fixture makes in a subprocess
@pytest.mark.parametrize("main, argv, needle", [
    (train_main, ["--set", "nosuch=1"], "nosuch"),
    (train_main, ["periods=-1"], "periods"),
    (train_main, ["--set", "robot=scara"], "robot"),
    (train_main, ["--set", "rhos=[0.5"], "rhos"),
    (train_main, ["--config", "no_such_preset"], "no_such_preset"),
    (train_main, ["--resume", "{tmp}/missing"], "no checkpoint"),
    (train_main, ["--resume", "corrupt"], "not a neurofuzzy data file"),
    (train_main, ["--resume", "run", "--config", "physical"], "cannot go with --config"),  # case 5
    (train_main, ["--resume", "run", "--out", "{tmp}/other"], "cannot go with --out"),
    (train_main, ["--resume", "run", "--set", "rhos=[0.3]"], "cannot change when resuming"),
    (train_main, ["--config", "quick", "--out", "run"], "never reused"),  # case 1
    (train_main, ["--config", "quick", "--chunk-steps", "0", "--out", "{tmp}/n"], "chunk_steps"),  # case 10
    (train_main, ["--config", "quick", "--chunk-steps", "-5", "--out", "{tmp}/n"], "chunk_steps"),
    (train_main, ["--config", "quick", "--runs-dir", "not_a_dir"], "Not a directory"),
    (train_main, ["--bogus-flag"], "bogus"),
    (eval_main, ["--checkpoint", "corrupt"], "not a neurofuzzy data file"),
    (eval_main, ["--scenarios", "nope", "--out", "{tmp}/e"], "nope"),
    (eval_main, ["--set", "batch=0", "--out", "{tmp}/e"], "batch"),
    (eval_main, ["--perturb", "2", "--out", "{tmp}/e"], "--perturb"),
    (eval_main, ["--scenarios", "paper", "--out", "not_a_dir"], "Not a directory"),
])
def test_bad_input_is_one_line_error_and_nonzero_exit(tmp_path, capsys, trained, main, argv, needle):
    special = {"corrupt": _corrupt, "not_a_dir": _not_a_dir, "run": lambda _: str(trained[0])}
    before = {p.name: p.stat().st_mtime_ns for p in trained[0].iterdir()}
    argv = [special[a](tmp_path) if a in special else a.format(tmp=tmp_path) for a in argv]
    with pytest.raises(SystemExit) if "--bogus-flag" in argv else _nothing() as exit_info:
        code = main(argv)
    if exit_info is not None:
        code = exit_info.value.code
    err = capsys.readouterr().err
    assert code == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error:") and needle in lines[0], err
    assert "Traceback" not in err
    assert {p.name: p.stat().st_mtime_ns for p in trained[0].iterdir()} == before  # the run is untouched
    assert not (tmp_path / "n").exists() and not (tmp_path / "other").exists()


class _nothing:
    def __enter__(self):
        return None

    def __exit__(self, *exc):
        return False


def test_console_scripts_are_installed():
    bin_dir = Path(sys.executable).parent
    for name, entry in (("neurofuzzy-train", "train"), ("neurofuzzy-eval", "eval"), ("neurofuzzy-tune", "tune")):
        script = bin_dir / name
        if not script.exists():
            pytest.skip(f"{name} not installed (pip install -e .)")
        assert f"from neurofuzzy.app.entry import {entry}" in script.read_text()


def test_eval_without_mujoco_skips_that_scenario_by_default_with_a_note(tmp_path, capsys, monkeypatch):
    """The default scenario list drops ``mujoco`` (with a note) where the package is missing; named, it is kept."""
    import importlib.util

    import neurofuzzy.app.evaluate as evaluation

    seen = []

    def stop(out, names, *args, **kwargs):
        seen.append(list(names))
        raise ValueError("stopped before running")

    real_find_spec = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec", lambda name, *a: None if name == "mujoco" else
                        real_find_spec(name, *a))
    monkeypatch.setattr(evaluation, "evaluate_to", stop)
    assert eval_main(["--out", str(tmp_path / "e")]) == 2
    assert "skipping scenario mujoco" in capsys.readouterr().err
    assert eval_main(["--scenarios", "mujoco", "--out", str(tmp_path / "e")]) == 2
    from neurofuzzy.experiments.scenarios import SCENARIOS

    assert seen == [[n for n in SCENARIOS if n != "mujoco"], ["mujoco"]]
