"""The Riccati-like attenuation equation (18) and its feasibility bound.

Eq. (18) of the paper, for each joint ``i``::

    P A + Aᵀ P + (1/ρ²) P b bᵀ P + Q = 0,        P = Pᵀ > 0

is the bounded-real (H∞) Riccati equation of the error system (15) with input
``b`` and output ``Q^{1/2} e``. A positive-definite, stabilising solution (one
for which ``A + (1/ρ²) b bᵀ P`` is Hurwitz) exists if and only if ``A`` is
Hurwitz and ``ρ > γ* = sup_ω ‖Q^{1/2} (jωI − A)⁻¹ b‖``. For ``ρ ≤ γ*`` the
Hamiltonian matrix has eigenvalues on the imaginary axis and there is no such
``P``: :func:`solve_attenuation_riccati` raises
:class:`InfeasibleAttenuationError` whose ``gamma_min`` is ``γ*``.

With the paper's ``Q = 10 I``, ``k_p = 100``, ``k_v = 65`` one gets
``γ* ≈ 0.0489``, so the paper's ``ρ = 0.01`` is infeasible (paper notes §3).

All computations run in float64 on the CPU (these are 2×2 design-time
problems); the result is returned in the dtype/device of ``A``.
"""
from __future__ import annotations

import torch

from ..errors import ConfigError, InfeasibleAttenuationError, ShapeError

__all__ = [
    "InfeasibleAttenuationError",
    "attenuation_bound",
    "riccati_residual",
    "solve_attenuation_riccati",
    "tracking_error_matrices",
]


def tracking_error_matrices(kp, kv, *, dtype=torch.float64, device=None):
    """``A_i = [[0, 1], [−k_p, −k_v]]`` and ``b = (0, 1)ᵀ`` of eq. (15).

    Shape:
        kp, kv: ``(*)`` (python floats or tensors) → ``A: (*, 2, 2)``, ``b: (2, 1)``.
    """
    kp = torch.as_tensor(kp, dtype=dtype, device=device)
    kv = torch.as_tensor(kv, dtype=dtype, device=device)
    kp, kv = torch.broadcast_tensors(kp, kv)
    A = torch.zeros(*kp.shape, 2, 2, dtype=dtype, device=device)
    A[..., 0, 1] = 1.0
    A[..., 1, 0] = -kp
    A[..., 1, 1] = -kv
    b = torch.tensor([[0.0], [1.0]], dtype=dtype, device=device)
    return A, b


def _hamiltonian(A, b, Q, rho):
    """Hamiltonian of (18): ``[[A, b bᵀ/ρ²], [−Q, −Aᵀ]]``. Shape ``(*, 2k, 2k)``."""
    bbT = (b @ b.transpose(-1, -2)).expand_as(A) / rho**2
    top = torch.cat([A, bbT], dim=-1)
    bottom = torch.cat([-Q.expand_as(A), -A.transpose(-1, -2)], dim=-1)
    return torch.cat([top, bottom], dim=-2)


def _as64(A, b, Q):
    A64 = torch.as_tensor(A).detach().to("cpu", torch.float64)
    b64 = torch.as_tensor(b).detach().to("cpu", torch.float64)
    Q64 = torch.as_tensor(Q).detach().to("cpu", torch.float64)
    if A64.shape[-1] != A64.shape[-2]:
        raise ShapeError(f"A must have shape (*, k, k), got {tuple(A64.shape)}")
    k = A64.shape[-1]
    if b64.dim() == 1:
        b64 = b64[:, None]
    if b64.shape[-2:] != (k, 1):
        raise ShapeError(f"b must have shape (k, 1) = ({k}, 1), got {tuple(b64.shape)}")
    if Q64.shape[-2:] != (k, k):
        raise ShapeError(f"Q must have shape (*, k, k) = (*, {k}, {k}), got {tuple(Q64.shape)}")
    Q64 = Q64.expand_as(A64) if Q64.dim() < A64.dim() else Q64
    A64 = A64.expand(torch.broadcast_shapes(A64.shape, Q64.shape))
    return A64, b64, Q64


def _imaginary_axis_eigs(A, b, Q, gamma, tol=1e-9):
    """True where the Hamiltonian at ``ρ = γ`` has an eigenvalue on the imaginary axis."""
    eig = torch.linalg.eigvals(_hamiltonian(A, b, Q, gamma))
    scale = 1.0 + eig.abs().amax(dim=-1, keepdim=True)
    return (eig.real.abs() < tol * scale).any(dim=-1)


def _check_hurwitz(A):
    eig = torch.linalg.eigvals(A)
    if not bool((eig.real < 0).all()):
        raise ConfigError(
            "A must be Hurwitz (k_p > 0 and k_v > 0 in eq. 15); its eigenvalues are "
            f"{eig.flatten().tolist()}"
        )


def attenuation_bound(A, b, Q, *, rtol: float = 1e-10) -> torch.Tensor:
    """``γ* = sup_ω ‖Q^{1/2}(jωI − A)⁻¹ b‖``: the smallest ρ that (18) can reach.

    Computed by bisection on the Hamiltonian test (``ρ > γ*`` iff the
    Hamiltonian of (18) has no imaginary-axis eigenvalue), to relative
    tolerance ``rtol``.

    Shape:
        A: ``(*, k, k)``, b: ``(k, 1)``, Q: ``(*, k, k)`` → ``γ*: (*)`` (float64, CPU).

    Examples:
        >>> from neurofuzzy.control.riccati import tracking_error_matrices
        >>> A, b = tracking_error_matrices(100.0, 65.0)  # the paper's gains
        >>> round(float(neurofuzzy.attenuation_bound(A, b, 10 * torch.eye(2, dtype=torch.float64))), 4)
        0.0489
    """
    A, b, Q = _as64(A, b, Q)
    _check_hurwitz(A)
    batch = A.shape[:-2]
    lo = torch.zeros(batch, dtype=torch.float64)
    hi = torch.ones(batch, dtype=torch.float64)
    # Grow the upper bracket until it is feasible everywhere.
    for _ in range(200):
        bad = _imaginary_axis_eigs(A, b, Q, hi[..., None, None])
        if not bool(bad.any()):
            break
        hi = torch.where(bad, hi * 2.0, hi)
    while bool(((hi - lo) > rtol * hi).any()):
        mid = 0.5 * (lo + hi)
        bad = _imaginary_axis_eigs(A, b, Q, mid[..., None, None])
        lo = torch.where(bad, mid, lo)
        hi = torch.where(bad, hi, mid)
    return hi


def riccati_residual(P, A, b, Q, rho) -> torch.Tensor:
    """``P A + Aᵀ P + (1/ρ²) P b bᵀ P + Q`` of eq. (18). Shape ``(*, k, k)``."""
    b = b.to(P)
    if b.dim() == 1:
        b = b[:, None]
    Pb = P @ b
    return P @ A + A.transpose(-1, -2) @ P + (Pb @ Pb.transpose(-1, -2)) / rho**2 + Q


def solve_attenuation_riccati(A, b, Q, rho, *, atol: float = 1e-8) -> torch.Tensor:
    """Solve eq. (18) ``P A + Aᵀ P + (1/ρ²) P b bᵀ P + Q = 0`` for the stabilising P.

    The stable invariant subspace ``[X₁; X₂]`` of the Hamiltonian
    ``[[A, b bᵀ/ρ²], [−Q, −Aᵀ]]`` gives ``P = X₂ X₁⁻¹``. The result is checked:
    residual below ``atol·(1 + ‖Q‖)``, symmetric positive definite, and
    ``A + (1/ρ²) b bᵀ P`` Hurwitz.

    Raises:
        InfeasibleAttenuationError: ``ρ ≤ γ*`` (message and ``.gamma_min`` give γ*).
        ValueError: ``A`` not Hurwitz, ``ρ ≤ 0``, bad shapes, or a solution that
            fails the checks.

    Shape:
        A: ``(*, k, k)``, b: ``(k, 1)``, Q: ``(k, k)`` or ``(*, k, k)``, rho: float
        → ``P: (*, k, k)`` in A's dtype and device.

    Examples:
        >>> from neurofuzzy.control.riccati import riccati_residual, tracking_error_matrices
        >>> A, b = tracking_error_matrices(100.0, 65.0)
        >>> Q = 10 * torch.eye(2, dtype=torch.float64)
        >>> P = neurofuzzy.solve_attenuation_riccati(A, b, Q, 0.5)
        >>> P.shape, bool((torch.linalg.eigvalsh(P) > 0).all()), torch.allclose(P, P.T)
        (torch.Size([2, 2]), True, True)
        >>> float(riccati_residual(P, A, b, Q, 0.5).abs().max()) < 1e-8
        True
    """
    rho = float(rho)
    out_dtype = A.dtype if isinstance(A, torch.Tensor) and A.is_floating_point() else torch.float64
    out_device = A.device if isinstance(A, torch.Tensor) else None
    if not rho > 0 or rho != rho or rho == float("inf"):
        raise ConfigError(f"rho must be a finite positive number, got {rho}")
    A, b, Q = _as64(A, b, Q)
    _check_hurwitz(A)
    if not bool(torch.allclose(Q, Q.transpose(-1, -2))) or not bool(
        (torch.linalg.eigvalsh(Q) > 0).all()
    ):
        raise ConfigError("Q must be symmetric positive definite (Q_i > 0 in eq. 18)")
    gamma = attenuation_bound(A, b, Q)
    if bool((rho <= gamma * (1 + 1e-9)).any()):
        raise InfeasibleAttenuationError(rho, float(gamma.max()))

    k = A.shape[-1]
    H = _hamiltonian(A, b, Q, rho)
    eigval, eigvec = torch.linalg.eig(H)  # (*, 2k), (*, 2k, 2k)
    order = torch.argsort(eigval.real, dim=-1)[..., :k]  # k stable eigenvalues
    X = torch.gather(eigvec, -1, order[..., None, :].expand(*eigvec.shape[:-1], k))
    X1, X2 = X[..., :k, :], X[..., k:, :]
    P = torch.linalg.solve(X1.transpose(-1, -2), X2.transpose(-1, -2)).transpose(-1, -2).real
    P = 0.5 * (P + P.transpose(-1, -2))

    res = riccati_residual(P, A, b, Q, rho)
    scale = 1.0 + torch.linalg.matrix_norm(Q).max()
    if float(res.abs().max()) > atol * scale:
        raise ConfigError(f"Riccati solution failed its residual check (max |residual| = {float(res.abs().max()):.3g})")
    if not bool((torch.linalg.eigvalsh(P) > 0).all()):
        raise ConfigError("Riccati solution is not positive definite")
    closed = A + (b @ b.transpose(-1, -2)) @ P / rho**2
    if not bool((torch.linalg.eigvals(closed).real < 0).all()):
        raise ConfigError("Riccati solution is not stabilising")
    return P.to(device=out_device, dtype=out_dtype)
