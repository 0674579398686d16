"""The adaptive controller against the paper's claims (Sec. 4–5) on simulated runs."""
import numpy as np
import pytest
import torch
from torch import nn

from neurofuzzy import (
    AdaptiveFuzzyController,
    InfeasibleAttenuationError,
    NonFiniteError,
    PaperTrajectory,
    ShapeError,
    SingularGainError,
    TwoLinkArm,
    resolve_rho,
    simulate,
)
from neurofuzzy.control.adaptation import lyapunov_function
from neurofuzzy.testing import numpy_plant
from neurofuzzy.testing.numpy_controller import NumpyFuzzyController
from neurofuzzy.sim.simulation import Divergence
from neurofuzzy.sim.trajectories import Reference

F64 = torch.float64
Q0 = (-1.5, -1.2)


def make_controller(B=2, dtype=F64, seed=0, **kw):
    kw.setdefault("validate", False)
    c = AdaptiveFuzzyController(2, batch_shape=(B,), dtype=dtype, **kw)
    nominal = TwoLinkArm.paper_nominal("paper", dtype=dtype)
    c.initialize_least_squares_(nominal, PaperTrajectory(dtype=dtype), period=8.0,
                                generator=torch.Generator().manual_seed(seed))
    c.randomize_consequents_(generator=torch.Generator().manual_seed(seed + 1))
    return c


def initial_state(B, dtype=F64):
    q0 = torch.tensor([Q0] * B, dtype=dtype)
    return q0, torch.zeros_like(q0)


class FuzzyPlant(nn.Module):
    """A plant that *is* a fuzzy system: q̈ = f + G u with f = −F(x, θ*), G = D(x, ω*) (exact matching)."""

    def __init__(self, oracle: AdaptiveFuzzyController):
        super().__init__()
        self.oracle = oracle
        self.n = 2
        self.batch_shape = oracle.batch_shape

    def forward_dynamics(self, q, qd, u, t):
        g = self.oracle.rule_matching(torch.cat([q, qd], -1))
        F = self.oracle.implication.consequent_sum(g)
        D = self.oracle.defuzzification.gain_matrix(g)
        return -F + (D @ u[..., None])[..., 0]


def test_numpy_reference_matches_batched_torch_over_1000_steps():
    B = 3
    c = make_controller(B, d0=0.05, radius=470.0, symmetric=True)
    theta0 = c.theta.clone()
    robot = TwoLinkArm.paper_true("paper", dtype=F64)
    traj = PaperTrajectory(dtype=F64)
    q0, qd0 = initial_state(B)
    res = simulate(robot, c, traj, q0, qd0, t_end=1.0)
    assert res.n_steps == 1000
    assert res.diagnostics["projecting"].any() and res.diagnostics["in_dead_zone"].any()
    dyn = numpy_plant.make_dynamics(
        lambda q, qd: numpy_plant.two_link_terms(q, qd, TwoLinkArm.true_parameters(), "paper"),
        numpy_plant.paper_disturbance,
    )
    for b in range(B):
        ref_c = NumpyFuzzyController(
            theta0[b, :, 0].numpy(), theta0[b, :, 1].numpy(), theta0[b, :, 2:].numpy(),
            c.defuzzification.bias[b].numpy(), c.P[b].numpy(), c.r_inv[b].numpy(), (100.0, 65.0),
            d0=c.d0, radius=c.radius, eps_star=c.eps_star, symmetric=True,
        )

        def control(t, q, qd, qr, qdr, qddr):
            u = ref_c.torque(q, qd, qr, qdr, qddr)[0]
            ref_c.adapt(q, qd, qr, qdr, qddr, u, 1e-3)
            return u

        _, qs, qds, us, qf, _ = numpy_plant.simulate_numpy(
            dyn, control, numpy_plant.paper_reference, list(Q0), [0.0, 0.0], t_end=1.0
        )
        np.testing.assert_allclose(res.u[:, b].numpy(), us, rtol=0, atol=1e-9 * (1 + np.abs(us).max()))
        np.testing.assert_allclose(res.q[:, b].numpy(), qs, rtol=0, atol=1e-9)
        np.testing.assert_allclose(c.theta[b, :, 0].numpy(), ref_c.theta_c, rtol=0, atol=1e-9)
        np.testing.assert_allclose(c.theta[b, :, 2:].numpy(), ref_c.omega, rtol=0, atol=1e-12)


def test_lyapunov_function_does_not_grow_with_exact_matching():
    """Sec. 5.3: with f, G a fuzzy system of known θ* and no disturbance, V̇ = ½eᵀ(PA+AᵀP)e ≤ 0."""
    B = 2
    torch.manual_seed(0)
    oracle = make_controller(B, seed=3)
    with torch.no_grad():
        oracle.implication.theta_c.mul_(0.1)  # a moderate f*
    plant = FuzzyPlant(oracle)
    c = make_controller(B, seed=5, d0=0.0, radius=1e9, symmetric=False,
                        adaptation_weights=[[0.05, float("inf"), 300.0, 300.0], [0.05, float("inf"), 300.0, 300.0]])
    with torch.no_grad():  # start near θ*: the θ error is then O(1) in V
        c.implication.theta_c.copy_(oracle.implication.theta_c + 0.5 * torch.randn_like(oracle.implication.theta_c))
        c.defuzzification.omega.copy_(oracle.defuzzification.omega)
        c.defuzzification.bias.copy_(oracle.defuzzification.bias)
    theta_star = oracle.theta
    traj = PaperTrajectory(dtype=F64)
    r = c.adaptation_weights
    q, qd = traj(0.0).q.expand(B, 2) + 0.05, torch.zeros(B, 2, dtype=F64)
    t, values = 0.0, []
    for _ in range(20):  # 1 s in 20 pieces; V sampled between them
        ref = traj(torch.tensor(t, dtype=F64))
        e = torch.stack([q - ref.q, qd - ref.qd], -1)
        values.append(lyapunov_function(e, c.P, c.theta - theta_star, r))
        res = simulate(plant, c, traj, q, qd, t0=t, t_end=t + 0.05, dt=5e-4, control_period=5e-4)
        q, qd, t = res.q_final, res.qd_final, res.t_final
    V = torch.stack(values)  # (20, B)
    increase = (V[1:] - V[:-1]).clamp_min(0).max()
    assert increase <= 1e-6 * V[0].max()
    assert (V[-1] < V[0]).all()


def test_projection_keeps_theta_in_ball_plus_eps_star():
    B = 2
    c = make_controller(B, adaptation_weights=[[5e-5, float("inf"), 30.0, 20.0], [2.5e-5, float("inf"), 20.0, 30.0]])
    radius = 1.02 * float(c.theta.flatten(-2).norm(dim=-1).max())
    c = make_controller(B, radius=radius,
                        adaptation_weights=[[5e-5, float("inf"), 30.0, 20.0], [2.5e-5, float("inf"), 20.0, 30.0]])
    q0, qd0 = initial_state(B)
    res = simulate(TwoLinkArm.paper_true("paper", dtype=F64), c, PaperTrajectory(dtype=F64), q0, qd0, t_end=2.0)
    assert res.diagnostics["projecting"].any(), "the test must exercise the projection"
    assert res.diagnostics["theta_norm"].max() <= radius + c.eps_star + 1e-9
    assert c.theta.flatten(-2).norm(dim=-1).max() <= radius + c.eps_star + 1e-9


def test_dead_zone_freezes_theta_while_s_is_small():
    B = 2
    c = make_controller(B, d0=0.02)
    robot, traj = TwoLinkArm.paper_true("paper", dtype=F64), PaperTrajectory(dtype=F64)
    q, qd = initial_state(B)
    t, frozen_steps, moving_steps = 0.0, 0, 0
    for _ in range(300):
        before = c.theta.clone()
        res = simulate(robot, c, traj, q, qd, t0=t, t_end=t + 1e-3)
        inside = res.diagnostics["in_dead_zone"][0]
        changed = (c.theta != before).flatten(1).any(-1)
        assert torch.equal(changed, ~inside)
        frozen_steps += int(inside.sum())
        moving_steps += int((~inside).sum())
        q, qd, t = res.q_final, res.qd_final, res.t_final
    assert frozen_steps > 0 and moving_steps > 0


def test_symmetric_law_keeps_omega_symmetric():
    B = 2
    c = make_controller(B, symmetric=True, radius=1e9)
    om = c.defuzzification.omega
    assert torch.allclose(om[:, 0, 1], om[:, 1, 0], atol=1e-12)  # LS init of a symmetric G0
    q0, qd0 = initial_state(B)
    simulate(TwoLinkArm.paper_true("paper", dtype=F64), c, PaperTrajectory(dtype=F64), q0, qd0, t_end=0.5)
    om = c.defuzzification.omega
    assert (om - make_controller(B).defuzzification.omega).abs().max() > 1e-8, "ω must have adapted"
    assert torch.allclose(om[:, 0, 1], om[:, 1, 0], atol=1e-12)


@pytest.mark.parametrize("engine", ["eager", "fused"])
def test_symmetric_law_keeps_omega_symmetric_while_the_projection_rescales(engine):
    """The projection rescales ω_12 (in θ_1) and ω_21 (in θ_2) by the same factor, so ω stays symmetric."""
    weights = [[5e-5, float("inf"), 30.0, 20.0], [2.5e-5, float("inf"), 20.0, 30.0]]
    radius = 1.02 * float(make_controller(2, adaptation_weights=weights).theta.flatten(-2).norm(dim=-1).max())
    c = make_controller(2, radius=radius, adaptation_weights=weights, symmetric=True)
    q0, qd0 = initial_state(2)
    res = simulate(TwoLinkArm.paper_true("paper", dtype=F64), c, PaperTrajectory(dtype=F64), q0, qd0, t_end=1.0,
                   engine=engine)
    assert res.diagnostics["theta_norm"].max() >= radius + c.eps_star - 1e-9, "the rescale must have acted"
    assert res.diagnostics["theta_norm"].max() <= radius + c.eps_star + 1e-9
    om = c.defuzzification.omega
    assert torch.allclose(om[:, 0, 1], om[:, 1, 0], atol=1e-12, rtol=0)


def test_asymmetric_law_breaks_symmetry():
    c = make_controller(2, symmetric=False, radius=1e9)
    q0, qd0 = initial_state(2)
    simulate(TwoLinkArm.paper_true("paper", dtype=F64), c, PaperTrajectory(dtype=F64), q0, qd0, t_end=0.5)
    om = c.defuzzification.omega
    assert (om[:, 0, 1] - om[:, 1, 0]).abs().max() > 1e-9


def test_closed_loop_from_paper_initial_state_enters_tolerance_band():
    B = 1
    c = make_controller(B, d0=1e-4,
                        adaptation_weights=[[5e-6, float("inf"), 100.0, 66.7], [2.5e-6, float("inf"), 66.7, 100.0]])
    q0, qd0 = initial_state(B)
    res = simulate(TwoLinkArm.paper_true("physical", dtype=F64), c, PaperTrajectory(dtype=F64), q0, qd0,
                   t_end=16.0, record_every=10)
    last = res.t >= 8.0
    assert not res.diverged.any()
    assert res.e[0].abs().max() > 1.0  # starts far away …
    assert res.e[last].abs().max() < 0.05  # … and is inside a 0.05 rad band in the second period


def test_batched_controller_equals_single_controllers():
    B = 3
    c = make_controller(B)
    q0 = torch.tensor([[-1.5, -1.2], [0.3, 0.5], [0.0, 1.0]], dtype=F64)
    qd0 = torch.tensor([[0.0, 0.0], [0.2, -0.1], [1.0, 0.0]], dtype=F64)
    traj = PaperTrajectory(dtype=F64)
    robot = TwoLinkArm.paper_true("paper", dtype=F64)
    singles = []
    for b in range(B):
        s = AdaptiveFuzzyController(2, batch_shape=(1,), dtype=F64, validate=False)
        s.load_state_dict({k: v[b : b + 1] if v.dim() and v.shape[0] == B else v for k, v in c.state_dict().items()})
        singles.append(simulate(robot, s, traj, q0[b : b + 1], qd0[b : b + 1], t_end=0.2).q)
    batched = simulate(robot, c, traj, q0, qd0, t_end=0.2).q
    assert torch.allclose(batched, torch.cat(singles, dim=1), atol=1e-12, rtol=0)


def test_singular_gain_element_is_frozen_and_others_go_on():
    B = 3
    c = make_controller(B)
    clean = make_controller(B)
    with torch.no_grad():  # element 1: D = ω ĝ + C with ω = 0, C = ones → singular everywhere
        c.defuzzification.omega[1].zero_()
        c.defuzzification.bias[1].fill_(1.0)
    q0, qd0 = initial_state(B)
    robot, traj = TwoLinkArm.paper_true("paper", dtype=F64), PaperTrajectory(dtype=F64)
    res = simulate(robot, c, traj, q0, qd0, t_end=0.1)
    ref = simulate(robot, clean, traj, q0, qd0, t_end=0.1)
    assert res.diverged.tolist() == [False, True, False]
    assert res.diverged_reason[1] == int(Divergence.NONFINITE_TORQUE)
    assert torch.equal(res.q[:, [0, 2]], ref.q[:, [0, 2]])
    assert torch.isfinite(c.theta).all()


def test_singular_gain_raises_when_asked():
    c = make_controller(1, on_singular="raise")
    with torch.no_grad():
        c.defuzzification.omega.zero_()
        c.defuzzification.bias.fill_(1.0)
    q0, qd0 = initial_state(1)
    ref = PaperTrajectory(dtype=F64)(0.0)
    ref = Reference(*(x.expand(1, 2) for x in ref))
    with pytest.raises(SingularGainError, match="singular"):
        c(0.0, q0, qd0, ref)


def test_nan_state_and_wrong_shapes_are_clear_errors():
    c = make_controller(2, validate=True)
    q0, qd0 = initial_state(2)
    ref = PaperTrajectory(dtype=F64)(0.0)
    ref = Reference(*(x.expand(2, 2) for x in ref))
    bad = q0.clone()
    bad[1, 0] = float("nan")
    with pytest.raises(NonFiniteError, match="q"):
        c(0.0, bad, qd0, ref)
    with pytest.raises(ShapeError, match=r"\(\*batch, n\)"):
        c(0.0, q0[:, :1], qd0, ref)
    with pytest.raises(ShapeError, match="batch_shape"):
        c(0.0, q0[:1], qd0[:1], Reference(*(x[:1] for x in ref)))


def test_infeasible_rho_is_refused_and_nearest_policy_is_documented():
    with pytest.raises(InfeasibleAttenuationError) as info:
        AdaptiveFuzzyController(2, rho=0.01)
    assert info.value.gamma_min == pytest.approx(0.0489, abs=5e-5)
    rho = resolve_rho(0.01, 100.0, 65.0, 10.0, infeasible="nearest")
    assert rho == pytest.approx(1.05 * info.value.gamma_min)
    AdaptiveFuzzyController(2, rho=rho)  # feasible
    with pytest.raises(InfeasibleAttenuationError):
        resolve_rho(0.01, 100.0, 65.0, 10.0)


def test_least_squares_default_keeps_D_invertible_where_literal_reading_does_not():
    """The least-squares default keeps D well conditioned at q(0), where the literal reading (trajectory-only
    samples with C = 1, paper notes §5) leaves D ≈ C and nearly singular."""
    x0 = torch.tensor([[*Q0, 0.0, 0.0]], dtype=F64)

    def rcond_at_x0(**kw):
        c = AdaptiveFuzzyController(2, dtype=F64)
        c.initialize_least_squares_(TwoLinkArm.paper_nominal("paper", dtype=F64), PaperTrajectory(dtype=F64),
                                    period=8.0, generator=torch.Generator().manual_seed(0), min_rcond=0.0, **kw)
        with torch.no_grad():
            sv = torch.linalg.svdvals(c.defuzzification.gain_matrix(c.rule_matching(x0)))
        return float(sv[0, -1] / sv[0, 0])

    literal = rcond_at_x0(bias="paper", region_samples=0)
    default = rcond_at_x0()
    assert literal < 0.05
    assert default > 0.2


def test_least_squares_fits_nominal_inverse_inertia_on_samples():
    c = AdaptiveFuzzyController(2, dtype=F64)
    nominal = TwoLinkArm.paper_nominal("paper", dtype=F64)
    traj = PaperTrajectory(dtype=F64)
    c.initialize_least_squares_(nominal, traj, period=8.0, region_samples=0, generator=torch.Generator().manual_seed(0))
    ts = torch.arange(32, dtype=F64) * 0.25
    ref = traj(ts)
    D = c.defuzzification.gain_matrix(c.rule_matching(torch.cat([ref.q, ref.qd], -1)))
    G0 = torch.linalg.inv(nominal.inertia(ref.q))
    assert (D - G0).abs().max() < 1e-3 * G0.abs().max()


def test_prior_knowledge_fit_matches_nominal_f():
    c = AdaptiveFuzzyController(2, dtype=F64)
    nominal = TwoLinkArm.paper_nominal("paper", dtype=F64)
    c.initialize_least_squares_(nominal, PaperTrajectory(dtype=F64), period=8.0, region_samples=0, fit_f=True,
                                generator=torch.Generator().manual_seed(0))
    ref = PaperTrajectory(dtype=F64)(torch.arange(32, dtype=F64) * 0.25)
    g = c.rule_matching(torch.cat([ref.q, ref.qd], -1))
    F = c.implication.consequent_sum(g)
    M = nominal.inertia(ref.q)
    f0 = torch.linalg.solve(M, -(nominal.coriolis(ref.q, ref.qd) + nominal.gravity(ref.q))[..., None])[..., 0]
    assert (F + f0).abs().max() < 1e-3 * f0.abs().max()


def test_per_element_rho_and_weights_equal_separate_controllers():
    """Fig. 4's two ρ and the no-learning ablation (R = ∞) share one batch."""
    inf = float("inf")
    paper = [[0.005, inf, 3000.0, 2000.0], [0.0025, inf, 2000.0, 3000.0]]
    ablation = [[inf] * 4] * 2
    c = make_controller(3, rho=[0.06, 0.5, 0.5], adaptation_weights=[paper, paper, ablation])
    assert c.P.shape == (3, 2, 2, 2) and not torch.equal(c.P[0], c.P[1])
    q0, qd0 = initial_state(3)
    robot, traj = TwoLinkArm.paper_true("paper", dtype=F64), PaperTrajectory(dtype=F64)
    theta0 = c.theta.clone()
    res = simulate(robot, c, traj, q0, qd0, t_end=0.2)
    assert torch.equal(c.theta[2], theta0[2])  # R = ∞: nothing adapts
    for b, rho in enumerate([0.06, 0.5]):
        s = make_controller(3, rho=rho, adaptation_weights=paper)
        one = simulate(robot, s, traj, q0, qd0, t_end=0.2)
        assert torch.allclose(res.q[:, b], one.q[:, b], atol=1e-12, rtol=0)


def test_state_dict_round_trip_and_float32():
    c = make_controller(2)
    d = AdaptiveFuzzyController(2, batch_shape=(2,), dtype=F64)
    d.load_state_dict(c.state_dict())
    assert torch.equal(c.theta, d.theta)
    c32 = make_controller(2, dtype=torch.float32)
    q0, qd0 = initial_state(2, torch.float32)
    res = simulate(TwoLinkArm.paper_true("paper", dtype=torch.float32), c32, PaperTrajectory(dtype=torch.float32),
                   q0, qd0, t_end=0.2)
    assert res.u.dtype == torch.float32 and torch.isfinite(res.u).all()


def test_bad_configuration_values():
    with pytest.raises(ValueError, match="adaptation_weights"):
        AdaptiveFuzzyController(2, adaptation_weights=[[1.0, 1.0, 1.0]])
    with pytest.raises(ValueError, match="symmetric"):
        AdaptiveFuzzyController(2, adaptation_weights=[[1.0, 1.0, 1.0, 2.0], [1.0, 1.0, 3.0, 1.0]])
    with pytest.raises(ValueError, match="d0"):
        AdaptiveFuzzyController(2, d0=-1.0)
