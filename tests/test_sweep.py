"""Sweeps (neurofuzzy.sim.sweep, neurofuzzy.sim.sweep_ray): a sharded run is the unsharded run, bit for bit.

The Ray tests share one local Ray of 2 workers (``ray.init(num_cpus=2)``, module scope) and
skip where Ray is not installed; the in-process tests and the no-Ray test always run.
"""
from __future__ import annotations

import copy
import dataclasses
import json
import logging
import os
import signal
import subprocess
import sys

import pytest
import torch

from neurofuzzy import AdaptiveFuzzyController
from neurofuzzy.app import cli
from neurofuzzy.experiments import scenarios as ex
from neurofuzzy.errors import ConfigError
from neurofuzzy.sim.sweep import InProcess, Job, Sweep, SweepError, split, using
from neurofuzzy.app.train import train
from tests.sampling import spread
from tests.waiting import HANG_GUARD_S

T_END = 0.2  # s: 200 control steps


def _cfg(dtype="float64", batch=5, **kw):
    return ex.scenario_config("montecarlo", {"batch": batch, "periods": T_END / ex.PERIOD, "dtype": dtype, **kw})


def _fuzzy_job(dtype="float64", batch=5, events=(), **kw) -> Job:
    """The Monte Carlo scenario's fuzzy run (2 variants × ``batch`` sampled robots) as a Job."""
    cfg = _cfg(dtype, batch, **kw)
    setup = ex.build_setup(cfg)
    B = 2 * cfg.batch
    controller = ex.build_fuzzy(setup, ex.paper_variants(cfg, ablation=True))
    return _job(setup, controller, B, events)


def _bank_job(dtype="float64", batch=3) -> Job:
    """Every baseline (PD, computed torque with both models, Slotine–Li) on the sampled robots."""
    setup = ex.build_setup(_cfg(dtype, batch))
    bank = ex.build_baselines(setup)
    return _job(setup, bank, batch * len(bank.labels), ())


def _job(setup, controller, B, events) -> Job:
    cfg = setup.cfg
    q0, qd0 = setup.initial_state(B)
    options = dict(t_end=setup.t_end, dt=cfg.dt, control_period=cfg.control_period, integrator=cfg.integrator,
                   record_every=cfg.record_every, events=list(setup.events) + list(events),
                   engine=cfg.engine if isinstance(controller, AdaptiveFuzzyController) else "eager")
    return Job(ex._tile_robot(setup.robot, B), controller, setup.trajectory, q0, qd0, options)


def _unsharded(job: Job):
    """A fresh copy of ``job`` run in one plain simulate call; returns (result, job after the run)."""
    job = copy.deepcopy(job)
    return Sweep().run([job])[0], job


def assert_same_result(a, b):
    for f in dataclasses.fields(a):
        x, y = getattr(a, f.name), getattr(b, f.name)
        if f.name == "diagnostics":
            assert x.keys() == y.keys()
            for k in x:
                assert torch.equal(x[k], y[k]), f"diagnostics[{k}] differs"
        elif isinstance(x, torch.Tensor):
            assert x.dtype == y.dtype and torch.equal(x, y), f"{f.name} differs"
        else:
            assert x == y, f.name


def assert_same_modules(a: torch.nn.Module, b: torch.nn.Module):
    sa, sb = a.state_dict(), b.state_dict()
    assert sa.keys() == sb.keys()
    for k in sa:
        assert torch.equal(sa[k], sb[k]), f"{k} differs"


class Reversed(InProcess):
    """Runs the shards last to first: the merge must not depend on completion order."""

    def run(self, fn, tasks, report=None):
        out = super().run(fn, tasks[::-1], None if report is None else (lambda i, k: report(len(tasks) - 1 - i, k)))
        return out[::-1]


# ------------------------------------------------------------------------------ splitting
@pytest.mark.parametrize("B, kw, sizes", [
    (10, {}, [10]), (10, {"shards": 3}, [4, 3, 3]), (10, {"shard_size": 4}, [4, 3, 3]),
    (2, {"shards": 5}, [1, 1]), (7, {"shard_size": 1}, [1] * 7),
])
def test_split_covers_the_batch_in_order(B, kw, sizes):
    ranges = split(B, **kw)
    assert [b - a for a, b in ranges] == sizes
    assert ranges[0][0] == 0 and ranges[-1][1] == B
    assert all(r[1] == s[0] for r, s in zip(ranges, ranges[1:]))


@pytest.mark.parametrize("kw", [{"shards": 0}, {"shard_size": 0}, {"shards": 2, "shard_size": 2}])
def test_split_rejects_bad_sizes(kw):
    with pytest.raises(ConfigError):
        split(4, **kw)


# ------------------------------------------------------------------------------ in process
@pytest.mark.parametrize("dtype", ["float64", "float32"])
def test_sharded_equals_unsharded_in_process(dtype):
    """Shard sizes 1, 2 (= n), 3 and 7 of B = 10, run last shard first; the payload event changes the
    sampled robots mid run. Records, final states, adapted θ and the robots' masses are bitwise equal."""
    proto = _fuzzy_job(dtype, events=[(0.1, lambda r: r.set_parameters(masses=r.masses * 1.5))])
    ref, ref_job = _unsharded(proto)
    assert ref.n_steps == 200 and not bool(ref.diverged.any())
    for sweep in (Sweep(shard_size=1), Sweep(shards=5), Sweep(Reversed(), shard_size=3), Sweep(shard_size=7)):
        job = copy.deepcopy(proto)
        assert len(sweep.plan([job])) > 1
        res = sweep.run([job])[0]
        assert_same_result(ref, res)
        assert_same_modules(ref_job.controller, job.controller)
        assert_same_modules(ref_job.robot, job.robot)


def test_a_shared_plant_changed_by_an_event_is_written_back():
    """The payload scenario on one unbatched robot (no sampled uncertainty): every shard applies the
    payload to its copy, and the job's robot gets it too."""
    cfg = ex.scenario_config("payload", {"periods": T_END / ex.PERIOD, "payload_time": 0.1, "uncertainty": 0.0})
    setup = ex.build_setup(cfg)
    assert setup.robot.batch_shape == ()
    controller = ex.build_fuzzy(setup, ex.paper_variants(cfg, ablation=True), 1)  # one element per variant
    proto = _job(setup, controller, 2, ())
    ref, ref_job = _unsharded(proto)
    job = copy.deepcopy(proto)
    assert_same_result(ref, Sweep(shards=2).run([job])[0])
    assert torch.equal(job.robot.masses, ref_job.robot.masses)
    assert not torch.equal(job.robot.masses, proto.robot.masses)  # the payload did happen


def test_torch_engine_jobs_are_not_split_unless_asked():
    """The baselines run on the eager loop, whose batched matmuls round differently for another batch
    size: they stay one shard (bitwise equal); exact=False splits them (equal to rounding)."""
    proto = _bank_job()
    assert len(Sweep(shard_size=2).plan([proto])) == 1
    ref, ref_job = _unsharded(proto)
    job = copy.deepcopy(proto)
    assert_same_result(ref, Sweep(shard_size=2).run([job])[0])
    job = copy.deepcopy(proto)
    sweep = Sweep(shard_size=5, exact=False)
    assert len(sweep.plan([job])) == 3
    res = sweep.run([job])[0]
    for name in ("q", "qd", "u", "q_final"):
        torch.testing.assert_close(getattr(res, name), getattr(ref, name), rtol=1e-9, atol=1e-9)
    slotine = ref_job.controller.labels.index("Slotine–Li adaptive")
    a_hat = job.controller.members[slotine].a_hat
    assert not torch.equal(a_hat, proto.controller.members[slotine].a_hat)  # adapted, and written back
    torch.testing.assert_close(a_hat, ref_job.controller.members[slotine].a_hat, rtol=1e-9, atol=1e-9)


def _fail_if_holds(mass: float):
    """An event that raises in any shard whose robots include the one with this m2."""
    def event(robot):
        if bool((robot.masses[:, 1] == mass).any()):
            raise RuntimeError("injected failure")
    return event


def test_failing_shard_is_reported_and_the_others_are_kept():
    proto = _fuzzy_job()
    proto.robot.masses[6, 1] *= 1.01  # the plant is tiled over the two variants: make robot 6 unique
    bad = float(proto.robot.masses[6, 1])
    job = copy.deepcopy(proto)
    job.options["events"] = [(0.1, _fail_if_holds(bad))]
    sweep = Sweep(shards=3)  # elements 0-3, 4-6, 7-9
    with pytest.raises(SweepError) as info:
        sweep.run([job])
    err = info.value
    assert [(f.shard.start, f.shard.stop) for f in err.failures] == [(4, 7)]
    assert "elements 4-6 of 10" in str(err) and "injected failure" in str(err)
    assert sorted((s.start, s.stop) for s in err.done) == [(0, 4), (7, 10)]
    assert torch.equal(job.controller.implication.theta_c, proto.controller.implication.theta_c)  # untouched
    job.options["events"] = [(0.1, _fail_if_holds(-1.0))]  # fixed: only the failed shard runs again
    res = sweep.run([job], done=err.done)[0]
    ref, ref_job = _unsharded(proto)
    assert_same_result(ref, res)
    assert_same_modules(ref_job.controller, job.controller)


def test_progress_reaches_the_end_in_order():
    calls = []
    Sweep(shards=3).run([_fuzzy_job(batch=3)], progress=lambda k, total, info: calls.append((k, total, info)))
    ks = [k for k, _, _ in calls]
    assert ks == sorted(ks) and ks[-1] == 200 and all(total == 200 for _, total, _ in calls)
    assert calls[-1][2]["shards_done"] == calls[-1][2]["shards"] == 3


def test_using_shards_experiments_run():
    cfg = _cfg(batch=3)
    setup = ex.build_setup(cfg)
    variants = ex.paper_variants(cfg, ablation=True)
    a, b = ex.build_fuzzy(setup, variants), ex.build_fuzzy(setup, variants)
    ref = ex.run(setup, a, B=6)
    with using(Sweep(shards=4)):
        res = ex.run(setup, b, B=6)
    assert_same_result(ref, res)
    assert_same_modules(a, b)


def test_train_with_a_sweep_is_the_same_run(tmp_path):
    cfg = _cfg(batch=3)
    a = train(cfg, run_dir=tmp_path / "a", chunk_steps=60, figures=False)
    b = train(cfg, run_dir=tmp_path / "b", chunk_steps=60, figures=False, sweep=Sweep(shards=4))
    assert a.steps_done == b.steps_done == 200
    ha, hb = a.load_history(), b.load_history()
    assert ha.keys() == hb.keys()
    for key in ha:
        assert torch.equal(ha[key], hb[key]), key
    assert_same_modules(a.controller, b.controller)
    assert list((tmp_path / "b").glob("events.out.tfevents.*"))  # TensorBoard, written on the driver


@pytest.mark.slow
def test_the_default_path_never_imports_ray():
    code = ("import sys\nfrom neurofuzzy.app import cli\nfrom neurofuzzy.sim import sweep, sweep_ray\n"
            "from neurofuzzy.experiments import scenarios as ex\n"
            "assert cli._eval_parser().parse_args(['--quick']).ray is None\n"
            "assert sweep_ray.sweep_for(None) is None\n"
            "with sweep_ray.open_sweep(None) as s:\n    assert s is None\n"
            "cfg = ex.scenario_config('montecarlo', {'batch': 2, 'periods': 0.01})\n"
            "with sweep.using(sweep.Sweep(shards=2)):\n    ex.scenario_montecarlo(cfg, {})\n"
            "assert 'ray' not in sys.modules, 'ray was imported'\n")
    subprocess.run([sys.executable, "-c", code], check=True, timeout=HANG_GUARD_S)  # the timeout guards a hang only


def test_without_ray_the_option_says_what_to_install(monkeypatch, tmp_path, capsys):
    monkeypatch.setitem(sys.modules, "ray", None)  # import ray now fails, as where it is not installed
    code = cli.eval_main(["--quick", "--scenarios", "montecarlo", "--ray", "local:2", "--out", str(tmp_path)])
    err = capsys.readouterr().err
    assert code == 2
    assert err.count("\n") == 1 and "needs Ray" in err and 'pip install -e ".[distributed]"' in err


@pytest.mark.parametrize("spec", ["local:0", "local:x", "env", "periods=2"])
def test_bad_ray_specs_are_one_line_errors(spec, monkeypatch):
    from neurofuzzy.sim.sweep_ray import parse_spec

    monkeypatch.delenv("RAY_ADDRESS", raising=False)
    with pytest.raises(ConfigError):
        parse_spec(spec)


def _tuned_bank_job(dtype="float64", k=2, engine="numba") -> Job:
    """The tuned presets' baseline bank (as the evaluation builds it: ``k`` robots per member, Slotine–Li
    included) on the Monte Carlo scenario's sampled robots, 20 control steps."""
    from neurofuzzy.control.baselines import ControllerBank
    from neurofuzzy.experiments.tuning import load_preset, preset_names

    setup = ex.build_setup(_cfg(dtype, k, periods=0.02 / ex.PERIOD, engine=engine))
    presets = [p for p in map(load_preset, preset_names()) if p.controller != "fuzzy"]
    bank = ControllerBank({p.label: p.controller_for(setup, k) for p in presets}, [k] * len(presets))
    job = _job(setup, bank, k * len(presets), ())
    job.options["engine"] = engine
    return job


def assert_every_shard_count_matches(proto: Job, sweep_for) -> None:
    """Every shard count 1 … B + 3 of ``proto`` through ``sweep_for(count)`` gives the unsharded run bit for bit."""
    ref, ref_job = _unsharded(proto)
    for count in range(1, proto.B + 4):  # one-element shards and shards that cut every member included
        job = copy.deepcopy(proto)
        assert_same_result(ref, sweep_for(count).run([job])[0])
        assert_same_modules(ref_job.controller, job.controller)


def test_a_tuned_bank_can_be_cut_at_every_shard_boundary():
    """For every shard count 1 … B + 3 the sharded tuned bank (numba, float64) is the unsharded run bit for
    bit, its members' adapted state included: a boundary may fall inside any member."""
    proto = _tuned_bank_job()
    assert "Slotine–Li adaptive (tuned)" in proto.controller.labels
    assert len(Sweep(shards=proto.B).plan([proto])) == proto.B  # numba: really split
    assert_every_shard_count_matches(proto, lambda count: Sweep(shards=count))


# ------------------------------------------------------------------------------ on Ray
@pytest.fixture(scope="module")
def ray_session():
    ray = pytest.importorskip("ray")
    import ray.cloudpickle

    ray.cloudpickle.register_pickle_by_value(sys.modules[__name__])  # the workers cannot import this file
    # address="local": a new Ray of our own, never a cluster found through RAY_ADDRESS or /tmp/ray
    ray.init(address="local", num_cpus=2, include_dashboard=False, logging_level=logging.WARNING)
    yield ray
    ray.shutdown()


@pytest.fixture
def ray_backend(ray_session):
    from neurofuzzy.sim.sweep_ray import RayBackend

    backend = RayBackend("local:2", max_retries=1)
    assert backend.workers == 2 and not backend.owner  # joins the session above
    return backend


@pytest.mark.slow
def test_ray_sharded_equals_unsharded(ray_backend):
    """Two jobs in one call (float64 and float32 fuzzy runs, 2 and 3 shards) and the baseline bank."""
    protos = [_fuzzy_job("float64"), _fuzzy_job("float32", batch=4), _bank_job()]
    refs = [_unsharded(p) for p in protos]
    jobs = copy.deepcopy(protos)
    calls = []
    sweep = Sweep(ray_backend)
    assert [len([s for s in sweep.plan(jobs) if s.job == j]) for j in range(3)] == [2, 2, 1]
    results = sweep.run(jobs, progress=lambda k, total, info: calls.append((k, total)))
    for (ref, ref_job), res, job in zip(refs, results, jobs):
        assert_same_result(ref, res)
        assert_same_modules(ref_job.controller, job.controller)
        assert_same_modules(ref_job.robot, job.robot)
    assert calls == sorted(calls) and calls[-1] == (200 * sum(job.B for job in jobs),) * 2  # robot-steps
    results = Sweep(ray_backend, shards=3).run(copy.deepcopy(protos[:1]))
    assert_same_result(refs[0][0], results[0])


def _kill_once(marker: str):
    """An event that kills the worker process running it, the first time only (over all processes)."""
    def event(robot):
        try:
            fd = os.open(marker, os.O_CREAT | os.O_EXCL | os.O_WRONLY)
        except FileExistsError:
            return
        os.close(fd)
        os.kill(os.getpid(), signal.SIGKILL)
    return event


@pytest.mark.slow
def test_ray_killed_worker_is_retried_and_the_result_is_the_same(ray_backend, tmp_path):
    marker = str(tmp_path / "killed")
    proto = _fuzzy_job(events=[(0.1, _kill_once(marker))])
    open(marker, "w").close()  # the reference run in this process must not kill it
    ref, ref_job = _unsharded(proto)
    os.unlink(marker)
    job = copy.deepcopy(proto)
    res = Sweep(ray_backend).run([job])[0]
    assert os.path.exists(marker)  # a worker was killed mid-shard (at t = 0.1 s of 0.2 s)
    assert_same_result(ref, res)
    assert_same_modules(ref_job.controller, job.controller)


def _kill_if_holds(mass: float):
    def event(robot):
        if bool((robot.masses[:, 1] == mass).any()):
            os.kill(os.getpid(), signal.SIGKILL)
    return event


@pytest.mark.slow
def test_ray_shard_that_keeps_failing_is_reported_and_the_others_kept(ray_backend):
    proto = _fuzzy_job()
    proto.robot.masses[2, 1] *= 1.01  # the plant is tiled over the two variants: make robot 2 unique
    job = copy.deepcopy(proto)
    job.options["events"] = [(0.1, _kill_if_holds(float(proto.robot.masses[2, 1])))]
    sweep = Sweep(ray_backend)  # elements 0-4 and 5-9
    with pytest.raises(SweepError) as info:
        sweep.run([job])
    err = info.value
    assert [(f.shard.start, f.shard.stop, f.tries) for f in err.failures] == [(0, 5, 2)]
    assert "elements 0-4 of 10" in str(err) and "worker died" in str(err)
    assert [(s.start, s.stop) for s in err.done] == [(5, 10)]
    job.options["events"] = []
    res = sweep.run([job], done=err.done)[0]
    ref, _ = _unsharded(proto)
    assert_same_result(ref, res)


@pytest.mark.slow
def test_ray_eval_cli_writes_the_same_metrics(ray_session, tmp_path, capsys):
    """``python -m eval --quick --scenarios montecarlo --ray local:2 --out DIR`` against the same without --ray."""
    base = ["--quick", "--scenarios", "montecarlo", "--out"]
    assert cli.eval_main(base + [str(tmp_path / "plain")]) == 0
    assert cli.eval_main(base + [str(tmp_path / "ray"), "--ray", "local:2"]) == 0
    capsys.readouterr()
    plain = (tmp_path / "plain" / "metrics.json").read_text()
    assert json.loads(plain)["montecarlo"]["metrics"]
    assert (tmp_path / "ray" / "metrics.json").read_text() == plain


@pytest.mark.slow
def test_ray_train_is_the_same_run(ray_backend, tmp_path):
    """``python -m train --config montecarlo --ray …``: every chunk sharded, the run bit for bit the same."""
    cfg = _cfg(batch=3)
    a = train(cfg, run_dir=tmp_path / "a", chunk_steps=100, figures=False)
    b = train(cfg, run_dir=tmp_path / "b", chunk_steps=100, figures=False, sweep=Sweep(ray_backend))
    ha, hb = a.load_history(), b.load_history()
    assert ha.keys() == hb.keys() and ha
    for key in ha:
        assert torch.equal(ha[key], hb[key]), key
    assert_same_modules(a.controller, b.controller)


@pytest.mark.slow
def test_a_tuned_bank_on_ray_matches_at_every_shard_boundary(ray_backend):
    """The same on Ray: every shard count 1 … B + 3 over the tuned bank gives the unsharded run bit for bit."""
    assert_every_shard_count_matches(_tuned_bank_job(), lambda count: Sweep(ray_backend, shards=count))


# ------------------------------------------------------------------------------ every scenario, every shard count
SHARDING_PERIODS = 0.004  # 32 control steps: the property is about the split, not the horizon


class _Recording(Sweep):
    """The unsharded sweep, noting every job's batch size and whether it may be split."""

    def __init__(self):
        super().__init__()
        self.jobs: list[tuple[int, bool]] = []

    def plan(self, jobs):
        from neurofuzzy.sim.sweep import element_exact

        self.jobs += [(job.B, element_exact(job)) for job in jobs]
        return super().plan(jobs)


def _quick_metrics(name: str, out, sweep: Sweep, monkeypatch) -> str:
    """``metrics.json`` of ``python -m eval --quick --scenarios NAME`` (figures left out), run through ``sweep``."""
    from neurofuzzy.app import evaluate as app_eval

    monkeypatch.setattr(app_eval, "_figures", lambda *args: [])  # PNGs are drawn from these metrics
    report = app_eval.evaluate_to(out, [name], {"periods": SHARDING_PERIODS}, quick=True, sweep=sweep)
    return report.metrics.read_text()


def _quick_scenarios() -> list[str]:
    """Every scenario but ``mujoco``: its plant is MuJoCo's, stepped one control step at a time, never
    through a sweep."""
    return [n for n in ex.SCENARIOS if n != "mujoco"]


@pytest.mark.slow
@pytest.mark.parametrize("name", _quick_scenarios())
def test_every_shard_count_gives_the_same_quick_evaluation(name, tmp_path, monkeypatch):
    """For every shard count 1 … (elements + 3) (a spread-out subset unless ``NEUROFUZZY_TEST_EXHAUSTIVE=1``:
    ``tests/sampling.py``), the quick evaluation of each scenario (the fuzzy variants,
    the baseline bank and, where the scenario has them, the tuned presets' bank) writes the same
    metrics.json as the unsharded run, byte for byte: one-element shards and shards that cut a bank
    between or inside its members included."""
    recording = _Recording()
    ref = _quick_metrics(name, tmp_path / "ref", recording, monkeypatch)
    split_jobs = [B for B, exact in recording.jobs if exact and B > 1]
    assert split_jobs, f"no job of {name} can be split: {recording.jobs}"
    for count in spread(list(range(1, max(B for B, _ in recording.jobs) + 4))):
        assert _quick_metrics(name, tmp_path / f"{count}", Sweep(shards=count), monkeypatch) == ref, count


@pytest.mark.slow
def test_ray_eval_cli_at_two_workers_writes_the_same_quick_metrics(tmp_path):
    """``python -m eval --quick --scenarios montecarlo --ray local:2`` end to end (its own Ray, started by the
    command) writes the same metrics.json as the command without ``--ray``."""
    pytest.importorskip("ray")
    base = [sys.executable, "-m", "eval", "--quick", "--scenarios", "montecarlo", "--set",
            f"periods={SHARDING_PERIODS}", "--out"]
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    for out, extra in (("plain", []), ("ray", ["--ray", "local:2"])):
        proc = subprocess.run([*base, str(tmp_path / out), *extra], cwd=root, capture_output=True, text=True,
                              timeout=HANG_GUARD_S)  # the timeout guards a hang only
        assert proc.returncode == 0, proc.stderr
    assert (tmp_path / "ray" / "metrics.json").read_text() == (tmp_path / "plain" / "metrics.json").read_text()
