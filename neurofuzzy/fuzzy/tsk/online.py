"""Online learning of the consequents: recursive least squares with a forgetting factor.

The streaming form of hybrid learning's least-squares step: with the premises
fixed the output is linear in the consequents, ``y_t = φ_tᵀ c``, and after the
samples ``1 .. t`` the consequents minimise

    Σ_{i <= t} λ^{t-i} |φ_iᵀ c - y_i|² + λ^t δ |c|²

(``λ`` the forgetting factor, ``λ = 1``: ordinary least squares on everything
seen; ``λ < 1``: the past fades with time constant ``1 / (1 - λ)`` samples, which
tracks a drifting target). :class:`RecursiveLeastSquares` keeps the information
form ``G_t = λ G_{t-1} + φ_t φ_tᵀ``, ``b_t = λ b_{t-1} + φ_t y_t`` (``G_0 = δ I``),
updated a block of samples at a time, and solves ``G c = b`` by Cholesky after each
block: the same minimiser as the covariance-form update of Jang's sequential
estimator, without its round-off drift. With ``λ = 1`` the result equals the
batch solution ``least_squares_(..., ridge=δ)`` on all samples seen.

Shape symbols: ``N`` samples, ``P`` coefficients per output, ``o`` outputs, ``*`` models.
"""
from __future__ import annotations

import math

import torch

from ...errors import ConfigError
from .model import TSK
from .training import check_training_memory, scaled_targets

__all__ = ["RecursiveLeastSquares"]


class RecursiveLeastSquares:
    """Recursive least squares of a model's consequents (module docstring).

    Args:
        model: the :class:`~neurofuzzy.fuzzy.tsk.TSK` whose consequents are updated in place.
        forgetting: ``λ`` in ``(0, 1]``.
        ridge: ``δ``, the initial information ``δ I`` (``> 0``, so the first solves are defined).
        max_bytes: limit of the ``P × P`` information matrix
            (:func:`~neurofuzzy.fuzzy.tsk.training.check_training_memory`).

    Attributes:
        G: ``(*batch, P, P)``; b: ``(*batch, P, o)``; seen: samples so far.
    """

    def __init__(self, model: TSK, *, forgetting: float = 1.0, ridge: float = 1e-9, max_bytes=None) -> None:
        if not (0.0 < float(forgetting) <= 1.0):
            raise ConfigError(f"forgetting must be in (0, 1], got {forgetting!r}")
        if not (math.isfinite(float(ridge)) and float(ridge) > 0):
            raise ConfigError(f"ridge must be a finite number > 0 for recursive least squares, got {ridge!r}")
        self.model, self.lam, self.max_bytes = model, float(forgetting), max_bytes
        check_training_memory(model, 1, max(1, math.prod(model.batch_shape)), least_squares=True,
                              max_bytes=max_bytes)
        c = model.consequent
        P, fk = c.num_coefficients, {"dtype": c.theta.dtype, "device": c.theta.device}
        self.G = float(ridge) * torch.eye(P, **fk).expand(*model.batch_shape, P, P).clone()
        self.b = torch.zeros(*model.batch_shape, P, model.o, **fk)
        self.seen = 0

    @torch.no_grad()
    def update_(self, x, y, sample_weight=None) -> torch.Tensor:
        """Take the samples ``x``, ``y`` in order, then write the solution into the consequents.

        ``sample_weight`` (``s_i >= 0``, default all 1) scales each sample's squared error:
        ``G_t = λ G_{t-1} + s_t φ_t φ_tᵀ``, ``b_t = λ b_{t-1} + s_t φ_t y_t``.

        Shape: x ``(N, d)``; y ``(N,)``, ``(N, o)`` or ``(N, *batch, o)``; sample_weight ``(N,)``.
        Returns the coefficients ``(*batch, o, P)``.
        """
        model = self.model
        x, y = model.as_tensor(x), model.as_tensor(y)
        models = max(1, math.prod(model.batch_shape))
        check_training_memory(model, x.shape[0], models, least_squares=True, max_bytes=self.max_bytes)
        phi, _ = model.regressor(x)  # (N, *batch, P)
        ys = scaled_targets(model, x, y).expand(*phi.shape[:-1], model.o)  # (N, *batch, o)
        n = x.shape[0]
        w = self.lam ** torch.arange(n - 1, -1, -1, dtype=phi.dtype, device=phi.device)  # (N,): λ^{n-1-i}
        if sample_weight is not None:
            w = w * model.as_tensor(sample_weight).reshape(n)
        A = phi.movedim(0, -2)  # (*batch, N, P)
        Aw = A * w.unsqueeze(-1)
        self.G = self.lam ** n * self.G + Aw.mT @ A
        self.b = self.lam ** n * self.b + Aw.mT @ ys.movedim(0, -2)
        coef = torch.cholesky_solve(self.b, torch.linalg.cholesky(self.G)).transpose(-1, -2)  # (*batch, o, P)
        model.consequent.set_coefficients_(coef)
        self.seen += n
        return coef
