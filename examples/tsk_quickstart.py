"""
A first-order TSK (ANFIS) model in a few lines
==============================================

Fit, score, rules as text, plots, save/load.

Friedman #1 (d = 10) with 20 one-rule-per-cluster rules, the geometric-mean
t-norm (HTSK) and Jang's hybrid learning, through the scikit-learn estimator;
then the same model object is saved and loaded back (``weights_only=True``).

Run: ``python examples/tsk_quickstart.py [--out DIR]`` (needs scikit-learn).
"""
from __future__ import annotations

import argparse
from pathlib import Path

import matplotlib

matplotlib.use("Agg")

import torch  # noqa: E402
from sklearn.datasets import make_friedman1  # noqa: E402

import neurofuzzy  # noqa: E402
from neurofuzzy.fuzzy.tsk import load_model, plot_memberships, plot_surface, rules_as_text, save_model  # noqa: E402


def run(out: Path, epochs: int = 100, verbose: bool = True) -> float:
    """Fit, report, save; returns the test R²."""
    X, y = make_friedman1(1500, n_features=10, noise=0.0, random_state=0)
    est = neurofuzzy.TSKRegressor(rules="cluster", n_rules=20, tnorm="geometric", epochs=epochs, random_state=0)
    est.fit(X[:1000], y[:1000])
    r2 = est.score(X[1000:], y[1000:])
    out.mkdir(parents=True, exist_ok=True)
    plot_memberships(est.model_).savefig(out / "memberships.png")
    plot_surface(est.model_, inputs=(0, 1)).savefig(out / "surface.png")
    path = save_model(est.model_, out / "tsk.pt")
    back = load_model(path)
    x = torch.as_tensor(X[1000:])
    same = bool(torch.equal(back(x), est.model_(x)))
    if verbose:
        print(f"test R² {r2:.4f}; {est.model_.num_rules} rules; reloaded model identical: {same}")
        print("\n".join(rules_as_text(est.model_, digits=3)[:3]))
        print(f"plots and model in {out}/")
    return r2


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--out", type=Path, default=Path("runs/tsk_quickstart"))
    run(ap.parse_args().out)
