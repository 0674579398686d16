"""Training a TSK model: Adam on every parameter, or Jang's hybrid learning.

Hybrid learning (Jang 1993): each epoch, the forward pass fixes the premises
and solves the consequents by least squares (the output is linear in them,
:meth:`TSK.regressor`); the backward pass then takes one gradient step on the
premises (the membership parameters) with the consequents fixed. We take that
step with Adam instead of Jang's steepest descent with step-size heuristics,
and finish with one more least-squares solve.

Both methods train the ``batch_shape`` independent models of one
:class:`~neurofuzzy.tsk.TSK` in one program: the loss is the sum of the
models' mean squared errors, so each model gets its own gradient (Adam's
moments are elementwise) and its own least-squares solve.

Every epoch records each model's training RMSE, optionally a validation RMSE,
the wall time so far and the number of samples that fire no rule (the
:class:`~neurofuzzy.tsk.guards.ZeroFiringWarning` is raised once at the end if
any did).

Shape symbols: ``N`` samples, ``d`` inputs, ``o`` outputs, ``P`` consequent
coefficients per output, ``B`` models.
"""
from __future__ import annotations

import dataclasses
import time
from typing import Callable, Optional

import torch

from ..errors import ConfigError
from .guards import warn_zero_firing
from .model import TSK

__all__ = ["History", "least_squares_", "fit_adam", "fit_hybrid", "rmse"]


@dataclasses.dataclass
class History:
    """Per-epoch record of a fit (tensors ``(epochs, *batch_shape)``)."""

    train_rmse: list = dataclasses.field(default_factory=list)
    val_rmse: list = dataclasses.field(default_factory=list)
    wall_s: list = dataclasses.field(default_factory=list)
    no_rule_samples: list = dataclasses.field(default_factory=list)

    def stacked(self, name: str) -> torch.Tensor:
        return torch.stack([torch.as_tensor(v) for v in getattr(self, name)])


def _targets(model: TSK, x: torch.Tensor, y: torch.Tensor) -> torch.Tensor:
    """``y`` as ``(N, *batch, o)`` (broadcast over the models)."""
    y = y.reshape(y.shape[0], *y.shape[1:]) if y.dim() > 1 else y.unsqueeze(-1)
    if y.dim() == 2 and len(model.batch_shape):
        y = y.reshape(y.shape[0], *(1,) * len(model.batch_shape), y.shape[-1])
    if y.shape[0] != x.shape[0] or y.shape[-1] != model.o:
        raise ConfigError(f"y must have shape (N, o) = ({x.shape[0]}, {model.o}) or (N, *batch_shape, o), "
                          f"got {tuple(y.shape)}")
    return y.to(model.consequent.theta.dtype)


def rmse(model: TSK, x: torch.Tensor, y: torch.Tensor) -> torch.Tensor:
    """Root mean squared error of each model. Shape: ``-> (*batch_shape,)``."""
    with torch.no_grad():
        err = model(x) - _targets(model, x, y)  # (N, *batch, o)
        return err.square().mean(-1).mean(0).sqrt()


def _mse_sum(model: TSK, x: torch.Tensor, yt: torch.Tensor) -> torch.Tensor:
    return (model(x) - yt).square().mean(-1).mean(0).sum()


@torch.no_grad()
def least_squares_(model: TSK, x: torch.Tensor, y: torch.Tensor, ridge: float = 1e-9) -> int:
    """Set the consequents to the least-squares fit for the current premises (per model).

    Solves ``min |Φ c - (y - y_offset)/y_scale|² + ridge |c|²`` by a Cholesky
    factor of ``ΦᵀΦ + ridge I`` with two refinement steps on the residual of
    the original system (semi-normal equations; about 3× faster than QR on the
    CPU, batched or not, and as accurate here); where the factorisation fails
    (rank-deficient without ridge), by LAPACK's SVD-based ``gelsd``. Returns
    the number of samples that fire no rule (summed over models).
    """
    yt = (_targets(model, x, y) - model.y_offset) / model.y_scale  # (N, *batch, o)
    phi, f = model.regressor(x)  # (N, *batch, P)
    A = phi.movedim(0, -2)  # (*batch, N, P)
    Y = yt.expand(*phi.shape[:-1], model.o).movedim(0, -2)  # (*batch, N, o)
    P = A.shape[-1]
    eye = torch.eye(P, dtype=A.dtype, device=A.device)
    G = A.mT @ A + ridge * eye  # (*batch, P, P)
    L, info = torch.linalg.cholesky_ex(G)
    if bool((info == 0).all()):
        coef = torch.cholesky_solve(A.mT @ Y, L)  # (*batch, P, o)
        for _ in range(2):  # refinement with the residual of the original system (semi-normal equations)
            coef = coef + torch.cholesky_solve(A.mT @ (Y - A @ coef) - ridge * coef, L)
    else:  # rank-deficient without ridge: LAPACK's least squares on the augmented system
        Aa = torch.cat([A, (ridge ** 0.5 * eye).expand(*A.shape[:-2], P, P)], -2)
        Ya = torch.cat([Y, torch.zeros(*Y.shape[:-2], P, model.o, dtype=Y.dtype, device=Y.device)], -2)
        coef = torch.linalg.lstsq(Aa, Ya, driver="gelsd" if A.device.type == "cpu" else None).solution
    model.consequent.set_coefficients_(coef.transpose(-1, -2))
    return int(f.no_rule.sum())


def _record(h: History, model, x, y, x_val, y_val, t0, no_rule) -> None:
    h.train_rmse.append(rmse(model, x, y))
    if x_val is not None:
        h.val_rmse.append(rmse(model, x_val, y_val))
    h.wall_s.append(time.perf_counter() - t0)
    h.no_rule_samples.append(no_rule)


def fit_hybrid(model: TSK, x: torch.Tensor, y: torch.Tensor, *, epochs: int = 100, lr: float = 0.01,
               ridge: float = 1e-9, x_val: Optional[torch.Tensor] = None, y_val: Optional[torch.Tensor] = None,
               callback: Optional[Callable[[int, History], bool]] = None, log_every: int = 1) -> History:
    """Jang's hybrid learning (module docstring). ``callback(epoch, history)`` returning True stops early.

    The history is recorded every ``log_every`` epochs (0: only after the last
    one; the callback runs when a record is made) and after the final solve.

    Shape: x ``(N, d)``; y ``(N,)``, ``(N, o)`` or ``(N, *batch, o)``.
    """
    if epochs < 0:
        raise ConfigError(f"epochs must be >= 0, got {epochs}")
    yt = _targets(model, x, y)
    opt = torch.optim.Adam(model.premise_parameters(), lr=lr)
    h, t0 = History(), time.perf_counter()
    for epoch in range(epochs):
        no_rule = least_squares_(model, x, y, ridge)
        opt.zero_grad()
        _mse_sum(model, x, yt).backward()
        opt.step()
        if log_every and (epoch + 1) % log_every == 0:
            _record(h, model, x, y, x_val, y_val, t0, no_rule)
            if callback is not None and callback(epoch, h):
                break
    no_rule = least_squares_(model, x, y, ridge)
    _record(h, model, x, y, x_val, y_val, t0, no_rule)
    warn_zero_firing(no_rule, x.shape[0] * max(1, int(torch.Size(model.batch_shape).numel())),
                     model.consequent.theta.dtype)
    return h


def fit_adam(model: TSK, x: torch.Tensor, y: torch.Tensor, *, epochs: int = 100, lr: float = 0.01,
             batch_size: Optional[int] = None, seed: int = 0, x_val: Optional[torch.Tensor] = None,
             y_val: Optional[torch.Tensor] = None, callback: Optional[Callable[[int, History], bool]] = None,
             log_every: int = 1) -> History:
    """Adam on every parameter (premises and consequents), full batch or mini-batches of ``batch_size``.

    The history is recorded every ``log_every`` epochs and after the last (0: only after the last).

    Mini-batches are drawn by a generator seeded with ``seed`` (the same
    permutation for every model of the batch).
    """
    if epochs < 0:
        raise ConfigError(f"epochs must be >= 0, got {epochs}")
    yt = _targets(model, x, y)
    opt = torch.optim.Adam(model.parameters(), lr=lr)
    gen = torch.Generator().manual_seed(int(seed))
    N = x.shape[0]
    bs = N if batch_size is None else int(batch_size)
    h, t0 = History(), time.perf_counter()
    for epoch in range(epochs):
        perm = torch.randperm(N, generator=gen).to(x.device) if bs < N else None
        for i in range(0, N, bs):
            idx = None if perm is None else perm[i:i + bs]
            xb, yb = (x, yt) if idx is None else (x[idx], yt[idx])
            opt.zero_grad()
            _mse_sum(model, xb, yb).backward()
            opt.step()
        last = epoch == epochs - 1
        if last or (log_every and (epoch + 1) % log_every == 0):
            with torch.no_grad():
                no_rule = int(model.fire(x).no_rule.sum())
            _record(h, model, x, y, x_val, y_val, t0, no_rule)
            if callback is not None and callback(epoch, h):
                break
    if h.no_rule_samples:
        warn_zero_firing(h.no_rule_samples[-1], N * max(1, int(torch.Size(model.batch_shape).numel())),
                         model.consequent.theta.dtype)
    return h
