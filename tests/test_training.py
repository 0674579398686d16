"""The training loop: interrupted + resumed = uninterrupted (bitwise, float64), signals, logs,
run directories, history parts on disk and bounded memory."""
import os
import signal

import pytest
import torch

from neurofuzzy.experiments import scenarios as ex
from neurofuzzy.app import tb
from neurofuzzy.app import history as hist_io
from neurofuzzy.app.checkpoint import CHECKPOINT_NAME, load_checkpoint
from neurofuzzy.experiments.config import apply_overrides, load_config
from neurofuzzy.errors import ConfigError
from neurofuzzy.app.train import resume_config, train

# 320 control steps (0.32 s) in chunks of 80; the eager engine keeps the test time predictable.
SHORT = ["periods=0.04", "checkpoint_every=0.01", "engine=eager"]


def short_cfg(*extra):
    return apply_overrides(load_config("quick"), SHORT + list(extra))


@pytest.fixture(scope="module")
def uninterrupted(tmp_path_factory):
    return train(short_cfg(), run_dir=tmp_path_factory.mktemp("full"))


def assert_same_run(a, b):
    ha, hb = a.load_history(), b.load_history()
    assert ha.keys() == hb.keys()
    for key in ha:
        assert torch.equal(ha[key], hb[key]), key
    sa, sb = a.controller.state_dict(), b.controller.state_dict()
    assert sa.keys() == sb.keys()
    for key in sa:
        assert torch.equal(sa[key], sb[key]), key
    pa, pb = load_checkpoint(a.checkpoint)["plant"], load_checkpoint(b.checkpoint)["plant"]
    assert torch.equal(pa["q"], pb["q"]) and torch.equal(pa["qd"], pb["qd"]) and pa["t"] == pb["t"]


def test_uninterrupted_run_records_everything(uninterrupted):
    r = uninterrupted
    assert r.done and r.interrupted is None and r.steps_done == r.total_steps == 320
    T = r.total_steps // r.cfg.record_every
    B = 2 * r.cfg.batch
    h = r.load_history()
    assert h["e"].shape == (T, B, 2) and h["t"].shape == (T,)
    assert h["e"].dtype == torch.float64
    for name in ("in_dead_zone", "projecting", "s_norm", "theta_norm"):
        assert h[f"diag/{name}"].shape == (T, B)
    assert not r.diverged.any() and (r.diverged_step == -1).all()
    from neurofuzzy.sim.metrics import last_period_rms

    torch.testing.assert_close(r.last_period_rms, last_period_rms(h["e"], h["t"], 8.0), rtol=1e-12, atol=0)
    assert (r.run_dir / "fig4.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert (r.run_dir / "learning.png").is_file() and (r.run_dir / "config.json").is_file()
    ckpt = load_checkpoint(r.checkpoint)
    assert ckpt["done"] and ckpt["plant"]["step"] == 320 and ckpt["config"] == r.cfg.to_dict()
    # One history part per checkpoint interval (0.01 periods = 80 steps): 4 parts of 8 rows.
    assert ckpt["history"] == {"parts": 4, "rows": T}
    assert sorted(p.name for p in (r.run_dir / "history").iterdir()) == [f"part-{i:06d}.pt" for i in range(4)]


def test_interrupted_and_resumed_equals_uninterrupted(uninterrupted, tmp_path):
    part = train(short_cfg(), run_dir=tmp_path, max_chunks=2)
    assert part.interrupted == 0 and part.steps_done == 160 and not part.done
    assert load_checkpoint(tmp_path)["plant"]["step"] == 160
    # Resume with another chunk size: the result does not depend on where the run was cut.
    rest = train(resume=tmp_path, chunk_steps=40)
    assert rest.done and rest.steps_done == 320
    assert_same_run(uninterrupted, rest)


def test_sigint_stops_at_the_end_of_the_chunk_with_a_checkpoint(uninterrupted, tmp_path, monkeypatch):
    real_run, calls = ex.run, []

    def run_then_interrupt(*args, **kwargs):
        calls.append(1)
        out = real_run(*args, **kwargs)
        if len(calls) == 1:
            os.kill(os.getpid(), signal.SIGINT)  # the handler only sets a flag
        return out

    monkeypatch.setattr(ex, "run", run_then_interrupt)
    before = signal.getsignal(signal.SIGINT)  # SIG_IGN under CI's non-interactive shell
    part = train(short_cfg(), run_dir=tmp_path)
    assert part.interrupted == signal.SIGINT and part.steps_done == 80 and len(calls) == 1
    assert signal.getsignal(signal.SIGINT) is before  # handler restored
    monkeypatch.setattr(ex, "run", real_run)
    assert_same_run(uninterrupted, train(resume=tmp_path))


def test_resume_may_extend_periods_but_not_change_what_was_learned(uninterrupted):
    saved = uninterrupted.cfg.to_dict()
    assert resume_config(saved, {"periods": 0.08}).periods == 0.08
    with pytest.raises(ConfigError, match="cannot change when resuming"):
        resume_config(saved, {"rhos": [0.3]})


def test_tensorboard_events_are_readable(uninterrupted):
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    acc = EventAccumulator(str(uninterrupted.run_dir), size_guidance={"scalars": 0})
    acc.Reload()
    tags = acc.Tags()
    for variant in ("fuzzy_rho_0.01", "fuzzy_rho_0.5"):
        for tag in (f"track/{variant}/e_joint1", f"track/{variant}/u_joint2", f"adapt/{variant}/V",
                    f"adapt/{variant}/dead_zone_fraction", f"adapt/{variant}/projection_fraction",
                    f"adapt/{variant}/theta_norm_theta_c", f"adapt/{variant}/theta_norm_omega"):
            assert tag in tags["scalars"], tag
        for block in ("theta_c", "alpha", "omega"):
            assert f"params/{variant}/{block}" in tags["histograms"]
    assert "figures/fig4" in tags["images"]
    assert "hparams/settings/text_summary" in tags["tensors"]
    steps = [e.step for e in acc.Scalars("track/fuzzy_rho_0.5/e_joint1")]
    assert steps == sorted(steps) and steps[0] == 0 and steps[-1] < 320
    e_logged = acc.Scalars("track/fuzzy_rho_0.5/e_joint1")[0].value
    assert e_logged == pytest.approx(float(uninterrupted.load_history()["e"][0, 1, 0]), rel=1e-6)


def test_lyapunov_tracking_is_half_e_P_e():
    g = torch.Generator().manual_seed(0)
    e, ed = torch.randn(5, 3, 2, generator=g, dtype=torch.float64), torch.randn(5, 3, 2, generator=g,
                                                                                 dtype=torch.float64)
    A = torch.randn(3, 2, 2, 2, generator=g, dtype=torch.float64)
    P = A @ A.transpose(-1, -2)
    V = tb.lyapunov_tracking(e, ed, P)
    x = torch.stack([e, ed], -1)
    expected = torch.zeros(5, 3, dtype=torch.float64)
    for t in range(5):
        for b in range(3):
            for i in range(2):
                expected[t, b] += 0.5 * x[t, b, i] @ P[b, i] @ x[t, b, i]
    torch.testing.assert_close(V, expected)
    assert (V >= 0).all()


def test_period_rms_is_logged_per_completed_period(tmp_path):
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    w = tb.open_writer(tmp_path)
    rms = torch.tensor([[[1.0, 2.0], [3.0, 4.0]], [[0.5, 0.25], [0.5, 0.75]]])  # (P, B, n)
    tb.log_period_rms(w, {"a": slice(0, 1), "b": slice(1, 2)}, rms, [8000, 16000])
    w.close()
    acc = EventAccumulator(str(tmp_path))
    acc.Reload()
    pts = [(s.step, s.value) for s in acc.Scalars("track/b/rms_period_joint2")]
    assert pts == [(8000, 4.0), (16000, 0.75)]


def test_a_run_directory_is_never_reused(uninterrupted, tmp_path):
    """A run into an existing, non-empty run directory is refused before anything in it changes; a resume
    continues in its own directory only."""
    before = {p.name: p.read_bytes() for p in uninterrupted.run_dir.iterdir() if p.is_file()}
    with pytest.raises(ConfigError, match="already exists and is not empty.*--resume"):
        train(short_cfg("periods=0.01"), run_dir=uninterrupted.run_dir)
    assert {p.name: p.read_bytes() for p in uninterrupted.run_dir.iterdir() if p.is_file()} == before
    with pytest.raises(ConfigError, match="continues in its own directory"):
        train(resume=uninterrupted.run_dir, run_dir=tmp_path / "elsewhere")
    assert not (tmp_path / "elsewhere").exists()


@pytest.mark.parametrize("extra, match", [
    (["infeasible_rho=raise"], "infeasible"),  # raised while building, after the folder existed before
    (["device=cuda"], "cuda"),
])
def test_errors_while_building_leave_no_directory(tmp_path, extra, match):
    """An error while building the run (before its first checkpoint) leaves no directory behind, not even
    one holding only config.json."""
    if "device=cuda" in extra and torch.cuda.is_available():
        pytest.skip("CUDA is present here")
    with pytest.raises(ValueError, match=match):  # ConfigError, InfeasibleAttenuationError: ValueErrors
        train(short_cfg(*extra), runs_dir=tmp_path / "runs")
    with pytest.raises(ValueError, match=match):
        train(short_cfg(*extra), run_dir=tmp_path / "out")
    assert not (tmp_path / "runs").exists() and not (tmp_path / "out").exists()


def test_a_failure_before_the_first_checkpoint_removes_the_new_directory(tmp_path, monkeypatch):
    def full_disk(*args, **kwargs):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(hist_io, "write_part", full_disk)
    with pytest.raises(OSError):
        train(short_cfg(), run_dir=tmp_path / "new", figures=False)
    assert not (tmp_path / "new").exists()


@pytest.mark.parametrize("kwargs", [{"chunk_steps": 0}, {"chunk_steps": -5}, {"chunk_steps": 2.5},
                                    {"max_chunks": -1}])
def test_chunk_sizes_must_be_positive_integers(tmp_path, kwargs):
    """chunk_steps and max_chunks that are not positive integers are refused, and no directory is made."""
    with pytest.raises(ConfigError, match="must be an integer"):
        train(short_cfg(), run_dir=tmp_path / "r", **kwargs)
    assert not (tmp_path / "r").exists()


def test_divergence_is_reported_per_robot_with_global_step_and_reason(tmp_path):
    """Divergence is recorded per robot with its global control step and reason, also across chunks and a resume."""
    from neurofuzzy.sim.simulation import Divergence

    r = train(short_cfg("q0=[1e6,0]", "periods=0.02"), run_dir=tmp_path / "r", chunk_steps=40, figures=False)
    assert r.done and r.diverged.all()
    assert (r.diverged_step == 0).all() and (r.diverged_reason == int(Divergence.STATE_LIMIT)).all()
    # A robot that diverges in a later chunk gets the global step, and a resume keeps what was found.
    part = train(short_cfg("q0=[1e6,0]", "periods=0.02"), run_dir=tmp_path / "p", chunk_steps=40, max_chunks=1,
                 figures=False)
    rest = train(resume=tmp_path / "p")
    assert torch.equal(rest.diverged_step, r.diverged_step) and torch.equal(rest.diverged_reason, r.diverged_reason)
    assert part.diverged.all()


@pytest.mark.slow
def test_memory_and_checkpoint_stay_flat_as_the_history_grows(tmp_path):
    """Peak RSS and the checkpoint's size stay flat while the history on disk grows with the run's length
    (the history is written in parts, never held whole in memory or in the checkpoint)."""
    import subprocess
    import sys
    from pathlib import Path

    root = Path(__file__).resolve().parent.parent

    def peak_rss_mib(periods: float, out: Path) -> float:
        with open(tmp_path / "stderr.txt", "wb") as err:
            proc = subprocess.Popen(
                [sys.executable, "-m", "train", "--config", "quick", "--no-progress", "--out", str(out),
                 "--set", f"periods={periods}", "--set", "batch=32", "--set", "record_every=1",
                 "--set", "checkpoint_every=0.125"], cwd=root, stdout=subprocess.DEVNULL, stderr=err)
            _, status, usage = os.wait4(proc.pid, 0)  # this child's own peak RSS
            proc.returncode = os.waitstatus_to_exitcode(status)
        assert proc.returncode == 0, (tmp_path / "stderr.txt").read_text()
        return usage.ru_maxrss / 1024  # KiB on Linux

    # The numba kernels of these runs, compiled (or loaded) in this process first: the runs then load them
    # from numba's disk cache instead of compiling them again while a test worker compiles the same ones.
    train(apply_overrides(load_config("quick"), ["periods=0.001", "batch=32", "record_every=1"]),
          run_dir=tmp_path / "warm", figures=False)
    # The first period settles the allocator's and matplotlib's caches; from then on RSS stays flat.
    short, long = peak_rss_mib(1.0, tmp_path / "short"), peak_rss_mib(3.0, tmp_path / "long")
    history_mib = lambda d: sum(p.stat().st_size for p in (d / "history").iterdir()) / 2**20  # noqa: E731
    grown = history_mib(tmp_path / "long") - history_mib(tmp_path / "short")
    assert grown > 40  # the long run wrote 3x the rows ...
    assert long - short < 0.25 * grown, (short, long, grown)  # ... but its peak RSS did not follow
    size = lambda d: (d / CHECKPOINT_NAME).stat().st_size  # noqa: E731
    assert abs(size(tmp_path / "long") - size(tmp_path / "short")) < 4096
