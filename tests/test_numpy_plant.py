"""The independent NumPy plant agrees with the torch plant and the torch loop."""
import math

import numpy as np
import pytest
import torch

from neurofuzzy.testing import numpy_plant as ref
from neurofuzzy.plants.arms import PlanarArm, TwoLinkArm, make_robot
from neurofuzzy.sim.simulation import simulate
from neurofuzzy.sim.trajectories import PaperTrajectory, QuinticTrajectory

F64 = torch.float64
KP, KV = 400.0, 80.0


def torch_pd(t, q, qd, r):
    return KP * (r.q - q) + KV * (r.qd - qd)


def numpy_pd(t, q, qd, qr, qdr, qddr):
    return KP * (qr - q) + KV * (qdr - qd)


def planar_params(robot):
    return robot.masses.tolist(), robot.lengths.tolist(), robot.armature.tolist(), float(robot.g0)


def numpy_terms(robot):
    if isinstance(robot, TwoLinkArm):
        p = {k: float(v) for k, v in robot.parameters_dict().items()}
        return lambda q, qd: ref.two_link_terms(q, qd, p, robot.preset, float(robot.g0))
    masses, lengths, armature, g0 = planar_params(robot)
    return lambda q, qd: ref.planar_terms(q, qd, masses, lengths, armature, g0)


ROBOTS = {
    "paper": lambda: TwoLinkArm("paper", dtype=F64),
    "physical": lambda: TwoLinkArm("physical", dtype=F64),
    "planar3": lambda: make_robot("planar3", dtype=F64),
    "planar2": lambda: PlanarArm(2, (0.5, 6.35), (1.0, 0.8), (5.0, 5.0), dtype=F64),
}


@pytest.mark.parametrize("name", list(ROBOTS))
def test_terms_match_torch(name):
    robot = ROBOTS[name]()
    terms = numpy_terms(robot)
    rng = np.random.default_rng(0)
    for _ in range(20):
        q, qd = rng.uniform(-math.pi, math.pi, robot.n), rng.normal(0, 2, robot.n)
        M, c, g = terms(q, qd)
        tq, tqd = torch.tensor(q), torch.tensor(qd)
        np.testing.assert_allclose(M, robot.inertia(tq).numpy(), rtol=0, atol=1e-12)
        np.testing.assert_allclose(c, robot.coriolis(tq, tqd).numpy(), rtol=0, atol=1e-12)
        np.testing.assert_allclose(g, robot.gravity(tq).numpy(), rtol=0, atol=1e-12)


def test_jacobian_chain_equals_closed_form_two_link():
    p = TwoLinkArm.true_parameters()
    rng = np.random.default_rng(1)
    for _ in range(20):
        q, qd = rng.uniform(-3, 3, 2), rng.normal(0, 2, 2)
        a = ref.two_link_terms(q, qd, p, "physical")
        b = ref.planar_terms(q, qd, [p["m1"], p["m2"]], [p["r1"], p["r2"]], [p["J1"], p["J2"]])
        for x, y in zip(a, b):
            np.testing.assert_allclose(x, y, rtol=0, atol=1e-12)


def test_paper_closed_loop_1000_steps_matches_torch():
    robot = TwoLinkArm("paper", dtype=F64)
    q0, qd0 = np.array([-1.5, -1.2]), np.zeros(2)
    res = simulate(robot, torch_pd, PaperTrajectory(dtype=F64), torch.tensor(q0)[None], torch.tensor(qd0)[None],
                   t_end=1.0)
    dyn = ref.make_dynamics(numpy_terms(robot), ref.paper_disturbance)
    t, q, qd, u, qf, qdf = ref.simulate_numpy(dyn, numpy_pd, ref.paper_reference, q0, qd0, t_end=1.0)
    assert len(t) == res.n_steps == 1000
    np.testing.assert_allclose(res.t.numpy(), t, rtol=0, atol=1e-12)
    np.testing.assert_allclose(res.q[:, 0].numpy(), q, rtol=0, atol=1e-10)
    np.testing.assert_allclose(res.qd[:, 0].numpy(), qd, rtol=0, atol=1e-10)
    np.testing.assert_allclose(res.u[:, 0].numpy(), u, rtol=0, atol=1e-8)
    np.testing.assert_allclose(res.q_final[0].numpy(), qf, rtol=0, atol=1e-10)


@pytest.mark.parametrize("integrator", ["euler", "semi_implicit", "rk4"])
def test_planar3_substeps_match_torch(integrator):
    robot = make_robot("planar3", dtype=F64)
    q0, qd0 = np.array([0.3, -0.5, 0.8]), np.array([0.1, 0.0, -0.2])
    target = np.array([0.5, 0.2, -0.3])
    hold = QuinticTrajectory(torch.tensor(target), torch.tensor(target), dtype=F64)  # constant target
    res = simulate(robot, torch_pd, hold, torch.tensor(q0)[None], torch.tensor(qd0)[None], t_end=0.3,
                   dt=5e-4, control_period=2e-3, integrator=integrator)
    masses, lengths, armature, g0 = planar_params(robot)
    dyn = ref.make_dynamics(lambda q, qd: ref.planar_terms(q, qd, masses, lengths, armature, g0))
    hold_np = lambda t: (target, np.zeros(3), np.zeros(3))  # noqa: E731
    _, q, qd, _, qf, qdf = ref.simulate_numpy(dyn, numpy_pd, hold_np, q0, qd0, t_end=0.3, dt=5e-4,
                                              control_period=2e-3, integrator=integrator)
    np.testing.assert_allclose(res.q[:, 0].numpy(), q, rtol=0, atol=1e-10)
    np.testing.assert_allclose(res.qd_final[0].numpy(), qdf, rtol=0, atol=1e-10)


def test_paper_reference_matches_torch_trajectory():
    traj = PaperTrajectory(dtype=F64)
    for t in np.linspace(0, 8, 17):
        for a, b in zip(ref.paper_reference(t), traj(float(t))):
            np.testing.assert_allclose(a, b.numpy(), rtol=0, atol=1e-13)
