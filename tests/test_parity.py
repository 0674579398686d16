"""Per-function parity: each piece of the controller's and the plant's math against the NumPy
oracles (:mod:`neurofuzzy.testing`), the numba kernels and the fused engine, one function per
test, so that a mismatch names the function that differs.

float64 throughout; tolerance 1e-12, relative to the size of the compared quantity.
"""
import copy
import math

import numpy as np
import pytest
import torch

from neurofuzzy import AdaptiveFuzzyController, PaperTrajectory, TwoLinkArm, make_robot
from neurofuzzy.control import adaptation as law
from neurofuzzy.fuzzy import functional as Fn
from neurofuzzy.plants.arms import two_link_acceleration
from neurofuzzy.sim.engines.base import Divergence, divergence_reason
from neurofuzzy.sim.engines.eager import control_step
from neurofuzzy.sim.engines.torch_fused import FusedLoop
from neurofuzzy.sim.integrators import INTEGRATORS
from neurofuzzy.testing import numpy_plant
from neurofuzzy.testing.numpy_controller import NumpyFuzzyController

F64 = torch.float64
TOL = 1e-12
B = 3
INF = float("inf")
#: Finite α weights, so that the α block adapts too (the paper holds it at zero).
LIVE_ALPHA = [[0.005, 50.0, 3000.0, 2000.0], [0.0025, 40.0, 2000.0, 3000.0]]


pytestmark = pytest.mark.usefixtures("one_torch_thread")


def assert_close(actual, expected, what=""):
    """``|actual − expected| ≤ 1e-12 · (1 + max |expected|)``."""
    actual, expected = (np.asarray(x.detach() if isinstance(x, torch.Tensor) else x, float) for x in (actual, expected))
    scale = 1.0 + float(np.nanmax(np.abs(expected))) if expected.size else 1.0
    np.testing.assert_allclose(actual, expected, rtol=0, atol=TOL * scale, err_msg=what)


def controller(symmetric=True, weights=None, **kw):
    """``B`` controllers, least-squares ω, random θ_c (and α), the ball of the projection inside
    every ``|θ_i|`` so that the projection and the discrete rescale act on a law step."""
    c = AdaptiveFuzzyController(2, batch_shape=(B,), dtype=F64, validate=False, symmetric=symmetric,
                                adaptation_weights=weights, **kw)
    c.initialize_least_squares_(TwoLinkArm.paper_nominal("paper", dtype=F64), PaperTrajectory(dtype=F64),
                                period=8.0, generator=torch.Generator().manual_seed(0))
    c.randomize_consequents_(generator=torch.Generator().manual_seed(1))
    if weights is not None:
        with torch.no_grad():
            c.implication.alpha.copy_(torch.rand(c.implication.alpha.shape, dtype=F64,
                                                 generator=torch.Generator().manual_seed(2)))
    c.radius = 0.9 * float(c.theta.flatten(-2).norm(dim=-1).min())
    return c


def law_inputs(seed=0):
    """A state off the reference (outside the dead-zone), its reference and a large torque."""
    gen = torch.Generator().manual_seed(seed)
    traj = PaperTrajectory(dtype=F64)
    ref = traj(torch.tensor(0.3, dtype=F64))
    ref = type(ref)(*(x.expand(B, 2).clone() for x in ref))
    q = ref.q + 0.3 * torch.randn(B, 2, dtype=F64, generator=gen)
    qd = ref.qd + 0.5 * torch.randn(B, 2, dtype=F64, generator=gen)
    u = 300.0 * torch.randn(B, 2, dtype=F64, generator=gen)
    return q, qd, ref, u


def oracle(c, b):
    """The NumPy controller of element ``b`` of ``c``."""
    th = c.theta[b]
    return NumpyFuzzyController(th[:, 0].numpy(), th[:, 1].numpy(), th[:, 2:].numpy(), c.defuzzification.bias[b].numpy(),
                                c.P[b].numpy(), c.r_inv[b].numpy(), (100.0, 65.0), d0=c.d0, radius=c.radius,
                                eps_star=c.eps_star, symmetric=c.symmetric)


def fused_loop(robot, c, adapt=True, cp=1e-3):
    return FusedLoop(robot, c, PaperTrajectory(dtype=F64), integrator="rk4", dt=cp, control_period=cp, n_sub=1,
                     adapt=adapt, q_limit=1e2, qd_limit=1e3, B=B, dtype=F64, device=torch.device("cpu"))


# ----------------------------------------------------------------------------- rule firing
@pytest.mark.parametrize("normalize", [True, False])
def test_rule_firing_of_the_layer_and_of_the_fused_step_is_the_oracle_grid(normalize):
    """ĝ of eqs. (3)–(4) over the 4⁴ grid of the paper labels, normalised or raw: the rule
    matching layer, the fused step's firing and the NumPy oracle's rule-by-rule product agree."""
    c = controller(normalize=normalize)
    x = 1.5 * torch.randn(B, 4, dtype=F64, generator=torch.Generator().manual_seed(3))
    g_layer = c.rule_matching(x)
    g_fused = fused_loop(TwoLinkArm.paper_true("paper", dtype=F64), c)._firing(x)
    for b in range(B):
        o = oracle(c, b)
        o.normalize = normalize
        expect = o.firing(x[b].numpy())
        assert_close(g_layer[b].detach(), expect, "rule matching layer")
        assert_close(g_fused[b], expect, "fused step")


def test_functional_firing_composes_membership_grid_and_normalisation():
    """The layer's ĝ is ``normalize_firing(rule_firing(μ(x)))`` of :mod:`neurofuzzy.fuzzy.functional`."""
    c = controller()
    x = torch.randn(B, 4, dtype=F64, generator=torch.Generator().manual_seed(4))
    mu = c.rule_matching.membership(x)
    expect = Fn.normalize_firing(Fn.rule_firing(mu))
    assert torch.equal(c.rule_matching(x).detach(), expect.detach())


# ----------------------------------------------------------------------------- gain solve
def test_gain_solve_is_the_numpy_solve_and_nan_where_singular():
    """``u = D⁻¹ rhs`` of eq. (12) (closed form for n = 2): NumPy's solve where D is regular,
    NaN in exactly the rows whose D is singular or non-finite."""
    gen = torch.Generator().manual_seed(5)
    D = torch.randn(6, 2, 2, dtype=F64, generator=gen)
    D[4] = torch.tensor([[1.0, 2.0], [2.0, 4.0]], dtype=F64)  # singular
    D[5, 0, 1] = math.inf
    rhs = torch.randn(6, 2, dtype=F64, generator=gen)
    u = Fn.solve_gain(D, rhs, on_singular="nan")
    for b in range(4):
        assert_close(u[b], np.linalg.solve(D[b].numpy(), rhs[b].numpy()))
    assert torch.isnan(u[4:]).all() and torch.isfinite(u[:4]).all()


# ----------------------------------------------------------------------------- law step
def _adapt(c, q, qd, ref, u, dt):
    return c.adapt_(torch.tensor(0.3, dtype=F64), q, qd, ref, u, dt, torch.ones(B, dtype=torch.bool))


@pytest.mark.parametrize("symmetric, weights", [(True, None), (False, None), (True, LIVE_ALPHA)],
                         ids=["symmetric", "plain", "alpha_live"])
def test_one_law_step_of_adapt_is_the_numpy_oracles_step(symmetric, weights):
    """One step of the law (21)–(25) with the dead-zone, projection, symmetric average and the
    discrete projection rescale: ``AdaptiveFuzzyController.adapt_`` against the NumPy oracle, per
    element, with the projection and the rescale active."""
    c = controller(symmetric, weights)
    q, qd, ref, u = law_inputs()
    oracles = [oracle(c, b) for b in range(B)]
    diag = _adapt(c, q, qd, ref, u, 0.05)
    assert diag["projecting_joints"].any() and diag["rescaled_joints"].any() and not diag["in_dead_zone"].any()
    for b, o in enumerate(oracles):
        o.adapt(q[b].numpy(), qd[b].numpy(), ref.q[b].numpy(), ref.qd[b].numpy(), ref.qdd[b].numpy(), u[b].numpy(), 0.05)
        th = c.theta[b]
        assert_close(th[:, 0], o.theta_c, "theta_c")
        assert_close(th[:, 1], o.alpha, "alpha")
        assert_close(th[:, 2:], o.omega, "omega")


def _numba_law():
    """One law step of the numba kernels: the pass over θ for the dot products,
    ``adaptive_law``, and the pass that applies the step."""
    import numba

    from neurofuzzy.sim.engines.jit import load

    K = load("kernels")

    @numba.njit
    def step(n, m, iv, dv, P1, ri, thc, al, om, g, ft, u, e, diag):
        Gc, Sc, Aa = np.zeros(n), np.zeros(n), np.zeros(n)
        Gw, Sw, X = np.zeros((n, n)), np.zeros((n, n)), np.zeros((n, n))
        cf, wk, wm = np.zeros((1 + n, n, 3)), np.zeros((K.WORK_ROWS, n)), np.zeros((5, n, 2 + n))
        sym = iv[K.I_SYMMETRIC]
        gg = K.theta_pass(thc, om, g, g, n, m, sym, False, cf, Gc, Gw, Sc, Sw, X)
        ff = 0.0
        for j in range(m):
            ff += ft[j] * ft[j]
        for i in range(n):
            for j in range(m):
                Aa[i] += al[i, j] * ft[j]
                Sc[i] += al[i, j] * al[i, j]
        keep = K.adaptive_law(n, m, iv, dv, P1, ri, al, u, ft, e, Gc, Gw, Sc, Sw, X, Aa, gg, ff, True, diag, wk,
                              wm, cf)
        if keep:
            K.theta_pass(thc, om, g, g, n, m, sym, True, cf, Gc, Gw, Sc, Sw, X)
        return keep

    return K, step


@pytest.mark.parametrize("symmetric, weights", [(True, None), (False, None), (True, LIVE_ALPHA)],
                         ids=["symmetric", "plain", "alpha_live"])
def test_one_law_step_of_the_numba_kernel_is_adapt_(symmetric, weights):
    """The same law step in the numba kernels (``kernels.adaptive_law`` over the dot products of
    ``kernels.theta_pass``) and in ``adapt_``: θ and the diagnostics per element."""
    K, step = _numba_law()
    c = controller(symmetric, weights)
    q, qd, ref, u = law_inputs()
    theta0 = c.theta.clone()
    x = torch.cat([q, qd], -1)
    g = c.rule_matching(x).detach()
    ft = Fn.spread_regressor(g)
    e = torch.stack((q - ref.q, qd - ref.qd), -1)
    dt = 0.05
    diag = _adapt(c, q, qd, ref, u, dt)
    iv = np.zeros(len(K.INTS), np.int64)
    iv[K.I_SYMMETRIC], iv[K.I_ALPHA_LIVE] = int(symmetric), int(weights is not None)
    dv = np.zeros(K.N_DBLS)
    dv[K.D_ZERO], dv[K.D_HALF], dv[K.D_ONE], dv[K.D_TWO] = 0.0, 0.5, 1.0, 2.0
    dv[K.D_CP], dv[K.D_TINY], dv[K.D_D0_SQ] = dt, torch.finfo(F64).tiny, c.d0 ** 2
    dv[K.D_RADIUS], dv[K.D_EPS_STAR], dv[K.D_CAP] = c.radius, c.eps_star, c.radius + c.eps_star
    for b in range(B):
        thc, al, om = (np.ascontiguousarray(theta0[b, :, 0].numpy()), np.ascontiguousarray(theta0[b, :, 1].numpy()),
                       np.ascontiguousarray(theta0[b, :, 2:].numpy()))
        d = np.zeros(4)
        assert step(2, c.m, iv, dv, np.ascontiguousarray(c.P[b, :, 1].numpy()), c.r_inv[b].numpy(), thc, al, om,
                    g[b].numpy(), ft[b].numpy(), u[b].numpy(), e[b].numpy(), d)
        th = c.theta[b]
        assert_close(thc, th[:, 0], "theta_c")
        assert_close(al, th[:, 1], "alpha")
        assert_close(om, th[:, 2:], "omega")
        assert_close(d, [float(diag[k][b]) for k in ("in_dead_zone", "projecting", "s_norm", "theta_norm")], "diagnostics")


@pytest.mark.parametrize("symmetric, weights", [(True, None), (False, None), (True, LIVE_ALPHA)],
                         ids=["symmetric", "plain", "alpha_live"])
@torch.no_grad()
def test_one_fused_control_period_is_the_eager_control_period(symmetric, weights):
    """One control period of the fused step (torque, law, plant substep, diagnostics) and of
    the eager ``control_step`` (the controller's ``forward`` and ``adapt_``, ``forward_dynamics``)
    from the same state: the same torque, θ and next state."""
    c = controller(symmetric, weights)
    robot = TwoLinkArm.paper_true("paper", dtype=F64)
    q, qd, _, _ = law_inputs()
    c_eager, c_fused = copy.deepcopy(c), copy.deepcopy(c)
    t = torch.tensor(0.3, dtype=F64)
    frozen = torch.zeros(B, dtype=torch.bool)
    out = control_step(robot, c_eager, PaperTrajectory(dtype=F64), INTEGRATORS["rk4"], t, q, qd, frozen,
                       torch.zeros(1, dtype=F64), dt=1e-3, control_period=1e-3, adapt=True, q_limit=1e2,
                       qd_limit=1e3)
    loop = fused_loop(robot, c_fused)
    _, _, q1, qd1, _, _, _, row = loop.step(t, torch.zeros((), dtype=torch.int64), q, qd, frozen,
                                            torch.zeros(B, dtype=torch.int64), torch.full((B,), -1))
    assert_close(row[:, 8:10], out.u, "u")
    assert_close(c_fused.theta, c_eager.theta, "theta")
    assert_close(q1, out.q, "q")
    assert_close(qd1, out.qd, "qd")
    for j, key in enumerate(FusedLoop.DIAGNOSTICS):
        assert_close(row[:, 10 + j], out.diagnostics[key].to(F64), key)


def test_the_law_step_function_is_the_one_adapt_applies():
    """``adaptation.law_step`` (regressor → (21) → dead-zone → (22)–(23) → (25) → Euler step →
    discrete rescale, in closed form) gives exactly the θ that ``adapt_`` writes, and leaves its
    inputs unchanged unless ``inplace``."""
    c = controller()
    q, qd, ref, u = law_inputs()
    theta0 = c.theta.clone()
    x = torch.cat([q, qd], -1)
    g = c.rule_matching(x).detach()
    e = torch.stack((q - ref.q, qd - ref.qd), -1)
    blocks = [theta0[..., 0, :].clone(), theta0[..., 1, :].clone(), theta0[..., 2:, :].clone()]
    step = law.law_step(*blocks, g, Fn.spread_regressor(g), u, e, c.P, c.r_inv, 0.05, d0=c.d0,
                        radius=c.radius, eps_star=c.eps_star, symmetric=c.symmetric)
    assert torch.equal(torch.cat([blocks[0].unsqueeze(-2), blocks[1].unsqueeze(-2), blocks[2]], -2), theta0)
    _adapt(c, q, qd, ref, u, 0.05)
    assert torch.equal(step.theta, c.theta)


@pytest.mark.parametrize("symmetric, weights", [(True, None), (False, None), (True, LIVE_ALPHA)],
                         ids=["symmetric", "plain", "alpha_live"])
def test_the_closed_form_law_is_the_composition_of_the_single_equations(symmetric, weights):
    """The closed form over dot products (:func:`law_rates`, :func:`law_step`) against the single
    equations on a materialised θ̇: :func:`gradient_law` → :func:`dead_zone` → :func:`projection` →
    :func:`symmetrise`, then ``θ + dt θ̇`` rescaled to ``max(|θ_i|, radius + ε*)`` (the smallest joint's
    scale on ω for the symmetric law)."""
    c = controller(symmetric, weights)
    q, qd, ref, u = law_inputs()
    theta = c.theta.clone()
    g = c.rule_matching(torch.cat([q, qd], -1)).detach()
    ft = Fn.spread_regressor(g)
    e = torch.stack((q - ref.q, qd - ref.qd), -1)
    s = law.tracking_signal(e, c.P)
    td = law.dead_zone(law.gradient_law(law.regressor(g, ft, u), s, c.r_inv), law.in_dead_zone(s, c.d0))
    proj = law.projection(theta, td, c.radius, c.eps_star)
    td = law.symmetrise(proj.theta_dot) if symmetric else proj.theta_dot
    blocks = (theta[..., 0, :], theta[..., 1, :], theta[..., 2:, :])
    kw = dict(d0=c.d0, radius=c.radius, eps_star=c.eps_star, symmetric=symmetric)
    rates = law.law_rates(*blocks, g, ft, u, e, c.P, c.r_inv, **kw)
    assert_close(rates.theta_dot, td, "theta_dot")
    assert_close(rates.d_m, proj.d_m, "d_m")
    dt = 0.05
    new = theta + dt * td
    cap = theta.flatten(-2).norm(dim=-1).clamp_min(c.radius + c.eps_star)
    scale = torch.where(new.flatten(-2).norm(dim=-1) > cap, cap / new.flatten(-2).norm(dim=-1), torch.ones_like(cap))
    scale_w = scale.amin(-1, keepdim=True).expand_as(scale) if symmetric else scale
    new = torch.cat([new[..., :2, :] * scale[..., None, None], new[..., 2:, :] * scale_w[..., None, None]], -2)
    step = law.law_step(*blocks, g, ft, u, e, c.P, c.r_inv, dt, **kw)
    assert (step.scale < 1).any()
    assert_close(step.scale, scale, "scale")
    assert_close(step.theta, new, "theta")
    assert_close(step.norms, new.flatten(-2).norm(dim=-1), "norms")


# ----------------------------------------------------------------------------- plant
def _states(count=16, seed=6):
    gen = torch.Generator().manual_seed(seed)
    q = 2.0 * torch.randn(count, 2, dtype=F64, generator=gen)
    qd = 3.0 * torch.randn(count, 2, dtype=F64, generator=gen)
    u = 50.0 * torch.randn(count, 2, dtype=F64, generator=gen)
    return q, qd, u


@pytest.mark.parametrize("preset", TwoLinkArm.PRESETS)
def test_two_link_terms_are_the_numpy_plants(preset):
    """``M``, ``c``, ``g`` (paper notes §1) and ``q̈ = M⁻¹(u + d − c − g)`` of ``TwoLinkArm``
    against the NumPy plant, true parameters with the paper disturbance."""
    robot = TwoLinkArm.paper_true(preset, dtype=F64)
    q, qd, u = _states()
    t = 0.7
    M, cc, g = robot.inertia(q), robot.coriolis(q, qd), robot.gravity(q)
    qdd = robot.forward_dynamics(q, qd, u, t)
    params = TwoLinkArm.true_parameters()
    dyn = numpy_plant.make_dynamics(lambda a, b: numpy_plant.two_link_terms(a, b, params, preset),
                                    numpy_plant.paper_disturbance)
    for b in range(q.shape[0]):
        Mn, cn, gn = numpy_plant.two_link_terms(q[b].numpy(), qd[b].numpy(), params, preset)
        assert_close(M[b], Mn, "M")
        assert_close(cc[b], cn, "c")
        assert_close(g[b], gn, "g")
        assert_close(qdd[b], dyn(q[b].numpy(), qd[b].numpy(), u[b].numpy(), t), "qdd")


@pytest.mark.parametrize("preset", TwoLinkArm.PRESETS)
def test_forward_dynamics_is_the_closed_form_acceleration_of_its_terms(preset):
    """``TwoLinkArm.forward_dynamics`` is :func:`two_link_acceleration` of the robot's constants
    with ``τ = u + d``, bit for bit, and that is ``M⁻¹(τ − c − g)`` of the term methods."""
    robot = TwoLinkArm.paper_true(preset, dtype=F64)
    q, qd, u = _states()
    tau = u + robot.disturbance(q, qd, 0.7)
    qdd = robot.forward_dynamics(q, qd, u, 0.7)
    assert torch.equal(qdd, two_link_acceleration(q, qd, tau, robot.closed_form_constants(), preset == "paper"))
    by_terms = torch.linalg.solve(robot.inertia(q), (tau - robot.coriolis(q, qd) - robot.gravity(q))[..., None])
    assert_close(qdd, by_terms[..., 0], "M⁻¹(τ − c − g)")


@pytest.mark.parametrize("preset", TwoLinkArm.PRESETS)
def test_the_fused_plant_is_forward_dynamics(preset):
    """The fused engine's plant (constants hoisted, disturbance inlined) and
    ``TwoLinkArm.forward_dynamics``, for a batch of robots with their own parameters."""
    robot = TwoLinkArm.paper_true(preset, dtype=F64).sample_uncertain(B, generator=torch.Generator().manual_seed(7))
    q, qd, u = (x[:B] for x in _states())
    loop = fused_loop(robot, controller(), adapt=False)
    t = torch.tensor(0.7, dtype=F64)
    assert_close(loop._dynamics(q, qd, u, t), robot.forward_dynamics(q, qd, u, t))


def test_planar_chain_terms_are_the_numpy_plants():
    """``M``, ``c``, ``g`` and ``q̈`` of the planar point-mass chain (n = 3) against the NumPy
    plant's Jacobian form."""
    robot = make_robot("planar3", dtype=F64)
    gen = torch.Generator().manual_seed(8)
    q, qd, u = (s * torch.randn(8, 3, dtype=F64, generator=gen) for s in (2.0, 3.0, 50.0))
    M, cc, g = robot.inertia(q), robot.coriolis(q, qd), robot.gravity(q)
    qdd = robot.forward_dynamics(q, qd, u, 0.0)
    terms = lambda a, b: numpy_plant.planar_terms(a, b, robot.masses.tolist(), robot.lengths.tolist(),
                                                  robot.armature.tolist(), float(robot.g0))
    for b in range(8):
        Mn, cn, gn = terms(q[b].numpy(), qd[b].numpy())
        assert_close(M[b], Mn, "M")
        assert_close(cc[b], cn, "c")
        assert_close(g[b], gn, "g")
        assert_close(qdd[b], numpy_plant.make_dynamics(terms)(q[b].numpy(), qd[b].numpy(), u[b].numpy(), 0.0), "qdd")


@pytest.mark.parametrize("name", ["physical", "planar3"])
def test_plant_terms_are_pinocchios(name):
    """``M`` (CRBA), ``g``, ``c`` (RNEA) and ``q̈`` (ABA) of the physical two-link arm and the
    planar chain against Pinocchio's rigid-body algorithms."""
    pin = pytest.importorskip("pinocchio")
    robot = make_robot(name, dtype=F64, disturbance=None)
    n = robot.n
    model = pin.Model()
    parent = 0
    masses, lengths = robot.masses.tolist(), robot.lengths.tolist()
    for k, (mk, r) in enumerate(zip(masses, lengths)):
        placement = pin.SE3.Identity() if k == 0 else pin.SE3(np.eye(3), np.array([lengths[k - 1], 0.0, 0.0]))
        jid = model.addJoint(parent, pin.JointModelRZ(), placement, f"joint{k + 1}")
        model.appendBodyToJoint(jid, pin.Inertia(mk, np.array([r, 0.0, 0.0]), np.zeros((3, 3))), pin.SE3.Identity())
        parent = jid
    model.armature = robot.armature.numpy().astype(float)
    model.gravity.linear = np.array([0.0, -float(robot.g0), 0.0])
    data = model.createData()
    gen = torch.Generator().manual_seed(9)
    q, qd, u = (s * torch.randn(6, n, dtype=F64, generator=gen) for s in (2.0, 3.0, 50.0))
    M, cc, g, qdd = robot.inertia(q), robot.coriolis(q, qd), robot.gravity(q), robot.forward_dynamics(q, qd, u, 0.0)
    for b in range(6):
        qb, vb = q[b].numpy(), qd[b].numpy()
        Mp = pin.crba(model, data, qb)
        gp = pin.computeGeneralizedGravity(model, data, qb).copy()
        assert_close(M[b], np.triu(Mp) + np.triu(Mp, 1).T, "M")
        assert_close(g[b], gp, "g")
        assert_close(cc[b], pin.rnea(model, data, qb, vb, np.zeros(n)) - gp, "c")
        assert_close(qdd[b], pin.aba(model, data, qb, vb, u[b].numpy()), "qdd")


# ----------------------------------------------------------------------------- integrator step
@pytest.mark.parametrize("integrator", sorted(INTEGRATORS))
def test_one_integrator_step_is_the_numpy_step(integrator):
    """One plant step with the torque held (Euler, semi-implicit Euler, RK4) of
    :mod:`neurofuzzy.sim.integrators` on ``forward_dynamics`` against the NumPy plant's step."""
    robot = TwoLinkArm.paper_true("paper", dtype=F64)
    q, qd, u = _states(4)
    dt, t = 1e-2, 0.4
    q1, qd1 = INTEGRATORS[integrator](robot.forward_dynamics, torch.tensor(t, dtype=F64), q, qd, u, dt)
    params = TwoLinkArm.true_parameters()
    dyn = numpy_plant.make_dynamics(lambda a, b: numpy_plant.two_link_terms(a, b, params, "paper"),
                                    numpy_plant.paper_disturbance)
    for b in range(4):
        qn, qdn = numpy_plant.STEPS[integrator](dyn, t, q[b].numpy(), qd[b].numpy(), u[b].numpy(), dt)
        assert_close(q1[b], qn, "q")
        assert_close(qd1[b], qdn, "qd")


# ----------------------------------------------------------------------------- divergence check
def test_the_divergence_check_names_one_cause_per_new_divergence():
    """The freeze check every Python engine applies after a period: a non-finite torque wins
    over a non-finite state, which wins over a state past the limits; frozen rows report none."""
    q1 = torch.tensor([[0.0, 0.0], [math.nan, 0.0], [5.0, 0.0], [0.0, 0.0], [math.nan, 0.0], [9.0, 9.0]], dtype=F64)
    qd1 = torch.zeros_like(q1)
    qd1[3, 1] = 50.0
    bad_u = torch.tensor([False, False, False, False, True, False])
    frozen = torch.tensor([False, False, False, False, False, True])
    reason = divergence_reason(q1, qd1, bad_u, frozen, q_limit=2.0, qd_limit=10.0)
    D = Divergence
    assert reason.tolist() == [D.NONE, D.NONFINITE_STATE, D.STATE_LIMIT, D.STATE_LIMIT, D.NONFINITE_TORQUE, D.NONE]


def test_adapt_holds_an_inactive_element_exactly_whatever_its_state():
    """An element that ``active`` leaves out keeps its θ bit for bit, even with a non-finite state
    or torque (a frozen robot's last state need not be finite); the others take their law step."""
    c, twin = controller(), controller()
    q, qd, ref, u = law_inputs()
    active = torch.tensor([True, False, True])
    theta0 = c.theta.clone()
    bad_q, bad_u = q.clone(), u.clone()
    bad_q[1], bad_u[1] = math.nan, math.inf
    c.adapt_(0.0, bad_q, qd, ref, bad_u, 0.05, active=active)
    twin.adapt_(0.0, q, qd, ref, u, 0.05, active=active)
    assert torch.equal(c.theta[1], theta0[1])
    assert torch.equal(c.theta, twin.theta)
    assert not torch.equal(c.theta[0], theta0[0])
