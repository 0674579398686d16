"""The MuJoCo plant (neurofuzzy.plants.mujoco): MuJoCo's dynamics of the generated MJCF against
TwoLinkArm / PlanarArm, the closed loop through ControlStep, divergence, and the eval scenario."""
import copy
import sys

import numpy as np
import pytest
import torch

pytest.importorskip("mujoco")

from neurofuzzy import (ComputedTorqueController, PaperTrajectory, PDController, PlanarArm, TwoLinkArm,  # noqa: E402
                        simulate)
from neurofuzzy.experiments import scenarios as ex  # noqa: E402
from neurofuzzy.sim.engines.base import Divergence  # noqa: E402
from neurofuzzy.errors import ConfigError, ShapeError  # noqa: E402
from neurofuzzy.plants.mujoco import POINT_INERTIA, MujocoArm, arm_mjcf  # noqa: E402
from neurofuzzy.sim.engines.mujoco import simulate_mujoco  # noqa: E402

F64 = torch.float64
#: MuJoCo against the closed form, float64, N m or kg m²: the 1e-12 kg m² point inertias
#: (POINT_INERTIA) account for up to about 1e-11, rounding for the rest.
TOL = 1e-9


def physical(**kw):
    return TwoLinkArm.paper_true("physical", dtype=F64, **kw)


def chain3():
    return PlanarArm(3, masses=[0.5, 6.35, 1.0], lengths=[1.0, 0.8, 0.6], armature=[5.0, 5.0, 5.0], dtype=F64)


def random_states(n, count=50, seed=0):
    rng = np.random.default_rng(seed)
    return (rng.uniform(-np.pi, np.pi, (count, n)), rng.uniform(-3, 3, (count, n)), rng.uniform(-10, 10, (count, n)))


@pytest.mark.parametrize("make", [lambda: physical(disturbance=None), chain3], ids=["two_link_physical", "chain3"])
def test_inverse_dynamics_and_mass_matrix_agree_with_the_closed_form(make):
    """mj_inverse = M(q) q̈ + C(q, q̇) q̇ + G(q) and mj_fullM = M(q) at random states."""
    robot = make()
    plant = MujocoArm(robot, 1)
    for q, qd, qdd in zip(*random_states(robot.n)):
        tq, tqd = torch.tensor(q)[None], torch.tensor(qd)[None]
        M = robot.inertia(tq)[0]
        tau = M @ torch.tensor(qdd) + robot.coriolis(tq, tqd)[0] + robot.gravity(tq)[0]
        np.testing.assert_allclose(plant.inertia(0, q), M.numpy(), rtol=0, atol=TOL)
        np.testing.assert_allclose(plant.inverse_dynamics(0, q, qd, qdd), tau.numpy(), rtol=0, atol=TOL)
    # the coupling is really there: the off-diagonal M12 changes with q2
    zero, bent = np.zeros(robot.n), np.zeros(robot.n)
    bent[1] = 1.5
    assert abs(plant.inertia(0, zero)[0, 1] - plant.inertia(0, bent)[0, 1]) > 1.0


def test_forward_dynamics_with_the_paper_disturbance_as_applied_force():
    """With d(q, q̇, t) of Sec. 6 as qfrc_applied, MuJoCo's q̈ is TwoLinkArm.forward_dynamics."""
    robot = physical()  # the paper's friction and external torque
    plant = MujocoArm(robot, 1)
    rng = np.random.default_rng(1)
    for q, qd, _ in zip(*random_states(2, 20, seed=2)):
        u, t = rng.uniform(-100, 100, 2), float(rng.uniform(0, 20))
        expect = robot.forward_dynamics(torch.tensor(q)[None], torch.tensor(qd)[None], torch.tensor(u)[None],
                                        torch.tensor(t, dtype=F64))[0]
        np.testing.assert_allclose(plant.forward_dynamics(0, q, qd, u, t), expect.numpy(), rtol=0, atol=TOL)
    other = physical(disturbance=lambda q, qd, t: torch.stack((torch.cos(q[..., 0]) * qd[..., 1], -qd[..., 0]), -1))
    q, qd, u = np.array([0.3, -0.7]), np.array([1.5, -2.0]), np.array([10.0, -5.0])
    expect = other.forward_dynamics(torch.tensor(q)[None], torch.tensor(qd)[None], torch.tensor(u)[None], 0.5)[0]
    np.testing.assert_allclose(MujocoArm(other, 1).forward_dynamics(0, q, qd, u, 0.5), expect.numpy(), rtol=0, atol=TOL)
    no_d = MujocoArm(physical(disturbance=None), 1)
    assert np.abs(no_d.forward_dynamics(0, [0.1, 0.2], [1.0, -1.0], [0.0, 0.0], 1.0)
                  - plant.forward_dynamics(0, [0.1, 0.2], [1.0, -1.0], [0.0, 0.0], 1.0)).max() > 0.1


def test_the_mjcf_is_made_of_the_robot_numbers():
    """A changed mass, length, rotor inertia or g0 changes the MJCF and MuJoCo's model; each
    element of a sampled batch gets its own; an event's change reaches the running model."""
    mujoco = pytest.importorskip("mujoco")
    robot = physical()
    base = mujoco.MjModel.from_xml_string(arm_mjcf(robot))
    assert base.body_mass[1:].tolist() == robot.masses.tolist()
    assert base.dof_armature.tolist() == robot.armature.tolist()
    assert base.body_ipos[1:, 0].tolist() == robot.lengths.tolist() and base.body_pos[2, 0] == robot.lengths[0]
    assert base.opt.gravity.tolist() == [0.0, -9.81, 0.0] and base.opt.timestep == 1e-3
    assert base.opt.integrator == int(mujoco.mjtIntegrator.mjINT_RK4)
    assert base.body_inertia[1:].max() == POINT_INERTIA
    robot.set_parameters(m2=7.25, r1=1.1, J2=4.5, gravity=9.0)
    m = mujoco.MjModel.from_xml_string(arm_mjcf(robot, integrator="Euler", dt=5e-4))
    assert m.body_mass[2] == 7.25 and m.body_pos[2, 0] == 1.1 and m.body_ipos[1, 0] == 1.1
    assert m.dof_armature[1] == 4.5 and m.opt.gravity[1] == -9.0 and m.opt.timestep == 5e-4
    assert m.opt.integrator == int(mujoco.mjtIntegrator.mjINT_EULER)
    batch = physical().sample_uncertain(3, generator=torch.Generator().manual_seed(0))
    plant = MujocoArm(batch, 3)
    for b in range(3):
        assert plant.models[b].body_mass[1:].tolist() == batch.masses[b].tolist()
        np.testing.assert_allclose(plant.inertia(b, [0.3, -0.4]), batch.inertia(torch.tensor([0.3, -0.4],
                                   dtype=F64))[b].numpy(), rtol=0, atol=TOL)
    batch.set_parameters(m2=2 * batch.masses[..., 1])  # a payload, as an event does it
    plant.sync_parameters()
    for b in range(3):
        np.testing.assert_allclose(plant.inertia(b, [0.3, -0.4]), batch.inertia(torch.tensor([0.3, -0.4],
                                   dtype=F64))[b].numpy(), rtol=0, atol=TOL)


def test_computed_torque_with_the_true_model_tracks_the_mujoco_arm():
    """Without the disturbance, computed torque with the true model leaves only the error of the
    torque's zero-order hold: started on the reference, |e| stays below 1e-4 rad, and MuJoCo's RK4
    gives the analytic plant's RK4 run to 1e-9 rad. With the disturbance, the two runs agree
    closely (they differ in where d is evaluated) and the uncompensated friction shows."""
    traj = PaperTrajectory(dtype=F64)
    q0 = traj(0.0).q[None].clone()
    qd0 = traj(0.0).qd[None].clone()
    plain = physical(disturbance=None)
    ct = ComputedTorqueController(copy.deepcopy(plain), kp=100.0, kv=65.0)
    res = simulate_mujoco(plain, ct, traj, q0, qd0, t_end=1.0)
    assert res.e.shape == (1000, 1, 2) and not res.diverged.any()
    assert float(res.e.abs().max()) < 1e-4
    analytic = simulate(plain, ct, traj, q0, qd0, t_end=1.0)
    torch.testing.assert_close(res.e, analytic.e, rtol=0, atol=1e-9)
    robot = physical()
    mj = simulate_mujoco(robot, ct, traj, q0, qd0, t_end=1.0, record_every=10)
    ref = simulate(robot, ct, traj, q0, qd0, t_end=1.0, record_every=10)
    assert torch.equal(mj.t, ref.t) and mj.t_final == ref.t_final and mj.n_steps == ref.n_steps
    assert 1e-4 < float(mj.e.abs().max()) < 1e-2  # the uncompensated friction shows
    torch.testing.assert_close(mj.e, ref.e, rtol=0, atol=1e-5)
    torch.testing.assert_close(mj.u, ref.u, rtol=0, atol=1e-2)


def test_a_payload_event_reaches_the_mujoco_models():
    """m2 doubles at t = 0.5 s: the MuJoCo run follows the analytic run through the change."""
    traj = PaperTrajectory(dtype=F64)
    q0, qd0 = traj(0.0).q[None].clone(), torch.zeros(1, 2, dtype=F64)
    events = [(0.5, lambda r: r.set_parameters(m2=2 * r.masses[..., 1]))]
    runs = [sim(physical(disturbance=None), PDController(2, dtype=F64), traj, q0, qd0, t_end=1.0, events=events)
            for sim in (simulate_mujoco, simulate)]
    torch.testing.assert_close(runs[0].e, runs[1].e, rtol=0, atol=1e-9)
    still = simulate_mujoco(physical(disturbance=None), PDController(2, dtype=F64), traj, q0, qd0, t_end=1.0)
    assert float((still.e[-1] - runs[0].e[-1]).abs().max()) > 1e-3


def test_a_diverging_element_is_frozen_alone_at_its_last_good_state():
    traj = PaperTrajectory(dtype=F64)
    q0, qd0 = traj(0.0).q.expand(2, 2) + 0.2, torch.zeros(2, 2, dtype=F64)
    pd = PDController(2, kp=torch.tensor([[2000.0], [-2000.0]], dtype=F64), kv=500.0, batch_shape=(2,), dtype=F64)
    robot = physical()
    res = simulate_mujoco(robot, pd, traj, q0, qd0, t_end=1.0, q_limit=2.0)
    assert res.diverged.tolist() == [False, True]
    assert res.diverged_reason.tolist() == [int(Divergence.NONE), int(Divergence.STATE_LIMIT)]
    k = int(res.diverged_step[1])
    assert 0 < k < res.n_steps
    assert torch.equal(res.q_final[1], res.q[k, 1])
    assert torch.equal(res.u[k + 1:, 1], torch.zeros_like(res.u[k + 1:, 1]))
    alone = simulate_mujoco(robot, PDController(2, kp=2000.0, kv=500.0, batch_shape=(1,), dtype=F64), traj,
                            q0[:1], qd0[:1], t_end=1.0, q_limit=2.0)
    torch.testing.assert_close(alone.q[:, 0], res.q[:, 0], rtol=0, atol=1e-12)
    torch.testing.assert_close(alone.u[:, 0], res.u[:, 0], rtol=0, atol=1e-9)


def test_mujoco_scenario_runs_every_controller_of_the_physical_scenario():
    from neurofuzzy.experiments.results import scenario_rows

    cfg = ex.scenario_config("mujoco", {"periods": 0.01, "batch": 2})
    runs = ex.SCENARIOS["mujoco"][0](cfg, {})
    physical_labels = [v.label for v in ex.paper_variants(cfg, ablation=True, prior=True)]
    physical_labels += ex.build_baselines(ex.build_setup(cfg)).labels
    assert sorted(runs) == sorted(physical_labels)
    # every seed is its own sampled robot, so PD runs per seed too, and its two runs differ
    assert runs[physical_labels[0]].seeds == [0, 1] and runs["PD (no model)"].seeds == [0, 1]
    assert not torch.equal(runs["PD (no model)"].stats.u_sq[0], runs["PD (no model)"].stats.u_sq[1])
    assert all(o.stats.steps.sum() == 80 * len(o.seeds) for o in runs.values())
    metrics = scenario_rows(runs, cfg.to_dict())
    assert set(metrics) == set(physical_labels)
    assert all(not any(row["diverged"]) for row in metrics.values())
    # the two c_u(0) draws differ, so their torques do; the law's dead-zone test ran on every step
    u = runs[physical_labels[0]].stats.u_sq
    assert not torch.equal(u[0], u[1])
    assert runs[physical_labels[0]].stats.law_steps.tolist() == [[80], [80]]
    assert runs["PD (no model)"].stats.law_steps.sum() == 0


def test_bad_setups_are_refused_with_what_is_allowed(monkeypatch):
    with pytest.raises(ConfigError, match="'paper' preset"):
        MujocoArm(TwoLinkArm.paper_true("paper", dtype=F64), 1)
    with pytest.raises(ConfigError, match="RK4"):
        arm_mjcf(physical(), integrator="rk5")
    with pytest.raises(ConfigError, match="no MuJoCo counterpart"):
        ex.SCENARIOS["mujoco"][0](ex.scenario_config("mujoco", {"integrator": "euler", "periods": 0.01}), {})
    traj = PaperTrajectory(dtype=F64)
    q0 = torch.zeros(3, 2, dtype=F64)
    with pytest.raises(ShapeError, match="batch_shape \\(3,\\)"):
        simulate_mujoco(physical(), PDController(2, batch_shape=(2,), dtype=F64), traj, q0, q0, t_end=0.01)
    monkeypatch.setitem(sys.modules, "mujoco", None)  # as if not installed
    with pytest.raises(ConfigError, match=r'pip install -e "\.\[mujoco\]"'):
        MujocoArm(physical(), 1)
