"""k-means and fuzzy c-means, batched over independent models, for rule-base initialisation.

One rule per cluster: the cluster centres are the rules' label centres and the
per-input spread of each cluster sets the label widths. Both algorithms run on
``batch_shape`` independent initialisations at once (one per model, e.g. one
per seed), drawn from one seeded generator, so a seed reproduces them exactly.
They are written here in torch rather than taken from scikit-learn because
scikit-learn is an optional extra and works on one model at a time.

Shape symbols: ``N`` samples, ``d`` inputs, ``R`` clusters (rules), ``B``
models (``batch_shape``).
"""
from __future__ import annotations

import math
from typing import NamedTuple, Sequence

import torch

from ...errors import ConfigError

__all__ = ["Clusters", "kmeans", "fuzzy_cmeans", "CLUSTERINGS"]


class Clusters(NamedTuple):
    """Result of a clustering.

    Shape:
        centres, spreads: ``(*batch_shape, R, d)``; weights: ``(*batch_shape, N, R)``
        (0/1 for k-means, memberships for fuzzy c-means).
    """

    centres: torch.Tensor
    spreads: torch.Tensor
    weights: torch.Tensor


def _check(x: torch.Tensor, R: int) -> None:
    if x.dim() != 2 or not x.is_floating_point():
        raise ConfigError(f"clustering data must be a floating (N, d) tensor, got {tuple(x.shape)} {x.dtype}")
    if not 1 <= R <= x.shape[0]:
        raise ConfigError(f"number of clusters must be in [1, N] = [1, {x.shape[0]}], got {R}")


def _plus_plus(x: torch.Tensor, R: int, batch: int, gen: torch.Generator) -> torch.Tensor:
    """k-means++ seeding for ``batch`` models at once. Shape: ``(N, d) -> (batch, R, d)``."""
    N = x.shape[0]
    first = torch.randint(N, (batch,), generator=gen, device=x.device)
    centres = [x[first]]  # (batch, d)
    d2 = ((x.unsqueeze(0) - centres[0].unsqueeze(1)) ** 2).sum(-1)  # (batch, N)
    for _ in range(1, R):
        p = d2 / d2.sum(-1, keepdim=True).clamp_min(torch.finfo(x.dtype).tiny)
        p = torch.where(d2.sum(-1, keepdim=True) > 0, p, torch.full_like(p, 1.0 / N))
        idx = torch.multinomial(p, 1, generator=gen).squeeze(-1)  # (batch,)
        centres.append(x[idx])
        d2 = torch.minimum(d2, ((x.unsqueeze(0) - centres[-1].unsqueeze(1)) ** 2).sum(-1))
    return torch.stack(centres, 1)  # (batch, R, d)


def _spreads(x: torch.Tensor, w: torch.Tensor, centres: torch.Tensor, floor: float) -> torch.Tensor:
    """Weighted per-input standard deviation of each cluster, at least ``floor`` × the data's.

    Shape: x ``(N, d)``, w ``(batch, N, R)``, centres ``(batch, R, d)`` -> ``(batch, R, d)``.
    """
    mass = w.sum(1).unsqueeze(-1)  # (batch, R, 1)
    var = torch.einsum("bnr,bnrd->brd", w, (x.unsqueeze(0).unsqueeze(2) - centres.unsqueeze(1)) ** 2)
    var = var / mass.clamp_min(torch.finfo(x.dtype).tiny)
    lo = floor * x.std(0).clamp_min(torch.finfo(x.dtype).eps)  # (d,)
    return torch.maximum(var.sqrt(), lo)


def kmeans(x: torch.Tensor, R: int, *, batch_shape: Sequence[int] = (), seed: int = 0, iters: int = 100,
           spread_floor: float = 0.05) -> Clusters:
    """Lloyd's k-means with k-means++ seeding, for ``batch_shape`` models at once.

    Stops when no assignment changes (or after ``iters``). An emptied cluster
    keeps its previous centre.

    Shape:
        x: ``(N, d)`` -> :class:`Clusters` with leading ``batch_shape``.
    """
    _check(x, R)
    batch = math.prod(batch_shape)
    gen = torch.Generator(device=x.device).manual_seed(int(seed))
    c = _plus_plus(x, R, batch, gen)  # (batch, R, d)
    assign = None
    for _ in range(iters):
        new = torch.cdist(x.unsqueeze(0).expand(batch, -1, -1), c).argmin(-1)  # (batch, N)
        if assign is not None and bool((new == assign).all()):
            break
        assign = new
        w = torch.nn.functional.one_hot(assign, R).to(x.dtype)  # (batch, N, R)
        mass = w.sum(1).unsqueeze(-1)  # (batch, R, 1)
        c = torch.where(mass > 0, torch.einsum("bnr,nd->brd", w, x) / mass.clamp_min(1), c)
    w = torch.nn.functional.one_hot(assign, R).to(x.dtype)
    s = _spreads(x, w, c, spread_floor)
    return Clusters(*(t.reshape(*batch_shape, *t.shape[1:]) for t in (c, s, w)))


def fuzzy_cmeans(x: torch.Tensor, R: int, *, batch_shape: Sequence[int] = (), seed: int = 0, m: float = 2.0,
                 iters: int = 300, tol: float = 1e-6, spread_floor: float = 0.05) -> Clusters:
    """Bezdek's fuzzy c-means (fuzzifier ``m > 1``) from k-means++ centres, batched.

    Iterates ``u_nr ∝ |x_n - c_r|^(-2/(m-1))`` (rows sum to 1) and
    ``c_r = Σ_n u_nr^m x_n / Σ_n u_nr^m`` until the centres move less than ``tol``.
    Spreads are the ``u^m``-weighted standard deviations.

    Shape:
        x: ``(N, d)`` -> :class:`Clusters` with leading ``batch_shape``.
    """
    _check(x, R)
    if not m > 1:
        raise ConfigError(f"fuzzy c-means fuzzifier m must be > 1, got {m}")
    batch = math.prod(batch_shape)
    gen = torch.Generator(device=x.device).manual_seed(int(seed))
    c = _plus_plus(x, R, batch, gen)  # (batch, R, d)
    xb = x.unsqueeze(0).expand(batch, -1, -1)
    tiny = torch.finfo(x.dtype).tiny
    for _ in range(iters):
        d2 = torch.cdist(xb, c).square().clamp_min(tiny)  # (batch, N, R)
        u = torch.softmax(-torch.log(d2) / (m - 1), -1)  # u ∝ d2^(-1/(m-1))
        um = u ** m
        new = torch.einsum("bnr,nd->brd", um, x) / um.sum(1).unsqueeze(-1).clamp_min(tiny)
        moved = (new - c).abs().max()
        c = new
        if float(moved) < tol:
            break
    s = _spreads(x, um, c, spread_floor)
    return Clusters(*(t.reshape(*batch_shape, *t.shape[1:]) for t in (c, s, u)))


CLUSTERINGS = {"kmeans": kmeans, "fcm": fuzzy_cmeans}
