"""The training loop: interrupted + resumed = uninterrupted (bitwise, float64), signals, logs."""
import os
import signal

import pytest
import torch

from neurofuzzy import experiments as ex
from neurofuzzy import tb
from neurofuzzy.checkpoint import load_checkpoint
from neurofuzzy.config import apply_overrides, load_config
from neurofuzzy.errors import ConfigError
from neurofuzzy.training import resume_config, train

# 320 control steps (0.32 s) in chunks of 80; the eager engine keeps the test time predictable.
SHORT = ["periods=0.04", "checkpoint_every=0.01", "engine=eager"]


def short_cfg(*extra):
    return apply_overrides(load_config("quick"), SHORT + list(extra))


@pytest.fixture(scope="module")
def uninterrupted(tmp_path_factory):
    return train(short_cfg(), run_dir=tmp_path_factory.mktemp("full"))


def assert_same_run(a, b):
    assert a.history.keys() == b.history.keys()
    for key in a.history:
        assert torch.equal(a.history[key], b.history[key]), key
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
    assert r.history["e"].shape == (T, B, 2) and r.history["t"].shape == (T,)
    assert r.history["e"].dtype == torch.float64
    for name in ("in_dead_zone", "projecting", "s_norm", "theta_norm"):
        assert r.history[f"diag/{name}"].shape == (T, B)
    assert (r.run_dir / "fig4.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert (r.run_dir / "learning.png").is_file() and (r.run_dir / "config.json").is_file()
    ckpt = torch.load(r.checkpoint, weights_only=True)
    assert ckpt["done"] and ckpt["plant"]["step"] == 320 and ckpt["config"] == r.cfg.to_dict()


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
    assert e_logged == pytest.approx(float(uninterrupted.history["e"][0, 1, 0]), rel=1e-6)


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
