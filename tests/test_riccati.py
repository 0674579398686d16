"""Eq. (18): residual, definiteness, stabilisation, and the infeasible ρ of the paper."""
import math

import pytest
import torch

from neurofuzzy.control.riccati import (
    InfeasibleAttenuationError,
    attenuation_bound,
    riccati_residual,
    solve_attenuation_riccati,
    tracking_error_matrices,
)

Q10 = 10 * torch.eye(2, dtype=torch.float64)


def _hinf_norm_grid(kp, kv, q):
    """Independent γ*: brute-force sup over a dense frequency grid of |Q^½ (jωI − A)⁻¹ b|."""
    w = torch.logspace(-3, 4, 200001, dtype=torch.float64)
    s = 1j * w
    den = s * s + kv * s + kp  # (jωI − A)⁻¹ b = (1, s)ᵀ / (s² + k_v s + k_p)
    gain2 = q * (1 + w**2) / den.abs() ** 2
    return float(gain2.max().sqrt())


@pytest.mark.parametrize("rho", [0.05, 0.1, 0.5, 2.0, 50.0])
def test_residual_vanishes_and_solution_is_stabilising(rho):
    A, b = tracking_error_matrices(100.0, 65.0)
    P = solve_attenuation_riccati(A, b, Q10, rho)
    res = riccati_residual(P, A, b, Q10, rho)
    assert res.abs().max() < 1e-9
    assert torch.allclose(P, P.T)
    assert (torch.linalg.eigvalsh(P) > 0).all()
    closed = A + b @ b.T @ P / rho**2
    assert (torch.linalg.eigvals(closed).real < 0).all()


def test_paper_rho_half_matches_spec():
    A, b = tracking_error_matrices(100.0, 65.0)
    P = solve_attenuation_riccati(A, b, Q10, 0.5)
    expected = torch.tensor([[11.026, 0.0500], [0.0500, 0.0779]], dtype=torch.float64)
    assert torch.allclose(P, expected, atol=6e-4)


def test_gamma_star_matches_frequency_sweep():
    A, b = tracking_error_matrices(100.0, 65.0)
    gamma = float(attenuation_bound(A, b, Q10))
    assert gamma == pytest.approx(_hinf_norm_grid(100.0, 65.0, 10.0), rel=1e-6)
    assert gamma == pytest.approx(0.0489, abs=5e-5)


def test_paper_rho_001_is_refused_with_gamma_star():
    A, b = tracking_error_matrices(100.0, 65.0)
    with pytest.raises(InfeasibleAttenuationError) as info:
        solve_attenuation_riccati(A, b, Q10, 0.01)
    assert info.value.gamma_min == pytest.approx(0.0489, abs=5e-5)
    assert "0.0489" in str(info.value)
    assert isinstance(info.value, ValueError)


def test_just_above_gamma_star_is_feasible_and_below_is_not():
    A, b = tracking_error_matrices(100.0, 65.0)
    gamma = float(attenuation_bound(A, b, Q10))
    P = solve_attenuation_riccati(A, b, Q10, gamma * 1.01)
    assert riccati_residual(P, A, b, Q10, gamma * 1.01).abs().max() < 1e-8
    with pytest.raises(InfeasibleAttenuationError):
        solve_attenuation_riccati(A, b, Q10, gamma * 0.99)


def test_batched_joints_and_dtype_device_follow_A():
    A, b = tracking_error_matrices(torch.tensor([100.0, 50.0]), torch.tensor([65.0, 20.0]))
    P = solve_attenuation_riccati(A.float(), b, Q10, 0.5)
    assert P.shape == (2, 2, 2) and P.dtype == torch.float32
    for i in range(2):
        Pi = solve_attenuation_riccati(A[i], b, Q10, 0.5)
        assert torch.allclose(P[i].double(), Pi, rtol=1e-6)


def test_large_rho_tends_to_lyapunov_solution():
    A, b = tracking_error_matrices(100.0, 65.0)
    P = solve_attenuation_riccati(A, b, Q10, 1e4)
    lyap = P @ A + A.T @ P + Q10
    assert lyap.abs().max() < 1e-6


@pytest.mark.parametrize("rho", [0.0, -1.0, math.nan, math.inf])
def test_bad_rho_is_a_value_error(rho):
    A, b = tracking_error_matrices(100.0, 65.0)
    with pytest.raises(ValueError, match="rho"):
        solve_attenuation_riccati(A, b, Q10, rho)


def test_unstable_gains_are_refused():
    A, b = tracking_error_matrices(-1.0, 65.0)
    with pytest.raises(ValueError, match="Hurwitz"):
        solve_attenuation_riccati(A, b, Q10, 0.5)
