"""Benchmarks of the TSK / ANFIS toolkit (neurofuzzy.fuzzy.tsk), with highFIS and xanfis side by side.

Tasks (each printed as a markdown table; the last line of output is one JSON object):

1. **Mackey-Glass, Jang's setup.** τ = 17, x(0) = 1.2, x(t) = 0 for t < 0,
   integrated by RK4 with step 0.1 as Jang's own generator of the series does
   (the delayed value held over each step; :func:`neurofuzzy.datasets.mackey_glass`), sampled at
   integer t. Inputs x(t-18), x(t-12), x(t-6), x(t) → x(t+6) for
   t = 118..1117; the first 500 pairs train, the last 500 check. 16 rules
   (2 generalised-bell labels per input, evenly covering each input's range,
   grid), first order, hybrid learning with Jang's steepest descent and
   step-size heuristic, and with an Adam premise step; repeated on the series
   integrated with the delayed value interpolated (a different chaotic series).
   Deterministic (grid init, least squares, full-batch steps), so one run
   each. Reports the checking RMSE at the end, the best over the epochs, and
   the epoch and wall time at which the checking RMSE first reached the
   target 0.0015 (measured, never used to choose anything).
2. **Friedman #1** (``make_friedman1``, noise 0, 1000 training / 500 test
   samples), d = 10 and d = 20, 20 cluster rules (k-means), first order, the
   geometric-mean t-norm (HTSK), hybrid learning. All seeds are trained at once
   as ``batch_shape=(S,)``. Peers with the same rule count, one fit per seed:
   highFIS ``HTSKRegressor(n_mfs=20, mf_init="kmeans")`` (one rule per cluster)
   and xanfis ``AnfisRegressor(num_rules=20)``; both get standardised inputs and
   targets. Median and [min, max] over the seeds.
3. **Speed per epoch** against highFIS on the same model (HTSK, d = 10, 20
   cluster rules, N = 1000, full-batch Adam, no per-epoch evaluation): best of
   ``--repeats`` runs.
4. **64 models at once**: 64 independent models (the Mackey-Glass model; the
   Friedman d = 10 model with 64 cluster seeds) trained as ``batch_shape=(64,)``
   against 64 sequential fits from the same initial parameters, by hybrid
   learning and by full-batch Adam, 5 epochs, best of 2 with the two
   alternating; also the largest difference between the two results (they
   compute the same thing).

5. **Defaults against scikit-learn (regression).** Friedman #1 (``make_friedman1``),
   d = 10 and 20, noise σ = 0 and 1; per seed 1000 samples drawn with that seed,
   the first 750 train and the last 250 test; ``TSKRegressor()``,
   ``GradientBoostingRegressor()`` and the training mean (``DummyRegressor()``),
   each at its library's defaults with ``random_state`` = the seed; beside them
   ``TSKRegressor(n_rules=10)`` (the default t-norm, a fixed rule count) and
   ``TSKRegressor(n_rules=10, tnorm="product")`` (the product t-norm as well), which
   separate the two defaults' effects. Median and 95 %
   interval (2.5th-97.5th percentile over the seeds) of the test RMSE and of the
   fit time.
6. **Defaults against scikit-learn and highFIS (classification).** iris, wine,
   breast cancer (scikit-learn's bundled copies); per seed a stratified split,
   70 % train, 30 % test, with that seed; ``TSKClassifier()``,
   ``LogisticRegression()`` after ``StandardScaler()`` (its solver needs scaled
   inputs; our models standardise inside), ``HistGradientBoostingClassifier()``
   and highFIS ``HTSKClassifier()`` where installed (xanfis pins numpy <= 1.26 and
   pandas < 2.2, so it is not installed beside numpy 2). Median and 95 % interval
   of test accuracy, log-loss and fit time.

   The tuning budget of 5 and 6 is the same for every model: none (library
   defaults, nothing chosen on the test data).

Usage::

    python benchmarks/tsk_benchmark.py            # everything (about 15 minutes on 2 busy cores)
    python benchmarks/tsk_benchmark.py --quick    # small sizes, a minute or two
    python benchmarks/tsk_benchmark.py --no-peers # without highFIS/xanfis
    python benchmarks/tsk_benchmark.py --only defaults --markdown   # tables 5 and 6 only, no JSON line

Threads default to 1 (``--threads``) because the machine is shared: every
timing is taken in this one process, ours and the peers' alike.
"""
from __future__ import annotations

import argparse
import json
import math
import platform
import statistics
import time
import warnings

import numpy as np
import torch

from neurofuzzy.datasets import mackey_glass_benchmark
from neurofuzzy.fuzzy.tsk import fit_adam, fit_hybrid, models_per_chunk, rmse, tsk_from_data

TARGET_MG = 0.0015


def mg_data(delay: str = "held"):
    """Jang's Mackey-Glass task (:func:`neurofuzzy.datasets.mackey_glass_benchmark`) as float64 tensors."""
    return tuple(torch.from_numpy(a) for a in mackey_glass_benchmark(delay))


def n_params(model) -> int:
    per = math.prod(model.batch_shape) if len(model.batch_shape) else 1
    return sum(p.numel() for p in model.parameters()) // per


def med_range(v) -> str:
    v = [float(a) for a in v]
    return f"{statistics.median(v):.4g} [{min(v):.4g}, {max(v):.4g}]"


MG_RUNS = (  # (series, premise step, label)
    ("held", "jang", "Jang's series, Jang's steepest descent"),
    ("held", "adam", "Jang's series, Adam premise step"),
    ("interpolated", "adam", "interpolated-delay series, Adam premise step"),
)


def task_mackey_glass(epochs: int, lr: float) -> dict:
    print(f"\n**Mackey-Glass** (Jang's setup: 16 rules, first order, hybrid learning, {epochs} epochs, initial "
          f"step {lr}; series by RK4 of step 0.1 with the delayed value held over each step as in Jang's "
          f"generator, and with it interpolated)\n")
    print("| series | premise step | rules | params | train RMSE | checking RMSE | best checking RMSE (epoch) | "
          "wall s | epochs / wall s to checking RMSE <= 0.0015 |")
    print("|---|---|---:|---:|---:|---:|---:|---:|---|")
    out = {}
    for delay, premise, _ in MG_RUNS:
        xtr, ytr, xte, yte = mg_data(delay)
        model = tsk_from_data(xtr, ytr, rules="grid", num_labels=2, membership="generalized_bell", firing="linear")
        reached = {}

        def cb(epoch, h):
            if "epoch" not in reached and float(h.val_rmse[-1]) <= TARGET_MG:
                reached.update(epoch=epoch + 1, wall_s=h.wall_s[-1])
            return False

        t0 = time.perf_counter()
        h = fit_hybrid(model, xtr, ytr, epochs=epochs, lr=lr, premise=premise, x_val=xte, y_val=yte, callback=cb)
        wall = time.perf_counter() - t0
        val = h.stacked("val_rmse")
        row = {"series": delay, "premise": premise, "train_rmse": float(rmse(model, xtr, ytr)),
               "check_rmse": float(rmse(model, xte, yte)), "best_check_rmse": float(val.min()),
               "best_epoch": int(val.argmin()) + 1, "rules": model.num_rules, "params": n_params(model),
               "epochs": epochs, "wall_s": wall, "target_check_rmse": TARGET_MG,
               "reached_epoch": reached.get("epoch"), "wall_s_to_target": reached.get("wall_s")}
        to = "not reached" if row["reached_epoch"] is None else \
            f"{row['reached_epoch']} / {row['wall_s_to_target']:.1f}"
        print(f"| {delay} | {premise} | {row['rules']} | {row['params']} | {row['train_rmse']:.4g} | "
              f"{row['check_rmse']:.4g} | {row['best_check_rmse']:.4g} ({row['best_epoch']}) | {wall:.1f} | {to} |")
        out[f"mackey_glass_{delay}_{premise}"] = row
    print("| Jang (1993), as published | Jang's steepest descent | 16 | 104 | 0.0016 | 0.0015 | | | |")
    return out


def friedman(d: int):
    from sklearn.datasets import make_friedman1

    X, y = make_friedman1(1500, n_features=d, noise=0.0, random_state=0)
    return (torch.tensor(X[:1000]), torch.tensor(y[:1000]), torch.tensor(X[1000:]), torch.tensor(y[1000:]))


def _std(xtr, ytr, xte):
    xm, xs = xtr.mean(0), xtr.std(0)
    ym, ys = ytr.mean(), ytr.std()
    return ((xtr - xm) / xs).numpy(), ((ytr - ym) / ys).numpy(), ((xte - xm) / xs).numpy(), float(ym), float(ys)


def peer_highfis(xtr, ytr, xte, yte, seed, epochs, lr=0.01):
    import highfis

    a, b, c, ym, ys = _std(xtr, ytr, xte)
    t0 = time.perf_counter()
    m = highfis.HTSKRegressor(n_mfs=20, mf_init="kmeans", random_state=seed, epochs=epochs, learning_rate=lr,
                              verbose=False).fit(a, b)
    wall = time.perf_counter() - t0
    p = m.predict(c) * ys + ym
    tr = m.predict(a) * ys + ym
    nparam = sum(q.numel() for q in m.model_.parameters()) if hasattr(m, "model_") else None
    return {"train_rmse": float(np.sqrt(np.mean((tr - ytr.numpy()) ** 2))),
            "test_rmse": float(np.sqrt(np.mean((p - yte.numpy()) ** 2))), "wall_s": wall, "params": nparam}


def peer_xanfis(xtr, ytr, xte, yte, seed, epochs):
    import xanfis

    a, b, c, ym, ys = _std(xtr, ytr, xte)
    t0 = time.perf_counter()
    m = xanfis.AnfisRegressor(num_rules=20, mf_class="Gaussian", epochs=epochs, batch_size=64,
                              optim_params={"lr": 0.01}, early_stopping=False, verbose=False, seed=seed)
    m.fit(a, b.reshape(-1, 1))
    wall = time.perf_counter() - t0
    p = m.predict(c).ravel() * ys + ym
    tr = m.predict(a).ravel() * ys + ym
    nparam = sum(q.numel() for q in m.network.parameters()) if hasattr(m, "network") else None
    return {"train_rmse": float(np.sqrt(np.mean((tr - ytr.numpy()) ** 2))),
            "test_rmse": float(np.sqrt(np.mean((p - yte.numpy()) ** 2))), "wall_s": wall, "params": nparam}


def task_friedman(d: int, seeds: int, peer_seeds: int, epochs: int, peer_epochs: dict, peers: dict) -> dict:
    xtr, ytr, xte, yte = friedman(d)
    model = tsk_from_data(xtr, ytr, rules="cluster", num_rules=20, tnorm="geometric", batch_shape=(seeds,), seed=0)
    t0 = time.perf_counter()
    fit_hybrid(model, xtr, ytr, epochs=epochs, lr=0.01, log_every=0)
    wall = time.perf_counter() - t0
    ours = {"train_rmse": rmse(model, xtr, ytr).tolist(), "test_rmse": rmse(model, xte, yte).tolist(),
            "rules": model.num_rules, "params": n_params(model), "seeds": seeds, "epochs": epochs,
            "wall_s_all_seeds": wall}
    out = {"neurofuzzy": ours}
    print(f"\n**Friedman #1, d = {d}** (1000 train / 500 test, noise 0, 20 rules; median [min, max] over seeds)\n")
    print("| model | seeds | epochs | params | train RMSE | test RMSE | wall s per fit |")
    print("|---|---:|---:|---:|---:|---:|---:|")
    print(f"| neurofuzzy TSK, HTSK t-norm, hybrid (all seeds in one batch) | {seeds} | {epochs} | {ours['params']} | "
          f"{med_range(ours['train_rmse'])} | {med_range(ours['test_rmse'])} | {wall / seeds:.2f} |")
    for name, fn in peers.items():
        runs, failed = [], []
        for seed in range(peer_seeds):
            try:
                runs.append(fn(xtr, ytr, xte, yte, seed, peer_epochs[name]))
            except Exception as exc:  # a peer that breaks is a result too: say so and go on
                failed.append(f"seed {seed}: {type(exc).__name__}: {str(exc).splitlines()[0][:120]}")
        if failed:
            out[name] = {"failed": failed, "seeds": peer_seeds, "epochs": peer_epochs[name]}
            print(f"| {name} | {peer_seeds} | {peer_epochs[name]} | | failed ({len(failed)} of {peer_seeds} seeds): "
                  f"{failed[0]} | | |")
            continue
        out[name] = {"train_rmse": [r["train_rmse"] for r in runs], "test_rmse": [r["test_rmse"] for r in runs],
                     "wall_s": [r["wall_s"] for r in runs], "params": runs[0]["params"], "rules": 20,
                     "seeds": peer_seeds, "epochs": peer_epochs[name]}
        print(f"| {name} | {peer_seeds} | {peer_epochs[name]} | {runs[0]['params']} | "
              f"{med_range(out[name]['train_rmse'])} | {med_range(out[name]['test_rmse'])} | "
              f"{statistics.median(out[name]['wall_s']):.2f} |")
    return out


def task_speed(epochs: int, repeats: int, with_highfis: bool) -> dict:
    xtr, ytr, _, _ = friedman(10)
    a, b, _, _, _ = _std(xtr, ytr, xtr)
    ours, theirs = [], []
    for _ in range(repeats):  # alternate the two, so both see the same machine load
        model = tsk_from_data(xtr.float(), ytr.float(), rules="cluster", num_rules=20, tnorm="geometric",
                              firing="log", seed=0)
        t0 = time.perf_counter()
        fit_adam(model, xtr.float(), ytr.float(), epochs=epochs, lr=0.01, log_every=0)
        ours.append((time.perf_counter() - t0) / epochs)
        if with_highfis:
            import highfis

            walls = []
            for e in (epochs, 2 * epochs):  # the difference leaves out its set-up (k-means, model build)
                m = highfis.HTSKRegressor(n_mfs=20, mf_init="kmeans", random_state=0, epochs=e, batch_size=None,
                                          eval_metrics_every=0, verbose=False)
                t0 = time.perf_counter()
                m.fit(a.astype(np.float32), b.astype(np.float32))
                walls.append(time.perf_counter() - t0)
            theirs.append((walls[1] - walls[0]) / epochs)
    out = {"neurofuzzy_ms_per_epoch": 1e3 * min(ours)}
    print(f"\n**Speed per epoch** (HTSK, d = 10, 20 cluster rules, N = 1000, full-batch Adam, float32, "
          f"{epochs} epochs, best of {repeats}, alternating)\n")
    print("| library | ms / epoch |")
    print("|---|---:|")
    print(f"| neurofuzzy (training only; cluster init before) | {out['neurofuzzy_ms_per_epoch']:.2f} |")
    if with_highfis:
        out["highfis_ms_per_epoch"] = 1e3 * min(theirs)
        print(f"| highFIS HTSKRegressor (fit of 2E epochs minus fit of E epochs, over E) | "
              f"{out['highfis_ms_per_epoch']:.2f} |")
    return out


def task_batched(models: int, epochs: int, repeats: int, device: str) -> dict:
    problems = {
        "Mackey-Glass (16 grid rules, d = 4, N = 500)":
            (mg_data()[:2], dict(rules="grid", num_labels=2, membership="generalized_bell", firing="linear")),
        "Friedman #1 (20 cluster rules, d = 10, N = 1000)":
            (friedman(10)[:2], dict(rules="cluster", num_rules=20, tnorm="geometric", seed=0)),
    }
    out = {"models": models, "epochs": epochs, "repeats": repeats, "device": device}
    print(f"\n**{models} models at once** ({epochs} epochs, float64, {device}; every model from its own initial "
          f"parameters: cluster seeds, or the same grid; best of {repeats}, batched and sequential alternating; "
          f"the batched fit groups its models by `models_per_chunk`)\n")
    print("| problem | training | models per group | {m} sequential fits, wall s | one fit with batch_shape=({m},), "
          "wall s | speed-up | largest difference |".format(m=models))
    print("|---|---|---:|---:|---:|---:|---:|")
    for prob, ((xtr, ytr), kw) in problems.items():
        xtr, ytr = xtr.to(device), ytr.to(device)
        init = tsk_from_data(xtr, ytr, batch_shape=(models,), **kw).state_dict()
        for name, fit in (("hybrid", fit_hybrid), ("adam", fit_adam)):
            t_batch, t_seq, diff = math.inf, math.inf, 0.0
            for _ in range(repeats):  # alternate, so both see the same machine load
                batched = tsk_from_data(xtr, ytr, batch_shape=(models,), **kw)
                batched.load_state_dict(init)
                t0 = time.perf_counter()
                fit(batched, xtr, ytr, epochs=epochs, lr=0.01, log_every=0)
                t_batch = min(t_batch, time.perf_counter() - t0)
                t = 0.0
                for b in range(models):
                    single = tsk_from_data(xtr, ytr, **kw)
                    single.load_state_dict({k: (v[b] if k.startswith(("antecedent", "consequent")) else v)
                                            for k, v in init.items()})
                    t0 = time.perf_counter()
                    fit(single, xtr, ytr, epochs=epochs, lr=0.01, log_every=0)
                    t += time.perf_counter() - t0
                    with torch.no_grad():
                        diff = max(diff, float((single(xtr) - batched(xtr)[:, b]).abs().max()))
                t_seq = min(t_seq, t)
            per_group = models_per_chunk(batched, xtr.shape[0])
            print(f"| {prob} | {name} | {per_group} | {t_seq:.2f} | {t_batch:.2f} | {t_seq / t_batch:.2f} | "
                  f"{diff:.3g} |")
            out[f"{prob.split(' (')[0]} {name}"] = {"sequential_s": t_seq, "batched_s": t_batch,
                                                     "speedup": t_seq / t_batch, "max_abs_diff": diff,
                                                     "models_per_chunk": per_group}
    return out


def med_interval(v, digits: int = 4) -> str:
    """``median [2.5th, 97.5th percentile]`` of the values over seeds."""
    lo, med, hi = np.percentile(np.asarray(v, dtype=float), [2.5, 50.0, 97.5])
    return f"{med:.{digits}g} [{lo:.{digits}g}, {hi:.{digits}g}]"


def _timed_fit(est, X, y):
    t0 = time.perf_counter()
    est.fit(X, y)
    return est, time.perf_counter() - t0


def default_regressors(seed: int) -> dict:
    from sklearn.dummy import DummyRegressor
    from sklearn.ensemble import GradientBoostingRegressor

    from neurofuzzy import TSKRegressor

    return {"neurofuzzy TSKRegressor()": TSKRegressor(random_state=seed),
            "neurofuzzy TSKRegressor(n_rules=10)": TSKRegressor(n_rules=10, random_state=seed),
            "neurofuzzy TSKRegressor(n_rules=10, tnorm='product')": TSKRegressor(n_rules=10, tnorm="product",
                                                                                random_state=seed),
            "GradientBoostingRegressor()": GradientBoostingRegressor(random_state=seed),
            "training mean (DummyRegressor())": DummyRegressor()}


def task_friedman_defaults(seeds: int) -> dict:
    from sklearn.datasets import make_friedman1

    print(f"\n**Friedman #1 at defaults** (per seed 1000 samples drawn with the seed, 750 train / 250 test; "
          f"every model at its library's defaults but the two TSK rows that name their settings; {seeds} seeds; "
          f"median [2.5th, 97.5th percentile])\n")
    print("| d | noise σ | model | test RMSE | fit s |")
    print("|---:|---:|---|---:|---:|")
    out = {}
    for d in (10, 20):
        for noise in (0.0, 1.0):
            runs = {}
            for seed in range(seeds):
                X, y = make_friedman1(1000, n_features=d, noise=noise, random_state=seed)
                for name, est in default_regressors(seed).items():
                    est, wall = _timed_fit(est, X[:750], y[:750])
                    err = float(np.sqrt(np.mean((est.predict(X[750:]) - y[750:]) ** 2)))
                    runs.setdefault(name, {"test_rmse": [], "fit_s": []})
                    runs[name]["test_rmse"].append(err)
                    runs[name]["fit_s"].append(wall)
            for name, r in runs.items():
                print(f"| {d} | {noise:g} | {name} | {med_interval(r['test_rmse'])} | {med_interval(r['fit_s'], 3)} |")
            out[f"d{d}_noise{noise:g}"] = runs
    return out


def default_classifiers(seed: int, with_highfis: bool) -> dict:
    from sklearn.ensemble import HistGradientBoostingClassifier
    from sklearn.linear_model import LogisticRegression
    from sklearn.pipeline import make_pipeline
    from sklearn.preprocessing import StandardScaler

    from neurofuzzy import TSKClassifier

    models = {"neurofuzzy TSKClassifier()": TSKClassifier(random_state=seed),
              "StandardScaler + LogisticRegression()": make_pipeline(StandardScaler(), LogisticRegression()),
              "HistGradientBoostingClassifier()": HistGradientBoostingClassifier(random_state=seed)}
    if with_highfis:
        import highfis

        models["highFIS HTSKClassifier()"] = highfis.HTSKClassifier(random_state=seed, verbose=False)
    return models


def task_classification_defaults(seeds: int, with_highfis: bool) -> dict:
    from sklearn.datasets import load_breast_cancer, load_iris, load_wine
    from sklearn.metrics import log_loss
    from sklearn.model_selection import train_test_split

    print(f"\n**Classification at defaults** (scikit-learn's bundled data; per seed a stratified 70 / 30 split "
          f"drawn with the seed; every model at its library's defaults; {seeds} seeds; median [2.5th, 97.5th "
          f"percentile])\n")
    print("| data | model | test accuracy | test log-loss | fit s |")
    print("|---|---|---:|---:|---:|")
    out = {}
    for data, load in (("iris", load_iris), ("wine", load_wine), ("breast cancer", load_breast_cancer)):
        X, y = load(return_X_y=True)
        runs = {}
        for seed in range(seeds):
            Xtr, Xte, ytr, yte = train_test_split(X, y, test_size=0.3, stratify=y, random_state=seed)
            for name, est in default_classifiers(seed, with_highfis).items():
                est, wall = _timed_fit(est, Xtr, ytr)
                proba = np.asarray(est.predict_proba(Xte), dtype=float)
                r = runs.setdefault(name, {"accuracy": [], "log_loss": [], "fit_s": []})
                r["accuracy"].append(float(np.mean(np.ravel(est.predict(Xte)) == yte)))
                r["log_loss"].append(float(log_loss(yte, proba, labels=np.unique(y))))
                r["fit_s"].append(wall)
        for name, r in runs.items():
            print(f"| {data} | {name} | {med_interval(r['accuracy'], 3)} | {med_interval(r['log_loss'], 3)} | "
                  f"{med_interval(r['fit_s'], 3)} |")
        out[data] = runs
    return out


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help="small sizes (a minute or two)")
    ap.add_argument("--no-peers", action="store_true", help="skip highFIS and xanfis even where installed")
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--seeds", type=int, default=5, help="seeds of our Friedman runs (trained as one batch)")
    ap.add_argument("--peer-seeds", type=int, default=3, help="seeds of each peer's Friedman runs")
    ap.add_argument("--repeats", type=int, default=3, help="repeats of the speed measurement (best kept)")
    ap.add_argument("--device", default="cpu", help="device of the batched-models task (e.g. cuda)")
    ap.add_argument("--only", choices=("all", "defaults"), default="all",
                    help="'defaults': only the two tables of models at their defaults (tasks 5 and 6)")
    ap.add_argument("--default-seeds", type=int, default=5, help="seeds of tasks 5 and 6")
    ap.add_argument("--markdown", action="store_true", help="print the tables only (no closing JSON line)")
    args = ap.parse_args(argv)
    torch.set_num_threads(args.threads)
    torch.optim.Adam([torch.zeros(1, requires_grad=True)])  # torch's one-time optimizer imports, outside the timings
    warnings.filterwarnings("ignore", category=UserWarning)
    q = args.quick
    peers = {}
    if not args.no_peers:
        try:
            import highfis  # noqa: F401
            peers["highFIS HTSKRegressor"] = peer_highfis
        except ImportError:
            print("highfis not installed: its rows are skipped (pip install -e '.[bench]')")
        try:
            import xanfis  # noqa: F401
            peers["xanfis AnfisRegressor"] = peer_xanfis
        except ImportError:
            print("xanfis not installed: its rows are skipped (pip install -e '.[bench]')")
    print(f"machine: {platform.machine()}, torch {torch.__version__}, threads={torch.get_num_threads()}")
    result = {"machine": platform.machine(), "torch": torch.__version__, "threads": torch.get_num_threads()}
    if args.only == "all":
        result.update(_toolkit_tasks(args, peers))
    result["friedman_defaults"] = task_friedman_defaults(2 if q else args.default_seeds)
    result["classification_defaults"] = task_classification_defaults(2 if q else args.default_seeds,
                                                                     "highFIS HTSKRegressor" in peers)
    if not args.markdown:
        print(json.dumps(result))


def _toolkit_tasks(args, peers: dict) -> dict:
    """Tasks 1-4 (module docstring)."""
    q, result = args.quick, {}
    result.update(task_mackey_glass(epochs=50 if q else 500, lr=0.01))
    pe = {"highFIS HTSKRegressor": 20 if q else 200, "xanfis AnfisRegressor": 10 if q else 100}
    for d in (10, 20):
        result[f"friedman_d{d}"] = task_friedman(d, 2 if q else args.seeds, 1 if q else args.peer_seeds,
                                                 20 if q else 200, pe, peers)
    result["speed"] = task_speed(20 if q else 100, 1 if q else args.repeats, "highFIS HTSKRegressor" in peers)
    result["batched"] = task_batched(8 if q else 64, 5, 1 if q else 2, args.device)
    return result


if __name__ == "__main__":
    main()
