"""Least-squares initial parameters, eq. (28) of Sec. 5.2.

Element by element, ``ω_0,ik`` minimises
``E(ω_ik) = Σ_k |(G_0(x^{(k)}) − D(x^{(k)}, ω))_ik|² + λ |ω_ik|²`` with
``D_ik = ω_ikᵀ ĝ(x) + c_ik`` (eq. 12) and ``G_0 = M_0⁻¹`` from the nominal
parameters. With more rules than samples (the paper: 32 samples, 256 rules)
the problem is underdetermined; the small ridge ``λ`` picks the
minimum-norm-like solution.

The trap (paper notes §5): where the samples fire few rules, ``D ≈ C``. With the
paper's ``C = 1`` (all ones, singular) and trajectory-only samples, ``D`` is
nearly singular at the paper's initial state. Our default therefore

* samples the desired trajectory (the paper's 32 points over one period) *and*
  a cloud of points around it that covers the region the arm visits
  (Sec. 5.2 allows "points close to the desired trajectory"), and
* sets ``C`` to the mean of ``G_0`` over the samples (Sec. 5.2: "the bias
  matrix C can be selected ... to meet the bounds requirement of G"). A mean
  of positive-definite matrices is positive definite, so ``D`` stays
  invertible where no fitted rule fires.

``bias="paper"`` with ``region_samples=0`` gives the literal reading.

The same least squares fits ``θ_c`` to the nominal ``−f_0`` (prior knowledge,
"the same technique can also be used ... for f"); with ``α = 0``,
``F_i = θ_{c,i}ᵀ ĝ`` so the fit is linear too.
"""
from __future__ import annotations

from typing import NamedTuple

import torch

from ..errors import ConfigError

__all__ = ["SamplePoints", "ridge_fit", "sample_points", "fit_gain_matrix", "fit_consequents"]


class SamplePoints(NamedTuple):
    """Rule-input samples for eq. (28): ``x: (K, 2n)`` with ``x = (q, q̇)``."""

    x: torch.Tensor


def ridge_fit(basis: torch.Tensor, targets: torch.Tensor, ridge: float) -> torch.Tensor:
    """Minimum-norm ridge solution ``W = Φᵀ (Φ Φᵀ + λ I)⁻¹ Y`` of ``Φ W ≈ Y``.

    ``λ`` is relative to the mean diagonal of ``Φ Φᵀ``.

    Shape:
        basis Φ: ``(K, m)``; targets Y: ``(K, p)`` → ``W: (m, p)``.
    """
    gram = basis @ basis.T  # (K, K)
    lam = ridge * gram.diagonal().mean().clamp_min(torch.finfo(gram.dtype).tiny)
    eye = torch.eye(gram.shape[0], dtype=gram.dtype, device=gram.device)
    return basis.T @ torch.linalg.solve(gram + lam * eye, targets)


def sample_points(
    trajectory,
    *,
    period: float,
    trajectory_samples: int = 32,
    region_samples: int = 512,
    q_box: tuple[float, float] = (-2.0, 2.0),
    qd_box: tuple[float, float] = (-3.0, 3.0),
    generator: torch.Generator | None = None,
    dtype=torch.float64,
    device=None,
) -> SamplePoints:
    """The sample set ``{x^{(k)}}`` of eq. (28).

    ``trajectory_samples`` points evenly spaced on ``q_d(t)``, ``t ∈ [0, period)``
    (the paper: 32 over [0, 8]), plus ``region_samples`` points uniform in the
    box ``q ∈ q_box``, ``q̇ ∈ qd_box`` per joint (our default; set 0 for the
    paper's literal trajectory-only fit).

    Shape:
        → ``x: (trajectory_samples + region_samples, 2n)``.
    """
    ts = torch.arange(trajectory_samples, dtype=dtype, device=device) * (period / trajectory_samples)
    ref = trajectory(ts)
    xs = [torch.cat([ref.q, ref.qd], dim=-1)]  # (K1, 2n)
    n = ref.q.shape[-1]
    if region_samples > 0:
        u = torch.rand(region_samples, 2 * n, generator=generator, dtype=dtype)
        lo = torch.tensor([q_box[0]] * n + [qd_box[0]] * n, dtype=dtype)
        hi = torch.tensor([q_box[1]] * n + [qd_box[1]] * n, dtype=dtype)
        xs.append((lo + u * (hi - lo)).to(device))
    return SamplePoints(torch.cat(xs))


def fit_gain_matrix(
    basis: torch.Tensor,
    g0: torch.Tensor,
    *,
    bias: torch.Tensor | str = "mean",
    ridge: float = 1e-6,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Eq. (28): ``ω_0`` with ``D(x_k) = ω_0 ĝ(x_k) + C ≈ G_0(x_k)``, element by element.

    Args:
        basis: ``ĝ(x_k)``, ``(K, m)``.
        g0: ``G_0(x_k) = M_0(q_k)⁻¹``, ``(K, n, n)``.
        bias: ``"mean"`` (default: ``C`` = mean of ``G_0``), ``"paper"``
            (``C = 1``, Sec. 6) or an explicit ``(n, n)`` tensor.
        ridge: relative ridge ``λ``.

    Returns:
        ``(omega, C)`` with shapes ``(n, n, m)`` and ``(n, n)``.
    """
    K, n, _ = g0.shape
    if isinstance(bias, str):
        if bias == "mean":
            C = g0.mean(0)
        elif bias == "paper":
            C = torch.ones(n, n, dtype=g0.dtype, device=g0.device)
        else:
            raise ConfigError(f"bias must be 'mean', 'paper' or an (n, n) tensor, got {bias!r}")
    else:
        C = torch.as_tensor(bias, dtype=g0.dtype, device=g0.device).expand(n, n)
    W = ridge_fit(basis, (g0 - C).reshape(K, n * n), ridge)  # (m, n*n)
    return W.T.reshape(n, n, -1), C  # (n, n, m)


def fit_consequents(basis: torch.Tensor, f0: torch.Tensor, *, ridge: float = 1e-6) -> torch.Tensor:
    """``θ_c`` with ``F(x_k) = θ_cᵀ ĝ(x_k) ≈ −f_0(x_k)`` (prior knowledge, Sec. 5.2).

    Shape:
        basis: ``(K, m)``; f0: ``(K, n)`` → ``θ_c: (n, m)``.
    """
    return ridge_fit(basis, -f0, ridge).T

