"""Pure functions of neurofuzzy.fuzzy.functional: exact properties and float64 gradcheck."""
import pytest
import torch
from torch.autograd import gradcheck

from neurofuzzy.fuzzy import functional as Fn
from neurofuzzy.errors import ConfigError, SingularGainError

D64 = torch.float64


def _rand(*shape, lo=0.05, hi=0.95):
    return (torch.rand(*shape, dtype=D64) * (hi - lo) + lo).requires_grad_()


def test_rule_ordering_row_major():
    d, L = 3, 4
    mu = torch.rand(2, d, L, dtype=D64)
    g = Fn.rule_firing(mu)
    assert g.shape == (2, L ** d)
    for labels in [(0, 0, 0), (1, 2, 3), (3, 0, 1), (2, 3, 3)]:
        j = labels[0] * L * L + labels[1] * L + labels[2]
        expect = mu[:, 0, labels[0]] * mu[:, 1, labels[1]] * mu[:, 2, labels[2]]
        torch.testing.assert_close(g[:, j], expect)


def test_min_tnorm():
    mu = torch.rand(5, 2, 3, dtype=D64)
    g = Fn.rule_firing(mu, "min")
    torch.testing.assert_close(g[:, 1 * 3 + 2], torch.minimum(mu[:, 0, 1], mu[:, 1, 2]))
    with pytest.raises(ConfigError):
        Fn.rule_firing(mu, "max")


def test_normalize_sums_to_one_and_zero_guard():
    g = torch.rand(4, 16, dtype=D64)
    torch.testing.assert_close(Fn.normalize_firing(g).sum(-1), torch.ones(4, dtype=D64))
    z = torch.zeros(2, 16, dtype=D64, requires_grad=True)
    out = Fn.normalize_firing(z)
    out.sum().backward()
    assert bool((out == 0).all()) and bool(torch.isfinite(z.grad).all())


def test_spread_regressor_identity_and_endpoints():
    g = _rand(50)
    torch.testing.assert_close(Fn.spread_regressor(g), g * torch.sqrt(1 / g - 1))
    e = torch.tensor([0.0, 1.0], dtype=D64, requires_grad=True)
    f = Fn.spread_regressor(e)
    f.sum().backward()
    assert f.tolist() == [0.0, 0.0] and e.grad.tolist() == [0.0, 0.0]
    f_hat = Fn.consequent_regressor(g)
    torch.testing.assert_close(f_hat, torch.cat([-g, Fn.spread_regressor(g)]))


def test_credits_one_alpha_zero_gives_centres():
    c_u, g = torch.randn(3, 2, 8, dtype=D64), _rand(3, 8)
    out = Fn.singleton_consequents(c_u, torch.zeros_like(c_u), torch.ones_like(c_u), g)
    torch.testing.assert_close(out, c_u)


def test_consequent_sum_is_minus_theta_dot_fhat_and_eq10_reparam():
    n, m = 2, 9
    theta_c, alpha, g = torch.randn(n, m, dtype=D64), torch.randn(n, m, dtype=D64), _rand(m)
    F = Fn.consequent_sum(theta_c, alpha, g)
    theta_ca = torch.cat([theta_c, alpha], -1)  # (n, 2m)
    torch.testing.assert_close(F, -(theta_ca @ Fn.consequent_regressor(g)))
    # eq. (6) numerator with β = 1/ω equals F with α_layer = ½ α_(10)
    omega_ii = torch.rand(n, m, dtype=D64) + 0.5
    c_u = theta_c / omega_ii
    cbar = Fn.singleton_consequents(c_u, 2 * alpha, 1 / omega_ii, g)
    torch.testing.assert_close((omega_ii * g * cbar).sum(-1), F)


def test_takagi_sugeno_equal_gains():
    e, qdd = torch.randn(4, 2, 2, dtype=D64), torch.randn(4, 2, dtype=D64)
    a = torch.tensor([100.0, 65.0], dtype=D64)
    gains = a.expand(4, 2, 3, 2)
    ge = torch.softmax(torch.randn(4, 2, 3, dtype=D64), -1)  # eq. (9)
    expect = qdd - (e * a).sum(-1)
    torch.testing.assert_close(Fn.takagi_sugeno_output(e, qdd, gains, ge), expect)
    torch.testing.assert_close(Fn.takagi_sugeno_output(e, qdd, a.expand(2, 1, 2)), expect)
    with pytest.raises(ConfigError):
        Fn.takagi_sugeno_output(e, qdd, gains)


def test_gain_matrix_and_centre_average():
    n, m = 3, 7
    omega, g, C = torch.randn(5, n, n, m, dtype=D64), _rand(5, m), torch.randn(n, n, dtype=D64)
    D = Fn.gain_matrix(omega, g, C)
    torch.testing.assert_close(D[2, 0, 1], omega[2, 0, 1] @ g[2] + C[0, 1])
    cbar = torch.randn(5, n, m, dtype=D64)
    u = Fn.centre_average(omega, g, cbar)
    den = (omega * g[:, None, None, :]).sum(-1)
    num = torch.stack([(omega[:, i, i] * g * cbar[:, i]).sum(-1) for i in range(n)], -1)
    torch.testing.assert_close(den @ u.unsqueeze(-1), num.unsqueeze(-1))


def test_solve_gain_singular_raise_and_nan():
    D = torch.eye(2, dtype=D64).repeat(4, 1, 1)
    D[2] = torch.ones(2, 2, dtype=D64)  # the paper's C alone: singular
    rhs = torch.randn(4, 2, dtype=D64)
    with pytest.raises(SingularGainError, match=r"\(2,\)"):
        Fn.solve_gain(D, rhs)
    D.requires_grad_()
    u = Fn.solve_gain(D, rhs, on_singular="nan")
    assert bool(u[2].isnan().all()) and bool(torch.isfinite(u[[0, 1, 3]]).all())
    torch.testing.assert_close(u[[0, 1, 3]], rhs[[0, 1, 3]])
    u[[0, 1, 3]].sum().backward()
    assert bool(torch.isfinite(D.grad).all())
    Dn = torch.eye(2, dtype=D64).repeat(2, 1, 1)
    Dn[1, 0, 0] = float("nan")
    assert Fn.solve_gain(Dn, rhs[:2], on_singular="nan")[1].isnan().all()
    with pytest.raises(ConfigError):
        Fn.solve_gain(D, rhs, on_singular="ignore")


def test_gradcheck_all_ops():
    n, m = 2, 16
    mu = _rand(3, 2, 4)
    assert gradcheck(Fn.rule_firing, (mu,))
    assert gradcheck(lambda t: Fn.rule_firing(t, "min"), (mu,))
    g = _rand(3, m)
    assert gradcheck(Fn.normalize_firing, (g,))
    assert gradcheck(Fn.spread_regressor, (g,))
    assert gradcheck(Fn.consequent_regressor, (g,))
    th, al = torch.randn(n, m, dtype=D64, requires_grad=True), torch.randn(n, m, dtype=D64, requires_grad=True)
    assert gradcheck(Fn.consequent_sum, (th, al, g))
    assert gradcheck(Fn.singleton_consequents, (th, al, _rand(n, m), g))
    om, C = torch.randn(n, n, m, dtype=D64, requires_grad=True), torch.eye(n, dtype=D64) * 3
    assert gradcheck(lambda o, gg: Fn.gain_matrix(o, gg, C), (om, g))
    D = (torch.randn(3, n, n, dtype=D64) + 3 * torch.eye(n, dtype=D64)).requires_grad_()
    rhs = torch.randn(3, n, dtype=D64, requires_grad=True)
    assert gradcheck(Fn.solve_gain, (D, rhs))
    assert gradcheck(lambda a, b: Fn.solve_gain(a, b, on_singular="nan"), (D, rhs))
    e, qdd = torch.randn(3, n, 2, dtype=D64, requires_grad=True), torch.randn(3, n, dtype=D64, requires_grad=True)
    gains = torch.randn(n, 3, 2, dtype=D64, requires_grad=True)
    assert gradcheck(Fn.takagi_sugeno_output, (e, qdd, gains, _rand(3, n, 3)))
    x = torch.randn(3, 2, dtype=D64, requires_grad=True)
    c, w = torch.randn(2, 3, dtype=D64, requires_grad=True), _rand(2, 3, lo=0.5, hi=1.5)
    for f in (Fn.gaussian_membership, Fn.partition_bell_membership, Fn.sigmoid_membership):
        assert gradcheck(f, (x, c, w))
    assert gradcheck(Fn.generalized_bell_membership, (x, c, w, _rand(2, 3, lo=0.5, hi=2.0)))


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_dtypes(dtype):
    mu = torch.rand(2, 4, 3, dtype=dtype)
    g = Fn.normalize_firing(Fn.rule_firing(mu))
    F = Fn.consequent_sum(torch.randn(2, 81, dtype=dtype), torch.randn(2, 81, dtype=dtype), g)
    D = Fn.gain_matrix(torch.randn(2, 2, 81, dtype=dtype), g, torch.eye(2, dtype=dtype) * 5)
    assert Fn.solve_gain(D, F).dtype == dtype
