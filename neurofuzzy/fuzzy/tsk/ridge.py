"""The ridge penalty of the consequents' least squares, chosen by generalised cross-validation.

With the premises fixed the consequents solve ``min_c |Φ c - y|² + λ |c|²``
(``Φ``: ``N × P``). From one thin SVD ``Φ = U S Vᵀ`` every ``λ`` is cheap: the
filter factors ``f_i = s_i² / (s_i² + λ)`` give the hat matrix's trace
``Σ f_i`` and the residual ``|y|² - |Uᵀy|² + Σ (1 - f_i)² (Uᵀy)_i²``, and
Golub, Heath & Wahba's (1979) score

    GCV(λ) = N · RSS(λ) / (N - Σ_i f_i)²

estimates the leave-one-out error without refitting. :func:`gcv_solve` scores
:data:`GCV_GRID` (``λ / s_max²`` from 1e-12 to 10, log-spaced) for each model of
a batch, summed over the outputs, and returns the minimiser's solution
``c = V diag(s_i / (s_i² + λ)) Uᵀ y``.

Shape symbols: ``N`` samples, ``P`` coefficients, ``o`` outputs, ``*`` models.
"""
from __future__ import annotations

import torch

__all__ = ["GCV_GRID", "gcv_solve"]

#: Candidate penalties relative to the largest squared singular value of ``Φ``.
GCV_GRID = tuple(10.0 ** (k / 2) for k in range(-24, 3))


def gcv_solve(A: torch.Tensor, Y: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Ridge solution at the GCV-chosen penalty, per model.

    Shape:
        A: ``(*, N, P)``; Y: ``(*, N, o)`` -> coef ``(*, P, o)``, the chosen ``λ`` ``(*,)``.
    """
    N = A.shape[-2]
    U, S, Vh = torch.linalg.svd(A, full_matrices=False)  # (*, N, k), (*, k), (*, k, P)
    b = U.mT @ Y  # (*, k, o)
    s2 = S.square()  # (*, k)
    grid = torch.tensor(GCV_GRID, dtype=A.dtype, device=A.device)
    lam = s2.amax(-1, keepdim=True).clamp_min(torch.finfo(A.dtype).tiny) * grid  # (*, G)
    f = s2.unsqueeze(-2) / (s2.unsqueeze(-2) + lam.unsqueeze(-1))  # (*, G, k)
    b2 = b.square().sum(-1).unsqueeze(-2)  # (*, 1, k), summed over outputs
    outside = (Y.square().sum((-1, -2)) - b2.sum(-1).squeeze(-1)).clamp_min(0.0)  # (*,): |y|² - |Uᵀy|²
    rss = outside.unsqueeze(-1) + ((1.0 - f).square() * b2).sum(-1)  # (*, G)
    dof = (N - f.sum(-1)).clamp_min(torch.finfo(A.dtype).eps)  # (*, G)
    best = (N * rss / dof.square()).argmin(-1, keepdim=True)  # (*, 1)
    chosen = lam.gather(-1, best)  # (*, 1)
    d = S / (s2 + chosen)  # (*, k)
    return Vh.mT @ (d.unsqueeze(-1) * b), chosen.squeeze(-1)
