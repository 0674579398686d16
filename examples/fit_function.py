"""
Fitting a function with the layers by gradient descent
======================================================

Fit ``sin(x) cos(y)`` on ``[-π, π]^2`` with a fuzzy system built from the layers.

Rule matching with learnable Gaussian labels (7 per input, 49 rules, normalised
fuzzy basis functions) feeds the implication layer's consequent sum
``F = Σ_j θ_c,j ĝ_j - Σ_j α_j f~_j`` (eq. 12 with n = 1 output); centres,
widths, ``θ_c`` and ``α`` are trained jointly by Adam.

Run: ``python examples/fit_function.py``
"""
from __future__ import annotations

import math

import torch

from neurofuzzy.fuzzy.layers import ImplicationLayer, RuleMatchingLayer
from neurofuzzy.fuzzy.membership import Gaussian


def target(xy: torch.Tensor) -> torch.Tensor:
    """``sin(x) cos(y)``. Shape: ``(*, 2) -> (*,)``."""
    return torch.sin(xy[..., 0]) * torch.cos(xy[..., 1])


def fit(steps: int = 300, seed: int = 0, num_labels: int = 7, lr: float = 0.05,
        verbose: bool = False) -> float:
    """Train the fuzzy system; return the final mean squared error on a test grid."""
    gen = torch.Generator().manual_seed(seed)
    x_train = (torch.rand(512, 2, generator=gen) * 2 - 1) * math.pi  # (N, 2)
    axis = torch.linspace(-math.pi, math.pi, 41)
    x_test = torch.cartesian_prod(axis, axis)  # (41*41, 2)
    y_train, y_test = target(x_train), target(x_test)

    centres = torch.linspace(-math.pi, math.pi, num_labels)
    width = float(centres[1] - centres[0])
    rules = RuleMatchingLayer(Gaussian(2, centres, widths=width, validate=False))
    consequents = ImplicationLayer(1, rules.num_rules, validate=False)
    with torch.no_grad():
        consequents.theta_c.normal_(0.0, 0.1, generator=gen)

    def predict(x: torch.Tensor) -> torch.Tensor:
        return consequents.consequent_sum(rules(x))[..., 0]  # (N,)

    def mse(x: torch.Tensor, y: torch.Tensor) -> float:
        with torch.no_grad():
            return float(((predict(x) - y) ** 2).mean())

    initial = mse(x_test, y_test)
    opt = torch.optim.Adam([*rules.parameters(), consequents.theta_c, consequents.alpha], lr=lr)
    for _ in range(steps):
        opt.zero_grad()
        loss = ((predict(x_train) - y_train) ** 2).mean()
        loss.backward()
        opt.step()
    final = mse(x_test, y_test)
    if verbose:
        print(f"initial MSE {initial:.4g}  final MSE {final:.4g}  ({steps} Adam steps, {rules.num_rules} rules)")
    return final


if __name__ == "__main__":
    fit(verbose=True)
