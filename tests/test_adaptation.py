"""Pure adaptation-law functions of Sec. 4 (the closed-loop properties are in test_controller)."""
import torch

from neurofuzzy.control.adaptation import (
    dead_zone,
    gradient_law,
    in_dead_zone,
    lyapunov_function,
    projection,
    regressor,
    symmetrise,
    tracking_signal,
)

torch.manual_seed(0)
B, n, m = 5, 2, 7
K = 2 + n
dt = torch.float64


def _rand(*shape):
    return torch.randn(*shape, dtype=dt)


def test_regressor_blocks():
    g, ft, u = _rand(B, m).abs(), _rand(B, m).abs(), _rand(B, n)
    w = regressor(g, ft, u)
    assert w.shape == (B, K, m)
    assert torch.equal(w[:, 0], -g) and torch.equal(w[:, 1], ft)
    for k in range(n):
        assert torch.allclose(w[:, 2 + k], g * u[:, k : k + 1])


def test_tracking_signal_is_bT_P_e():
    P = torch.tensor([[[11.0, 0.05], [0.05, 0.078]], [[9.0, 0.1], [0.1, 0.2]]], dtype=dt)
    e = _rand(B, n, 2)
    s = tracking_signal(e, P)
    bvec = torch.tensor([0.0, 1.0], dtype=dt)
    for i in range(n):
        assert torch.allclose(s[:, i], e[:, i] @ (P[i] @ bvec))


def test_gradient_law_is_R_inverse_w_s():
    w, s, r_inv = _rand(B, K, m), _rand(B, n), _rand(n, K).abs()
    td = gradient_law(w, s, r_inv)
    assert td.shape == (B, n, K, m)
    for b in range(B):
        for i in range(n):
            assert torch.allclose(td[b, i], r_inv[i, :, None] * w[b] * s[b, i])


def test_dead_zone_freezes_every_joint_inside_and_nothing_outside():
    s = torch.tensor([[1e-4, 1e-4], [1.0, 0.0], [0.0, 0.0]], dtype=dt)
    inside = in_dead_zone(s, 1e-3)
    assert inside.tolist() == [True, False, True]
    td = _rand(3, n, K, m)
    out = dead_zone(td, inside)
    assert (out[0] == 0).all() and (out[2] == 0).all() and torch.equal(out[1], td[1])


def test_projection_inactive_inside_ball_or_when_shrinking():
    theta, td = _rand(B, n, K, m), _rand(B, n, K, m)
    radius = float(theta.flatten(-2).norm(dim=-1).max()) + 1.0
    out = projection(theta, td, radius, 0.05)
    assert torch.equal(out.theta_dot, td) and (out.d_m == 0).all()
    far = projection(theta, -theta, 1e-3, 0.05)  # pointing inward: θᵀθ̇ < 0
    assert (far.d_m == 0).all() and torch.equal(far.theta_dot, -theta)


def test_projection_removes_outward_component_beyond_eps_star():
    theta = _rand(B, n, K, m)
    td = theta + _rand(B, n, K, m)  # outward
    norm = theta.flatten(-2).norm(dim=-1)
    out = projection(theta, td, norm.min() * 0.5, 0.05)  # every θ at least 0.5|θ| outside
    inner = (theta * out.theta_dot).sum((-1, -2))
    outward = (theta * td).sum((-1, -2)) > 0
    assert torch.allclose(out.d_m[outward], torch.ones_like(out.d_m[outward]))
    assert inner[outward].abs().max() < 1e-9  # d_M = 1: tangential only, |θ| cannot grow


def test_projection_partial_inside_eps_band():
    theta = torch.zeros(1, 1, 1, 2, dtype=dt)
    theta[..., 0] = 1.02
    td = torch.ones_like(theta)
    out = projection(theta, td, 1.0, 0.05)
    assert torch.allclose(out.d_m, torch.tensor([[0.4]], dtype=dt))


def test_projection_never_increases_theta_norm_rate():
    """V_θ = ½|θ|² has V̇_θ = θᵀθ̇ ≤ (unprojected rate) everywhere (Sec. 5.3)."""
    theta, td = _rand(64, n, K, m), _rand(64, n, K, m) * 3
    out = projection(theta, td, 1.0, 0.05)
    before = (theta * td).sum((-1, -2))
    after = (theta * out.theta_dot).sum((-1, -2))
    assert (after <= before + 1e-12).all()


def test_symmetrise_gives_symmetric_omega_rates_and_keeps_other_blocks():
    td = _rand(B, 3, 5, m)  # n = 3, K = 5
    out = symmetrise(td)
    om = out[:, :, 2:]
    assert torch.allclose(om, om.transpose(1, 2))
    assert torch.equal(out[:, :, :2], td[:, :, :2])
    assert torch.allclose(om.sum((1, 2)), td[:, :, 2:].sum((1, 2)))


def test_lyapunov_function_skips_fixed_blocks():
    e = _rand(B, n, 2)
    P = torch.eye(2, dtype=dt).expand(n, 2, 2)
    err = _rand(B, n, K, m)
    err[:, :, 1] = 0
    r = torch.tensor([[2.0, float("inf"), 3.0, 4.0]] * n, dtype=dt)
    V = lyapunov_function(e, P, err, r)
    want = 0.5 * (e * e).sum((-1, -2)) + 0.5 * (
        2 * err[:, :, 0].pow(2).sum((-1, -2)) + 3 * err[:, :, 2].pow(2).sum((-1, -2)) + 4 * err[:, :, 3].pow(2).sum((-1, -2))
    )
    assert torch.allclose(V, want)
