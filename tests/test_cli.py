"""End to end: ``python -m train`` and ``python -m eval`` in a subprocess, the files they write,
SIGINT + ``--resume``, and one-line errors for bad input."""
import json
import signal
import subprocess
import sys
from pathlib import Path

import pytest
import torch

from neurofuzzy.checkpoint import CHECKPOINT_NAME
from neurofuzzy.cli import eval_main, train_main
from neurofuzzy.config import ExperimentConfig

ROOT = Path(__file__).resolve().parent.parent
PNG = b"\x89PNG\r\n\x1a\n"
SHORT = ["--config", "quick", "--set", "periods=0.03", "--set", "engine=eager", "--no-progress"]


def python(*args, **kwargs):
    return subprocess.run([sys.executable, *args], cwd=ROOT, capture_output=True, text=True, timeout=240, **kwargs)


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


def test_train_writes_checkpoint_config_events_and_figures(trained):
    run_dir, proc = trained
    assert run_dir.name.startswith("quick__0__")  # runs/<experiment>__<seed>__<time>
    assert str(run_dir / CHECKPOINT_NAME) in proc.stdout and "tensorboard --logdir" in proc.stdout
    ckpt = torch.load(run_dir / CHECKPOINT_NAME, weights_only=True)
    assert ckpt["done"] and ckpt["version"] and "implication.theta_c" in ckpt["controller"]
    assert ExperimentConfig.from_dict(ckpt["config"]).periods == 0.03
    assert ExperimentConfig.from_dict(json.loads((run_dir / "config.json").read_text())).to_dict() == ckpt["config"]
    for name in ("fig4.png", "learning.png"):
        assert (run_dir / name).read_bytes()[:8] == PNG
    tags = events(run_dir).Tags()
    assert "track/fuzzy_rho_0.5/e_joint1" in tags["scalars"] and "figures/fig4" in tags["images"]


def test_eval_writes_metrics_table_figures_and_events(trained, tmp_path):
    run_dir, _ = trained
    readme = tmp_path / "README.md"
    readme.write_text("# x\n<!-- results:start -->\nold numbers\n<!-- results:end -->\ntail\n")
    out = tmp_path / "eval"
    proc = python("-m", "eval", "--quick", "--scenarios", "paper,unseen", "--checkpoint", str(run_dir),
                  "--set", "periods=0.02", "--set", "engine=eager", "--out", str(out), "--update-readme", str(readme))
    assert proc.returncode == 0, proc.stderr

    def no_nan(token):
        raise AssertionError(f"non-strict JSON constant {token}")

    metrics = json.loads((out / "metrics.json").read_text(), parse_constant=no_nan)
    assert set(metrics) == {"paper", "unseen"}
    for scenario, res in metrics.items():
        assert res["config"]["periods"] == 0.02
        for label, row in res["metrics"].items():
            rms = row["rms_last_period"]  # (B, n): per joint, over the last period
            assert len(rms[0]) == 2 and all(v is None or v >= 0 for v in rms[0]), (scenario, label)
    assert {"trained, adaptation frozen", "trained, adaptation on"} <= set(metrics["unseen"]["metrics"])
    assert "PD (no model)" in metrics["paper"]["metrics"]
    table = (out / "results.md").read_text()
    assert "**paper**" in table and "| controller |" in table
    for name in ("fig4_paper.png", "learning_paper.png", "learning_unseen.png"):
        assert (out / name).read_bytes()[:8] == PNG
    tags = events(out / "tb").Tags()
    assert "eval/paper/PD/rms_last_period_joint1" in tags["scalars"] and "eval/paper/fig4" in tags["images"]
    text = readme.read_text()
    assert "old numbers" not in text and "**unseen**" in text and text.endswith("<!-- results:end -->\ntail\n")


def test_sigint_then_resume_equals_uninterrupted(tmp_path):
    from neurofuzzy.config import apply_overrides, load_config
    from neurofuzzy.training import train

    overrides = ["periods=0.06", "engine=eager"]
    args = ["-m", "train", "--config", "quick", "--no-progress", "--chunk-steps", "40", *overrides]
    proc = subprocess.Popen([sys.executable, *args, "--out", str(tmp_path / "cut")], cwd=ROOT, text=True,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    first = proc.stdout.readline()  # printed once the signal handlers are in place
    assert first.startswith("run directory:"), first + proc.stderr.read()
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=240)
    assert proc.returncode == 130, err
    assert "--resume" in err and "Traceback" not in err
    cut = torch.load(tmp_path / "cut" / CHECKPOINT_NAME, weights_only=True)
    assert not cut["done"] and 0 < cut["plant"]["step"] < 480
    resumed = python("-m", "train", "--resume", str(tmp_path / "cut"), "--no-progress")
    assert resumed.returncode == 0, resumed.stderr
    train(apply_overrides(load_config("quick"), overrides), run_dir=tmp_path / "full", figures=False)
    a = torch.load(tmp_path / "full" / CHECKPOINT_NAME, weights_only=True)
    b = torch.load(tmp_path / "cut" / CHECKPOINT_NAME, weights_only=True)
    assert b["done"] and a["history"].keys() == b["history"].keys()
    for key in a["history"]:
        assert torch.equal(a["history"][key], b["history"][key]), key
    for key in a["controller"]:
        assert torch.equal(a["controller"][key], b["controller"][key]), key
    assert torch.equal(a["plant"]["q"], b["plant"]["q"]) and a["plant"]["t"] == b["plant"]["t"]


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


@pytest.mark.parametrize("main, argv, needle", [
    (train_main, ["--set", "nosuch=1"], "nosuch"),
    (train_main, ["periods=-1"], "periods"),
    (train_main, ["--set", "robot=scara"], "robot"),
    (train_main, ["--set", "rhos=[0.5"], "rhos"),
    (train_main, ["--config", "no_such_preset"], "no_such_preset"),
    (train_main, ["--resume", "{tmp}/missing"], "no checkpoint"),
    (train_main, ["--resume", "corrupt"], "cannot read checkpoint"),
    (train_main, ["--config", "quick", "--runs-dir", "not_a_dir"], "Not a directory"),
    (train_main, ["--bogus-flag"], "bogus"),
    (eval_main, ["--checkpoint", "corrupt"], "cannot read checkpoint"),
    (eval_main, ["--scenarios", "nope", "--out", "{tmp}/e"], "nope"),
    (eval_main, ["--set", "batch=0", "--out", "{tmp}/e"], "batch"),
    (eval_main, ["--scenarios", "paper", "--out", "not_a_dir"], "Not a directory"),
])
def test_bad_input_is_one_line_error_and_nonzero_exit(tmp_path, capsys, main, argv, needle):
    special = {"corrupt": _corrupt, "not_a_dir": _not_a_dir}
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


class _nothing:
    def __enter__(self):
        return None

    def __exit__(self, *exc):
        return False


def test_console_scripts_are_installed():
    bin_dir = Path(sys.executable).parent
    for name, entry in (("neurofuzzy-train", "train_main"), ("neurofuzzy-eval", "eval_main")):
        script = bin_dir / name
        if not script.exists():
            pytest.skip(f"{name} not installed (pip install -e .)")
        assert "neurofuzzy.cli" in script.read_text() and entry in script.read_text()
