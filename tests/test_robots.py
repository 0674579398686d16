"""Properties of the plants of eq. (1): SPD inertia, skew Ṁ − 2C, energy, Pinocchio."""
import math

import numpy as np
import pytest
import torch

from neurofuzzy.plants.disturbances import FunctionDisturbance, NoDisturbance, PaperDisturbance, make_disturbance
from neurofuzzy.errors import ConfigError, ShapeError
from neurofuzzy.sim.integrators import rk4
from neurofuzzy.plants.arms import ROBOTS, PlanarArm, TwoLinkArm, make_robot

F64 = torch.float64


def physical_robots():
    return {
        "two_link_physical": TwoLinkArm("physical", disturbance=None, dtype=F64),
        "planar2": PlanarArm(2, (0.5, 6.35), (1.0, 0.8), (5.0, 5.0), dtype=F64),
        "planar3": make_robot("planar3", dtype=F64),
    }


def random_state(n, count=64, seed=0):
    g = torch.Generator().manual_seed(seed)
    q = (torch.rand(count, n, generator=g, dtype=F64) * 2 - 1) * math.pi
    qd = torch.randn(count, n, generator=g, dtype=F64) * 2
    return q, qd


@pytest.mark.parametrize("robot", [*physical_robots().values(), TwoLinkArm("paper", dtype=F64)],
                         ids=[*physical_robots(), "two_link_paper"])
def test_inertia_symmetric_positive_definite(robot):
    q, _ = random_state(robot.n)
    M = robot.inertia(q)
    assert M.shape == (64, robot.n, robot.n)
    torch.testing.assert_close(M, M.transpose(-1, -2), rtol=0, atol=1e-12)
    assert bool((torch.linalg.eigvalsh(M) > 0).all())


@pytest.mark.parametrize("name", list(physical_robots()))
def test_mdot_minus_2c_is_skew(name):
    robot = physical_robots()[name]
    q, qd = random_state(robot.n, count=16)
    _, Mdot = torch.autograd.functional.jvp(robot.inertia, q, qd)  # Ṁ = dM/dq · q̇
    N = Mdot - 2 * robot.coriolis_matrix(q, qd)
    torch.testing.assert_close(N, -N.transpose(-1, -2), rtol=0, atol=1e-11)
    torch.testing.assert_close((robot.coriolis_matrix(q, qd) @ qd[..., None])[..., 0], robot.coriolis(q, qd),
                               rtol=0, atol=1e-11)


@pytest.mark.parametrize("name", list(physical_robots()))
def test_gravity_is_gradient_of_potential(name):
    robot = physical_robots()[name]
    q, _ = random_state(robot.n, count=8)
    q.requires_grad_(True)
    (grad,) = torch.autograd.grad(robot.potential(q).sum(), q)
    torch.testing.assert_close(grad, robot.gravity(q.detach()), rtol=0, atol=1e-12)


def test_forward_dynamics_solves_eq1():
    robot = TwoLinkArm("paper", dtype=F64)
    q, qd = random_state(2)
    u = torch.randn(64, 2, dtype=F64)
    t = torch.linspace(0, 3, 64, dtype=F64)
    qdd = robot.forward_dynamics(q, qd, u, t)
    lhs = (robot.inertia(q) @ qdd[..., None])[..., 0] + robot.coriolis(q, qd) + robot.gravity(q)
    torch.testing.assert_close(lhs, u + PaperDisturbance(dtype=F64)(q, qd, t), rtol=0, atol=1e-10)
    r3 = make_robot("planar3", dtype=F64)
    q3, qd3 = random_state(3)
    qdd3 = r3.forward_dynamics(q3, qd3, torch.ones(3, dtype=F64), 0.0)
    lhs3 = (r3.inertia(q3) @ qdd3[..., None])[..., 0] + r3.coriolis(q3, qd3) + r3.gravity(q3)
    torch.testing.assert_close(lhs3, torch.ones_like(lhs3), rtol=0, atol=1e-10)


def test_paper_preset_formulas_as_printed():
    p = TwoLinkArm.true_parameters()
    robot = TwoLinkArm("paper", disturbance=None, dtype=F64)
    q, qd = random_state(2)
    q1, q2, qd1, qd2 = q[:, 0], q[:, 1], qd[:, 0], qd[:, 1]
    m1, m2, l1, l2, r1, r2, J1, J2 = (p[k] for k in ("m1", "m2", "l1", "l2", "r1", "r2", "J1", "J2"))
    assert (r1, r2) == (l1 / 2, l2 / 2) == (1.0, 0.8)
    M = robot.inertia(q)
    torch.testing.assert_close(M[:, 0, 0], (m1 + m2) * r1**2 + m2 * r2**2 + 2 * m2 * r1 * r2 * torch.cos(q2) + J1)
    torch.testing.assert_close(M[:, 0, 1], m2 * r2**2 + m2 * r1 * r2 * torch.cos(q2))
    torch.testing.assert_close(M[:, 1, 1], torch.full_like(q1, m2 * r2**2 + J2))
    c = robot.coriolis(q, qd)
    torch.testing.assert_close(c[:, 0], -m2 * r1 * r2 * torch.sin(q2) * (2 * qd1 * qd2 + qd2**2))
    torch.testing.assert_close(c[:, 1], m2 * r1 * r2 * torch.sin(q2) * qd1**2)
    g = robot.gravity(q)
    torch.testing.assert_close(g[:, 0], (m1 + m2) * l1 * torch.cos(q2) + m2 * l2 * torch.cos(q1 + q2))
    torch.testing.assert_close(g[:, 1], m2 * l2 * torch.cos(q1 + q2))
    with pytest.raises(ValueError, match="potential"):
        robot.energy(q, qd)


def test_physical_two_link_equals_planar_arm():
    a, b = physical_robots()["two_link_physical"], physical_robots()["planar2"]
    q, qd = random_state(2)
    u = torch.randn(64, 2, dtype=F64)
    for fa, fb in ((a.inertia(q), b.inertia(q)), (a.gravity(q), b.gravity(q)),
                   (a.coriolis_matrix(q, qd), b.coriolis_matrix(q, qd)),
                   (a.forward_dynamics(q, qd, u, 0.0), b.forward_dynamics(q, qd, u, 0.0))):
        torch.testing.assert_close(fa, fb, rtol=0, atol=1e-12)


def pinocchio_model(masses, lengths, armature, g0=9.81):
    pin = pytest.importorskip("pinocchio")
    model = pin.Model()
    parent = 0
    for k, (m, r) in enumerate(zip(masses, lengths)):
        placement = pin.SE3.Identity() if k == 0 else pin.SE3(np.eye(3), np.array([lengths[k - 1], 0.0, 0.0]))
        jid = model.addJoint(parent, pin.JointModelRZ(), placement, f"joint{k + 1}")
        model.appendBodyToJoint(jid, pin.Inertia(m, np.array([r, 0.0, 0.0]), np.zeros((3, 3))), pin.SE3.Identity())
        parent = jid
    model.armature = np.asarray(armature, float)
    model.gravity.linear = np.array([0.0, -g0, 0.0])
    return pin, model


@pytest.mark.parametrize("name", ["two_link_physical", "planar3"])
def test_agrees_with_pinocchio(name):
    robot = physical_robots()[name]
    pin, model = pinocchio_model(robot.masses.tolist(), robot.lengths.tolist(), robot.armature.tolist())
    data = model.createData()
    q, qd = random_state(robot.n, count=10)
    u = torch.randn(10, robot.n, dtype=F64, generator=torch.Generator().manual_seed(1))
    M, c, g = robot.inertia(q), robot.coriolis(q, qd), robot.gravity(q)
    qdd = robot.forward_dynamics(q, qd, u, 0.0)
    for b in range(10):
        qb, vb, ub = q[b].numpy(), qd[b].numpy(), u[b].numpy()
        Mp = pin.crba(model, data, qb)
        Mp = np.triu(Mp) + np.triu(Mp, 1).T
        gp = pin.computeGeneralizedGravity(model, data, qb)
        cp = pin.rnea(model, data, qb, vb, np.zeros(robot.n)) - gp
        ap = pin.aba(model, data, qb, vb, ub)
        np.testing.assert_allclose(M[b].numpy(), Mp, rtol=0, atol=1e-10)
        np.testing.assert_allclose(g[b].numpy(), gp, rtol=0, atol=1e-10)
        np.testing.assert_allclose(c[b].numpy(), cp, rtol=0, atol=1e-10)
        np.testing.assert_allclose(qdd[b].numpy(), ap, rtol=0, atol=1e-10)


@pytest.mark.parametrize("name", ["two_link_physical", "planar3"])
def test_energy_conserved_rk4_fourth_order(name):
    robot = physical_robots()[name]
    q0, qd0 = random_state(robot.n, count=4, seed=3)
    zero = torch.zeros_like(q0)
    E0 = robot.energy(q0, qd0)
    drifts = []
    for dt in (0.02, 0.01):
        q, qd = q0, qd0
        for k in range(round(1.0 / dt)):
            q, qd = rk4(robot.forward_dynamics, k * dt, q, qd, zero, dt)
        drifts.append((robot.energy(q, qd) - E0).abs().max().item())
    ratio = drifts[0] / drifts[1]
    assert drifts[1] < 1e-4 * E0.abs().max().item()
    assert 10 < ratio < 24, f"energy error ratio {ratio} on halving dt; RK4 should give ~16"


@pytest.mark.parametrize("B", [1, 2, 3])
def test_batched_robots_equal_single_robots(B):
    base = TwoLinkArm("paper", dtype=F64)
    batch = base.sample_uncertain(B, generator=torch.Generator().manual_seed(B))
    q, qd = random_state(2, count=B)
    u = torch.randn(B, 2, dtype=F64)
    out = batch.forward_dynamics(q, qd, u, 0.5)
    for b in range(B):
        single = TwoLinkArm("paper", params={k: float(v[b]) for k, v in batch.parameters_dict().items()},
                            dtype=F64)
        torch.testing.assert_close(out[b], single.forward_dynamics(q[b], qd[b], u[b], 0.5), rtol=0, atol=1e-12)
    # Shared parameters broadcast over a (T, B) state batch.
    q2, qd2 = random_state(2, count=6)
    torch.testing.assert_close(base.inertia(q2.view(2, 3, 2)), base.inertia(q2).view(2, 3, 2, 2))


def test_sample_uncertain_range_and_reproducible():
    base = TwoLinkArm("paper", dtype=F64)
    a = base.sample_uncertain(500, rel=0.2, generator=torch.Generator().manual_seed(0))
    b = base.sample_uncertain(500, rel=0.2, generator=torch.Generator().manual_seed(0))
    assert a.batch_shape == (500,) and a.masses.shape == (500, 2)
    torch.testing.assert_close(a.masses, b.masses)
    ratio = torch.cat((a.masses / base.masses, a.armature / base.armature), -1)
    assert bool((ratio >= 0.8).all() and (ratio <= 1.2).all())
    assert ratio.min() < 0.85 and ratio.max() > 1.15
    torch.testing.assert_close(a.lengths, base.lengths.expand(500, 2))
    torch.testing.assert_close(a.link_lengths, base.link_lengths.expand(500, 2))


def test_set_parameters_payload_and_validation():
    robot = TwoLinkArm("paper", batch_shape=(3,), dtype=F64)
    robot.set_parameters(m2=torch.tensor([6.35, 12.7, 6.35], dtype=F64))
    assert robot.masses[:, 1].tolist() == [6.35, 12.7, 6.35]
    assert "masses" in robot.state_dict()
    with pytest.raises(ValueError, match="positive"):
        robot.set_parameters(m1=0.0)
    with pytest.raises(ValueError, match="positive"):
        PlanarArm(2, (1.0, -1.0), (1.0, 1.0), (1.0, 1.0))
    with pytest.raises(ValueError, match="positive"):
        TwoLinkArm(params={"l1": -2.0})
    with pytest.raises(ShapeError):
        robot.set_parameters(masses=torch.ones(4, 2))
    with pytest.raises(ShapeError):
        PlanarArm(3, (1.0, 1.0), (1.0, 1.0, 1.0), (1.0, 1.0, 1.0))
    with pytest.raises(ConfigError, match="m1"):
        robot.set_parameters(mass=1.0)
    with pytest.raises(ConfigError, match="gravity"):
        robot.set_parameters(gravity=9.81)
    with pytest.raises(ConfigError, match="m2"):
        TwoLinkArm(params={"m3": 1.0})


def test_unknown_presets_are_listed():
    with pytest.raises(ValueError, match="paper.*physical"):
        TwoLinkArm("heavy")
    with pytest.raises(ValueError, match="planar3"):
        make_robot("nope")
    assert set(ROBOTS) == {"paper", "physical", "planar3"}
    with pytest.raises(ValueError, match="choose one of"):
        make_disturbance("wind")


def test_nominal_and_true_parameters():
    assert TwoLinkArm.true_parameters() == dict(m1=0.5, m2=6.35, l1=2.0, l2=1.6, r1=1.0, r2=0.8, J1=5.0, J2=5.0)
    nom = TwoLinkArm.paper_nominal(dtype=F64)
    assert nom.masses.tolist() == [0.48, 6.30] and nom.armature.tolist() == [4.8, 5.1]
    assert isinstance(nom.disturbance, NoDisturbance)
    assert isinstance(TwoLinkArm.paper_true().disturbance, PaperDisturbance)


def test_paper_disturbance_values_and_n_check():
    d = PaperDisturbance(dtype=F64)
    qd = torch.tensor([[0.3, -0.7]], dtype=F64)
    t = 1.3
    want = [2.0 * math.sin(0.3) + 2.5 * math.sin(-0.7) + 0.5 * math.sin(t),
            5.0 * math.sin(0.3) + 4.0 * math.sin(-0.7) + 0.4 * math.sin(t)]
    torch.testing.assert_close(d(qd, qd, t)[0], torch.tensor(want, dtype=F64))
    with pytest.raises(ShapeError, match="n = 2"):
        d(torch.zeros(3), torch.zeros(3), 0.0)
    fd = FunctionDisturbance(lambda q, qd, t: -0.1 * qd)
    torch.testing.assert_close(fd(qd, qd, 0.0), -0.1 * qd)


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_dtypes(dtype):
    robot = TwoLinkArm("paper", dtype=dtype)
    q = torch.zeros(4, 2, dtype=dtype)
    out = robot.forward_dynamics(q, q, q, torch.tensor(0.0, dtype=dtype))
    assert out.dtype == dtype and bool(torch.isfinite(out).all())
    r3 = make_robot("planar3", dtype=dtype)
    assert r3.forward_dynamics(torch.zeros(2, 3, dtype=dtype), torch.zeros(2, 3, dtype=dtype),
                               torch.zeros(2, 3, dtype=dtype), 0.0).dtype == dtype
