"""The benchmark scripts: bad arguments are refused with one line and exit code 2 (no traceback),
and what their outputs hold."""
import json
import subprocess
import sys
from pathlib import Path

import pytest

from tests.waiting import HANG_GUARD_S

pytestmark = pytest.mark.slow  # each case starts a benchmark script in a subprocess

SCRIPT = Path(__file__).resolve().parents[1] / "benchmarks" / "throughput.py"


def assert_refused_in_one_line(script, args, what):
    """``script args`` exits 2 with one ``error:`` line that names ``what``, and no traceback."""
    proc = subprocess.run([sys.executable, str(script), *args], capture_output=True, text=True,
                          timeout=HANG_GUARD_S)  # a hang guard only
    assert proc.returncode == 2
    errors = [ln for ln in proc.stderr.splitlines() if "error:" in ln]
    assert len(errors) == 1 and what in errors[0] and "Traceback" not in proc.stderr


@pytest.mark.parametrize("args, what", [(["--batches", "0"], "--batches"), (["--steps", "-5"], "--steps"),
                                        (["--seconds", "nan"], "--seconds"), (["--engines", "jit"], "--engines"),
                                        (["--stats-cost", "--law-cost"], "--law-cost")])
def test_bad_benchmark_arguments_are_one_line_and_exit_2(args, what):
    assert_refused_in_one_line(SCRIPT, args, what)


@pytest.mark.parametrize("args, what", [(["--commit", "no-such-revision-xyz"], "no-such-revision-xyz"),
                                        (["--commit", "HEAD", "--rounds", "0"], "--rounds")])
def test_commit_comparison_refuses_a_bad_revision_or_round_count_in_one_line(args, what):
    assert_refused_in_one_line(SCRIPT.parent / "against_commit.py", args, what)


def test_the_commit_comparison_of_control_step_latency_reports_both_sides_and_dtypes():
    """``against_commit.py --latency`` against this very commit: one JSON line with each side's
    best median and 99th percentile per dtype (positive, the percentile not below the median)."""
    proc = subprocess.run([sys.executable, str(SCRIPT.parent / "against_commit.py"), "--commit", "HEAD", "--latency",
                           "--rounds", "1", "--json"], capture_output=True, text=True, timeout=HANG_GUARD_S)
    assert proc.returncode == 0, proc.stderr
    best = json.loads(proc.stdout.strip().splitlines()[-1])["control_step"]
    for side in ("ours", "theirs"):
        assert set(best[side]) == {"float32", "float64"}
        for v in best[side].values():
            assert 0 < v["median_us"] <= v["p99_us"]


@pytest.mark.parametrize("args, what", [(["--robots", "0"], "--robots"), (["--rounds", "0"], "--rounds")])
def test_the_pass_cost_benchmark_refuses_non_positive_counts_in_one_line(args, what):
    assert_refused_in_one_line(SCRIPT.parent / "pass_cost.py", args, what)


def test_the_reference_kernel_runs_the_engines_problem_to_1e_9_in_q_float64():
    """``benchmarks/reference_kernel.py``, configured from the package's robot, controller and
    trajectory, follows ``simulate(..., engine="numba", record=("q", "e"))`` to 1e-9 relative in
    q (and e) over 200 control steps of the throughput benchmark's problem, for two seeds; its
    own copy of θ ends where the controller's does."""
    import numpy as np
    import torch

    sys.path.insert(0, str(SCRIPT.parent))
    import reference_kernel as ref
    from throughput import build

    from neurofuzzy import simulate

    steps = 200
    for seed in (0, 1):
        robot, ctrl, traj, q0, qd0 = build(2, 2, torch.float64, "cpu", seed=seed)
        p = ref.problem_from(robot, ctrl, traj, q0, qd0)
        rec = ref.run(p, steps)
        with torch.no_grad():
            res = simulate(robot, ctrl, traj, q0, qd0, t_end=steps * 1e-3, engine="numba", record=("q", "e"))
        q, e = res.q.numpy(), res.e.numpy()  # (T, B, n)
        scale = np.abs(q).max()
        assert np.abs(rec[:, 0].transpose(1, 0, 2) - q).max() <= 1e-9 * scale
        assert np.abs(rec[:, 1].transpose(1, 0, 2) - e).max() <= 1e-9 * scale
        theta = ctrl.numba_spec().arrays["theta_c"].detach().numpy()
        assert np.abs(p.thc - theta).max() <= 1e-9 * np.abs(theta).max()


@pytest.mark.parametrize("args, what", [(["--robots", "0"], "--robots"), (["--rounds", "0"], "--rounds"),
                                        (["--seconds", "inf"], "--seconds")])
def test_the_stage_cost_benchmark_refuses_non_positive_settings_in_one_line(args, what):
    assert_refused_in_one_line(SCRIPT.parent / "stage_cost.py", args, what)
