"""ridge="gcv": the consequents' penalty chosen by generalised cross-validation."""
import pytest
import torch

from neurofuzzy.fuzzy.tsk import least_squares_, tsk_from_data
from neurofuzzy.fuzzy.tsk.ridge import GCV_GRID, gcv_solve
from neurofuzzy.fuzzy.tsk.training import _solve, check_ridge

D64 = torch.float64


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_gcv_picks_the_grid_minimum_of_the_explicit_score_and_solves_at_it(seed):
    """Against the definition: GCV(λ) = N |(I - H) y|² / (N - tr H)² with H = A (AᵀA + λI)⁻¹ Aᵀ formed
    explicitly for every grid value; the chosen λ is its minimiser and the coefficients are the ridge
    solution at that λ; a batch of problems gives each its own choice."""
    g = torch.Generator().manual_seed(seed)
    A = torch.randn(3, 40, 12, generator=g, dtype=D64)
    Y = A @ torch.randn(3, 12, 2, generator=g, dtype=D64) + 0.5 * torch.randn(3, 40, 2, generator=g, dtype=D64)
    coef, lam = gcv_solve(A, Y)
    for b in range(3):
        a, y = A[b], Y[b]
        smax2 = torch.linalg.svdvals(a).max().square()
        scores = []
        for r in GCV_GRID:
            H = a @ torch.linalg.solve(a.T @ a + r * smax2 * torch.eye(12, dtype=D64), a.T)
            scores.append(40 * ((y - H @ y).square().sum()) / (40 - torch.trace(H)) ** 2)
        k = int(torch.stack(scores).argmin())
        assert float(lam[b]) == pytest.approx(GCV_GRID[k] * float(smax2), rel=1e-12)
        torch.testing.assert_close(coef[b], _solve(a, y, float(lam[b])), rtol=1e-9, atol=1e-10)
        torch.testing.assert_close(gcv_solve(a, y)[0], coef[b], rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_gcv_smooths_a_model_that_would_interpolate_noise(seed):
    """40 labels on 60 noisy samples of sin: the near-unpenalised fit chases the noise, the GCV fit is closer
    to the noiseless function on a fine grid."""
    g = torch.Generator().manual_seed(seed)
    x = torch.rand(60, 1, generator=g, dtype=D64) * 6
    y = torch.sin(x[:, 0]) + 0.3 * torch.randn(60, generator=g, dtype=D64)
    xt = torch.linspace(0.1, 5.9, 400, dtype=D64)[:, None]
    err = {}
    for ridge in (1e-9, "gcv"):
        m = tsk_from_data(x, y, num_labels=40)
        least_squares_(m, x, y, ridge=ridge)
        with torch.no_grad():
            err[ridge] = float((m(xt)[:, 0] - torch.sin(xt[:, 0])).square().mean().sqrt())
    assert err["gcv"] < 0.7 * err[1e-9]


def test_gcv_is_the_one_string_ridge_accepts():
    assert check_ridge("gcv") == "gcv" and check_ridge(0) == 0.0
    with pytest.raises(ValueError, match="or 'gcv'"):
        check_ridge("loo")
