"""The tuner: per-element parameters are separate runs side by side, the objective by hand, SQLite
studies resume, the same seed gives the same trials, the range check widens a binding bound, the
preset is chosen on the validation robots, presets and trial records round-trip, the CLI's errors."""
import json
import math

import pytest
import torch

optuna = pytest.importorskip("optuna")

from neurofuzzy.control.baselines import SlotineLiController  # noqa: E402
from neurofuzzy.control.controller import AdaptiveFuzzyController  # noqa: E402
from neurofuzzy.errors import ConfigError  # noqa: E402
from neurofuzzy.experiments.scenarios import PERIOD, _tile_robot, run  # noqa: E402
from neurofuzzy.sim.metrics import last_period_rms  # noqa: E402
from neurofuzzy.sim.simulation import engine_for, simulate  # noqa: E402
from neurofuzzy.experiments.tuning import (PEAK_LIMIT, TORQUE_WEIGHT, build_batch, evaluate_batch, load_preset,  # noqa: E402
                               preset_names, space_ranges, training_setup)
from neurofuzzy.app import tune as tune_cli  # noqa: E402
from neurofuzzy.experiments.tuning import study as tune_study  # noqa: E402
from neurofuzzy.experiments.tuning.objective import CHUNK_STEPS, DIVERGED_PENALTY, _scores  # noqa: E402
from neurofuzzy.experiments.tuning import ranges as tune_ranges  # noqa: E402
from neurofuzzy.experiments.tuning import tuner as tune_tuner  # noqa: E402
from neurofuzzy.experiments.tuning.objective import TrialScores  # noqa: E402
from neurofuzzy.experiments.tuning.presets import save_preset, save_trials  # noqa: E402
from neurofuzzy.experiments.tuning.spaces import Param, gamma_star  # noqa: E402
from neurofuzzy.experiments.tuning.study import StudySettings, run_study  # noqa: E402
from neurofuzzy.experiments.tuning.tuner import TRIAL_KEYS, choose, preset_data, trial_records, tune_controller  # noqa: E402

TINY = 0.01  # periods: 80 control steps


def _params(name, setup, factors):
    """Parameter sets at the geometric centre of the space times each factor."""
    return [{p.name: math.sqrt(p.low * p.high) * f for p in space_ranges(name)} for f in factors]


@pytest.mark.parametrize("name", ["pid", "slotine_li", "fuzzy"])
def test_per_element_parameters_are_separate_runs_side_by_side(name):
    """Trial t of a batch is the run of trial t alone (float64, numba: bit for bit), record and objective."""
    setup = training_setup(robots=2, periods=TINY)
    sets = _params(name, setup, (0.5, 2.0))
    batch = build_batch(name, setup, sets, 2)
    both = run(setup, batch, B=4, engine="numba")
    for t, ps in enumerate(sets):
        alone = run(setup, build_batch(name, setup, [ps], 2), B=2, engine="numba")
        for field in ("e", "u"):
            assert torch.equal(getattr(both, field)[:, 2 * t:2 * t + 2], getattr(alone, field))
    assert not torch.equal(both.u[:, :2], both.u[:, 2:])  # the two trials differ
    scores = evaluate_batch(setup, build_batch(name, setup, sets, 2), 2, 2, engine="numba")
    for t, ps in enumerate(sets):
        one = evaluate_batch(setup, build_batch(name, setup, [ps], 2), 1, 2, engine="numba")
        assert scores.value[t] == one.value[0]
    if name == "fuzzy":  # each trial's error gains and ρ = rho_factor γ*(k_p, k_v) in its own elements
        for t, ps in enumerate(sets):
            assert batch.implication.gains[2 * t, 0, 0].tolist() == pytest.approx([ps["kp"], ps["kv"]])
            rho = ps["rho_factor"] * gamma_star(ps["kp"], ps["kv"], setup.cfg.q_weight)
            assert float(batch.rho[2 * t]) == pytest.approx(rho, rel=1e-12)
    if name == "slotine_li":  # Γ = γ diag(|a_nom|)²: six different entries per element
        assert batch.gamma.shape == (4, 6) and len(set(batch.gamma[0].tolist())) == 6


def test_per_element_d0_runs_on_numba_and_matches_eager():
    setup = training_setup(robots=1, periods=TINY)
    c = build_batch("fuzzy", setup, _params("fuzzy", setup, (0.5, 2.0)), 1)
    assert isinstance(c.d0, torch.Tensor) and c.d0.shape == (2,)
    q0, qd0 = setup.initial_state(2)
    plant = _tile_robot(setup.robot, 2)  # the one training robot under both trials
    assert engine_for(plant, c, setup.trajectory, q0, qd0, t_end=0.01).name == "numba"
    kw = dict(t_end=0.04, adapt=True)  # 40 control steps (eager is slow)
    fast = simulate(plant, build_batch("fuzzy", setup, _params("fuzzy", setup, (0.5, 2.0)), 1), setup.trajectory,
                    q0, qd0, engine="numba", **kw)
    ref = simulate(plant, c, setup.trajectory, q0, qd0, engine="eager", **kw)
    assert torch.allclose(fast.u, ref.u, rtol=1e-9, atol=1e-9)


def test_per_element_shapes_are_checked():
    setup = training_setup(robots=1, periods=TINY)
    with pytest.raises(ValueError, match="batch_shape"):
        SlotineLiController(setup.nominal, batch_shape=(3,), lam=torch.ones(2))
    with pytest.raises(ValueError, match="d0"):
        AdaptiveFuzzyController(2, batch_shape=(3,), d0=torch.ones(2))
    with pytest.raises(ConfigError, match="missing"):
        build_batch("pd", setup, [{"kp": 1.0}], 1)


def test_objective_matches_a_hand_computation():
    """1.25 periods (several chunks, a last-period window inside the run) against one simulate call."""
    setup = training_setup(robots=2, periods=1.25)
    ps = [{"kp": 800.0, "kv": 120.0}]
    got = evaluate_batch(setup, build_batch("pd", setup, ps, 2), 1, 2)
    n_steps = round(1.25 * PERIOD / setup.cfg.control_period)
    assert n_steps > 4 * CHUNK_STEPS
    res = simulate(setup.robot, build_batch("pd", setup, ps, 2), setup.trajectory, *setup.initial_state(2),
                   t_end=1.25 * PERIOD, record_every=1)
    assert res.u.shape[0] == n_steps and not res.diverged.any()
    E = last_period_rms(res.e, res.t, PERIOD).mean(-1)  # (R,)
    U = res.u.pow(2).mean(0).sqrt().mean(-1)  # whole-run RMS torque by hand, every step recorded
    peak = float(res.u.abs().max())
    J = float((E + TORQUE_WEIGHT * U).mean()) + (DIVERGED_PENALTY * (1 + math.log10(peak / PEAK_LIMIT))
                                                 if peak > PEAK_LIMIT else 0.0)
    assert float(got.value[0]) == pytest.approx(J, rel=1e-12)
    assert float(got.e_last[0]) == pytest.approx(float(E.mean()), rel=1e-12)
    assert float(got.peak[0]) == pytest.approx(peak, rel=1e-15)


def test_penalties_for_divergence_and_peak_torque():
    """Two trials of two robots: a diverged robot costs P; a peak over the limit adds P (1 + log10(peak/U_max))."""
    e_sq = torch.tensor([[4.0, 16.0], [1.0, 1.0], [9.0, 9.0], [0.0, 4.0]])  # sums over 4 steps: RMS 1, 2 / .5 ...
    u_sq = torch.full((4, 2), 4.0 * 100.0**2)  # RMS 100 N m
    peak = torch.tensor([10.0, 20.0, 10 * PEAK_LIMIT, 5.0])
    diverged = torch.tensor([False, True, False, False])
    s = _scores(e_sq, 4, u_sq, 4, peak, diverged, 2, 2)
    E = [(1.0 + 2.0) / 2, (1.5 + 1.5) / 2, (0.0 + 1.0) / 2]
    w = TORQUE_WEIGHT * 100.0
    assert float(s.value[0]) == pytest.approx(((E[0] + w) + DIVERGED_PENALTY) / 2)
    assert float(s.value[1]) == pytest.approx(((E[1] + w) + (E[2] + w)) / 2 + DIVERGED_PENALTY * 2.0)
    assert s.diverged.tolist() == [1, 0] and float(s.e_last[0]) == pytest.approx(E[0])


def _settings(**kw):
    return StudySettings("pd", robots=1, periods=0.005, batch=kw.pop("batch", 2), **kw)


def test_study_resumes_from_sqlite_and_refuses_other_settings(tmp_path, monkeypatch):
    url = f"sqlite:///{tmp_path / 'sub' / 'tune.db'}"
    first = run_study(_settings(), 2, storage=url, name="s")
    kept = [t.params for t in first.trials]
    # a batch interrupted by Ctrl-C is told failed; the finished trials stay in the file
    real = tune_study.evaluate_batch
    monkeypatch.setattr(tune_study, "evaluate_batch", lambda *a, **k: (_ for _ in ()).throw(KeyboardInterrupt))
    with pytest.raises(KeyboardInterrupt):
        run_study(_settings(), 4, storage=url, name="s")
    monkeypatch.setattr(tune_study, "evaluate_batch", real)
    again = run_study(_settings(), 4, storage=url, name="s")
    done = again.get_trials(states=(optuna.trial.TrialState.COMPLETE,))
    assert len(done) == 4 and [t.params for t in done[:2]] == kept
    assert len(again.get_trials(states=(optuna.trial.TrialState.FAIL,))) == 2
    with pytest.raises(ConfigError, match="other settings|other"):
        run_study(_settings(batch=3), 5, storage=url, name="s")


def test_same_seed_same_trials():
    """Past TPE's 10 random start-up trials, in batches: the same sampler seed gives the same trials."""
    def trials(seed):
        study = run_study(_settings(batch=6, sampler_seed=seed), 12)
        return [t.params for t in study.trials]

    a = trials(0)
    assert a == trials(0) and a != trials(1)


@pytest.mark.parametrize("cut", ["between batches", "inside a batch"])
def test_an_interrupted_and_resumed_tpe_study_draws_the_trials_of_an_unbroken_one(tmp_path, monkeypatch, cut):
    """Each batch's sampler is seeded from (sampler seed, finished trials): a study stopped after
    its first batch, or by Ctrl-C inside its second, and then resumed, finishes with the same
    trials as one run straight through (past TPE's 10 random start-up trials)."""
    settings = _settings(batch=6)
    unbroken = [t.params for t in run_study(settings, 18).get_trials(states=(optuna.trial.TrialState.COMPLETE,))]
    url = f"sqlite:///{tmp_path / 'tune.db'}"
    run_study(settings, 6, storage=url, name="s")
    if cut == "inside a batch":
        real = tune_study.evaluate_batch
        monkeypatch.setattr(tune_study, "evaluate_batch", lambda *a, **k: (_ for _ in ()).throw(KeyboardInterrupt))
        with pytest.raises(KeyboardInterrupt):
            run_study(settings, 18, storage=url, name="s")
        monkeypatch.setattr(tune_study, "evaluate_batch", real)
    resumed = run_study(settings, 18, storage=url, name="s")
    failed = resumed.get_trials(states=(optuna.trial.TrialState.FAIL,))
    assert len(failed) == (6 if cut == "inside a batch" else 0)
    assert [t.params for t in resumed.get_trials(states=(optuna.trial.TrialState.COMPLETE,))] == unbroken
    assert len({json.dumps(p, sort_keys=True) for p in unbroken}) == 18  # 18 different trials


def test_a_study_begun_under_another_seeding_scheme_is_refused_in_one_line(tmp_path):
    url = f"sqlite:///{tmp_path / 'tune.db'}"
    study = run_study(_settings(), 2, storage=url, name="s")
    study.set_user_attr("draws", None)  # a study file that records no seeding scheme
    with pytest.raises(ConfigError, match="another seeding scheme .one sampler per study.*start a new --study"):
        run_study(_settings(), 4, storage=url, name="s")


def test_cmaes_sampler_runs():
    study = run_study(_settings(batch=2, sampler="cmaes"), 4)
    assert len(study.trials) == 4 and all(t.value is not None for t in study.trials)


def test_preset_round_trip_and_committed_presets(tmp_path):
    """A tuned preset and its trial records round-trip; the committed presets (older files among
    them: scalar Γ, absolute ρ) still build their controllers."""
    settings = _settings()
    tuning = tune_controller(settings, [0, 1], 2, validation_seed=200_000, validation_robots=1)
    path = save_preset(preset_data(tuning, storage=None, command="python -m tune …"), tmp_path)
    pr = load_preset("pd", tmp_path)
    data = json.loads(path.read_text())
    assert pr.params == tuning.best.params and data["study"]["trials"] == 2 and pr.range_ok is not None
    assert [r["tuner_seed"] for r in data["tuner_seeds"]] == [0, 1]
    assert set(data["range_check"]["params"]) == {"kp", "kv"} and data["range_check"]["rounds"] >= 1
    records = json.loads(save_trials("pd", trial_records(tuning), tmp_path).read_text())
    assert (tmp_path / "pd.trials.json").is_file() and len(records) == 4
    assert all(tuple(r) == TRIAL_KEYS for r in records) and {r["tuner_seed"] for r in records} == {0, 1}
    setup = training_setup(robots=1, periods=TINY)
    c = pr.controller_for(setup, 3)
    assert c.kp.shape == (3, 2) and float(c.kp[0, 0]) == pytest.approx(pr.params["kp"])
    (tmp_path / "pid.json").write_text('{"controller": "pid", "params": {"kp": 1}}')
    with pytest.raises(ConfigError, match="params"):
        load_preset("pid", tmp_path)
    with pytest.raises(ConfigError, match="not found"):
        load_preset("slotine_li", tmp_path)
    for name in preset_names():  # the package's presets build their controllers
        pr = load_preset(name)
        c = pr.controller_for(setup, 2)
        if name == "fuzzy" and "rho" in pr.params:  # an older file: absolute ρ, one d0 shared by every element
            assert set(pr.config_overrides()) == {"rhos", "adaptation_weights", "d0"}
            assert c.d0 == pytest.approx(pr.params["d0"]) and float(c.rho[0]) == pytest.approx(pr.params["rho"])


def _fake_scores(value_of):
    """An ``evaluate_batch`` stand-in for PD trials: J = value_of(k_p) per trial, no simulation."""
    def fake(setup, controller, trials, robots, **kw):
        kp = controller.kp[::robots, 0].to(torch.float64)
        v = torch.tensor([value_of(float(x)) for x in kp], dtype=torch.float64)
        return TrialScores(v, v, torch.zeros_like(v), torch.zeros_like(v), torch.zeros(trials, dtype=torch.long))
    return fake


def test_range_check_positions_sides_and_floors():
    """Outer 5 % of the log range on either side binds and widens by 30 on that side only; inside
    passes; a bound at its hard floor cannot widen and does not bind."""
    ranges = (Param("a", 1.0, 100.0, ""), Param("b", 1.0, 100.0, ""), Param("c", 1.05, 945.0, "", floor=1.05))
    check = tune_ranges.check_ranges({"a": 1.1, "b": 95.0, "c": 1.06}, ranges)
    assert check["a"]["side"] == "low" and check["b"]["side"] == "high" and check["c"]["at_floor"]
    assert tune_ranges.binding(check) == ["a", "b"]
    wide = tune_ranges.widen(ranges, check)
    assert [(p.low, p.high) for p in wide] == [(1.0 / 30, 100.0), (1.0, 3000.0), (1.05, 945.0)]
    inside = tune_ranges.check_ranges({"a": 10.0, "b": 20.0, "c": 30.0}, ranges)
    assert tune_ranges.binding(inside) == [] and inside["a"]["position"] == pytest.approx(0.5)


def _synthetic_studies(best_at):
    """A ``run_study`` stand-in: three finished trials over the round's ranges, the best (J = 0) at log
    position ``best_at`` of k_p (the others at 0.3 and 0.6, J = 1, 2), k_v in the middle."""
    def fake(settings, trials, *, storage, name, engine, echo, ranges):
        study = optuna.create_study(study_name=name, direction="minimize")
        dist = {p.name: optuna.distributions.FloatDistribution(p.low, p.high, log=True) for p in ranges}
        def at(p, x):
            return p.low * (p.high / p.low) ** x

        for value, x in ((1.0, 0.3), (0.0, best_at), (2.0, 0.6)):
            params = {"kp": at(ranges[0], x), "kv": at(ranges[1], 0.5)}
            study.add_trial(optuna.trial.create_trial(params=params, distributions=dist, value=value,
                                                      user_attrs={"e_last": value, "u_rms": 1.0, "peak": 1.0,
                                                                  "diverged": 0}))
        return study
    return fake


@pytest.mark.parametrize("best_at, side", [(0.99, "high"), (0.01, "low")])
def test_a_best_trial_at_an_edge_widens_and_reruns_until_the_rounds_run_out(monkeypatch, best_at, side):
    """Every round's best sits in the outer 5 % of k_p's range: each round widens that side by 30
    (new studies ``-r<round>``), and after the last round the check fails and says where."""
    monkeypatch.setattr(tune_tuner, "run_study", _synthetic_studies(best_at))
    monkeypatch.setattr(tune_tuner, "evaluate_batch", _fake_scores(lambda kp: 0.0))
    t = tune_controller(_settings(), [0, 4], 3, validation_seed=200_000, validation_robots=1, max_rounds=3)
    first = space_ranges("pd")[0]
    assert t.rounds == 3 and not t.ok and t.check["kp"]["side"] == side and t.check["kv"]["side"] is None
    want = (first.low, first.high * 900) if side == "high" else (first.low / 900, first.high)
    assert (t.ranges[0].low, t.ranges[0].high) == pytest.approx(want) and t.ranges[1] == space_ranges("pd")[1]
    assert t.widened == {"kp": [side, side]} and [r.study.study_name for r in t.seeds] == ["pd-tpe-s0-r2",
                                                                                           "pd-tpe-s4-r2"]
    data = preset_data(t, storage=None, command="")
    assert data["range_check"]["ok"] is False and data["range_check"]["params"]["kp"]["side"] == side


@pytest.mark.parametrize("best_at", [0.06, 0.5, 0.94])
def test_a_best_trial_inside_passes_in_one_round(monkeypatch, best_at):
    monkeypatch.setattr(tune_tuner, "run_study", _synthetic_studies(best_at))
    monkeypatch.setattr(tune_tuner, "evaluate_batch", _fake_scores(lambda kp: 0.0))
    t = tune_controller(_settings(), [0], 3, validation_seed=200_000, validation_robots=1)
    assert t.rounds == 1 and t.ok and t.widened == {} and t.seeds[0].study.study_name == "pd-tpe-s0-r0"
    assert t.check["kp"]["position"] == pytest.approx(best_at)


def test_the_cli_fails_in_one_line_and_still_writes_the_flagged_preset_when_a_range_binds(tmp_path, monkeypatch,
                                                                                        capsys):
    monkeypatch.setattr(tune_tuner, "run_study", _synthetic_studies(0.99))
    monkeypatch.setattr(tune_tuner, "evaluate_batch", _fake_scores(lambda kp: 0.0))
    code = tune_cli.tune_main(["--controller", "pd", "--trials", "3", "--periods", "0.005", "--robots", "1",
                               "--memory", "--preset-dir", str(tmp_path), "--max-rounds", "2"])
    err = [line for line in capsys.readouterr().err.splitlines() if line.startswith("error:")]
    assert code == 2 and len(err) == 1 and "pd (kp)" in err[0] and "after 2 round(s)" in err[0]
    assert load_preset("pd", tmp_path).range_ok is False and (tmp_path / "pd.trials.json").is_file()


def test_the_preset_is_the_tuner_seed_best_on_the_validation_robots(monkeypatch):
    """Validation J ranks the seeds' bests the other way round from training J: the chosen seed is the
    one whose training best is the worst, and every seed's training and validation J are kept."""
    centre = math.sqrt(space_ranges("pd")[0].low * space_ranges("pd")[0].high)
    train = _fake_scores(lambda kp: math.log(kp / centre) ** 2)
    monkeypatch.setattr(tune_study, "evaluate_batch", train)
    monkeypatch.setattr(tune_tuner, "evaluate_batch", _fake_scores(lambda kp: -math.log(kp / centre) ** 2))
    t = tune_controller(_settings(batch=2), [0, 1, 2], 4, validation_seed=200_000, validation_robots=1, max_rounds=1)
    training = [r.study.best_value for r in t.seeds]
    assert t.chosen == training.index(max(training)) and len(set(training)) == 3
    assert [r.validation["value"] for r in t.seeds] == pytest.approx([-v for v in training])
    assert choose([{"value": math.nan}, {"value": 2.0}, {"value": 2.0}]) == 1


def test_validation_draws_must_not_overlap_the_training_draws():
    with pytest.raises(ConfigError, match="shares draws"):
        tune_tuner.check_validation_seed(100_000, 16, 100_010, 16)
    tune_tuner.check_validation_seed(100_000, 16, 200_000, 16)


@pytest.mark.parametrize("argv, says", [
    (["--controller", "nope"], "unknown controller"),
    (["--seed", "5"], "--seed must be >= 100000"),
    (["--controller", "pd", "pid", "--study", "x"], "exactly one --controller"),
    (["--trials", "0"], ">= 1"),
    (["--trials", "many"], "invalid int value"),
    (["--controller", "pd", "--storage", "nodb://x"], "cannot open storage"),
    (["--engine", "warp"], "--engine"),
    (["--controller", "pd", "--batch", "1", "--robots", "200000000"], "needs about"),
    (["--periods", "nan"], "--periods must be a finite positive number"),
    (["--seed", str(2 ** 61)], "out of range"),
    (["--validation-seed", "100000"], "shares draws"),
    (["--validation-seed", "5"], "--validation-seed must be >= 100000"),
])
def test_cli_bad_input_is_one_line_and_exit_2(argv, says, capsys):
    try:
        code = tune_cli.tune_main(["--periods", "0.005", "--robots", "1", "--trials", "1", *argv])
    except SystemExit as stop:  # argparse's own errors (one line too, see neurofuzzy.app.cli._Parser)
        code = stop.code
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and err[0].startswith("error:") and says in err[0]


def test_cli_ctrl_c_says_how_to_resume(tmp_path, monkeypatch, capsys):
    monkeypatch.setattr(tune_study, "evaluate_batch", lambda *a, **k: (_ for _ in ()).throw(KeyboardInterrupt))
    url = f"sqlite:///{tmp_path / 't.db'}"
    code = tune_cli.tune_main(["--controller", "pd", "--trials", "1", "--periods", "0.005", "--robots", "1",
                               "--storage", url])
    err = capsys.readouterr().err
    assert code == 130 and "kept in " + url in err and "resume with: python -m tune --controller pd" in err


def test_a_study_another_process_runs_is_refused_and_left_alone(tmp_path, capsys):
    """While another process holds a SQLite study's lock, a second tune of it is one line naming that process,
    and the first process's running trials stay running (they are not marked failed as if left by a kill)."""
    from neurofuzzy._files import hold_lock

    db = tmp_path / "t.db"
    url = f"sqlite:///{db}"
    study = optuna.create_study(storage=url, study_name="s-s0-r0", direction="minimize")
    running = study.ask()
    with hold_lock(db.with_name("t.db.s-s0-r0.lock"), "test"):
        code = tune_cli.tune_main(["--controller", "pd", "--trials", "1", "--periods", "0.005", "--robots", "1",
                                   "--storage", url, "--study", "s", "--tuner-seeds", "0"])
        err = capsys.readouterr().err.strip().splitlines()
        assert code == 2 and len(err) == 1 and "study 's-s0-r0' in " + url + " is in use by another process (pid " in err[0]
    states = [t.state for t in optuna.load_study(study_name="s-s0-r0", storage=url).get_trials(deepcopy=False)]
    assert states == [optuna.trial.TrialState.RUNNING] and running.number == 0


def test_studies_created_at_once_in_a_new_database_all_open(tmp_path):
    """Several studies created at the same instant in one new SQLite file all open (the tables are made once,
    under the database's lock), over several rounds."""
    import threading

    settings = StudySettings("pd", robots=1, periods=TINY)
    ranges = space_ranges("pd")
    for round_ in range(3):
        url, barrier, opened, errors = f"sqlite:///{tmp_path / f'new{round_}.db'}", threading.Barrier(3), [], []

        def create(i):
            barrier.wait()
            try:
                opened.append(tune_study.open_study(settings, ranges, storage=url, name=f"s{i}").study_name)
            except Exception as err:  # noqa: BLE001 - any failure is the test's failure, reported below
                errors.append(f"{type(err).__name__}: {err}")

        threads = [threading.Thread(target=create, args=(i,)) for i in range(3)]
        for t in threads:
            t.start()
        for t in threads:
            t.join()
        assert errors == [] and sorted(opened) == ["s0", "s1", "s2"]
