"""Baselines: the Slotine–Li regressor, computed torque, and the controller bank."""
import pytest
import torch
from torch import nn

from neurofuzzy import PaperTrajectory, TwoLinkArm, simulate
from neurofuzzy.control.baselines import (
    ComputedTorqueController,
    ControllerBank,
    PDController,
    SlotineLiController,
    two_link_parameters,
    two_link_regressor,
)
from neurofuzzy.sim.period_stats import LAW_ROWS
from neurofuzzy.sim.trajectories import Reference

F64 = torch.float64


@pytest.mark.parametrize("preset", ["paper", "physical"])
def test_regressor_times_parameters_is_inverse_dynamics(preset):
    torch.manual_seed(0)
    robot = TwoLinkArm.paper_true(preset, dtype=F64, disturbance=None)
    q, qd, r, v = (torch.randn(16, 2, dtype=F64) for _ in range(4))
    Y = two_link_regressor(q, qd, r, v, preset)
    a = two_link_parameters(robot)
    lhs = (Y @ a[..., None])[..., 0]
    M, C, g = robot.inertia(q), robot.coriolis_matrix(q, qd), robot.gravity(q)
    rhs = (M @ v[..., None])[..., 0] + (C @ r[..., None])[..., 0] + g
    assert torch.allclose(lhs, rhs, atol=1e-12)


def test_computed_torque_with_exact_model_and_no_disturbance_gives_linear_error_dynamics():
    robot = TwoLinkArm.paper_true("physical", dtype=F64, disturbance=None)
    traj = PaperTrajectory(dtype=F64)
    ct = ComputedTorqueController(robot, 100.0, 65.0)
    q0 = torch.tensor([[-1.5, -1.2]], dtype=F64)
    res = simulate(robot, ct, traj, q0, torch.zeros_like(q0), t_end=2.0, dt=5e-4, control_period=5e-4)
    # ë + 65 ė + 100 e = 0 from e(0) = q0 − q_d(0), ė(0) = −q̇_d(0): the slow pole is ≈ −1.56 1/s
    e_end = res.e[-1].abs().max()
    assert e_end < 2.2 * torch.exp(torch.tensor(-1.5 * 1.9))


def test_slotine_li_adapts_and_beats_its_frozen_self():
    robot = TwoLinkArm.paper_true("physical", dtype=F64)
    nominal = TwoLinkArm.paper_nominal("physical", dtype=F64)
    traj = PaperTrajectory(dtype=F64)
    q0 = traj(0.0).q[None].clone()
    runs = {}
    for adapt in (False, True):
        sl = SlotineLiController(nominal, batch_shape=(1,))
        a0 = sl.a_hat.clone()
        runs[adapt] = simulate(robot, sl, traj, q0, torch.zeros_like(q0), t_end=8.0, dt=2e-3, control_period=2e-3,
                               adapt=adapt, record_every=10)
        assert torch.equal(sl.a_hat, a0) != adapt
    last = lambda r: r.e[r.t >= 4.0].square().mean().sqrt()  # noqa: E731
    assert last(runs[True]) < last(runs[False])


def test_bank_equals_separate_runs():
    robot = TwoLinkArm.paper_true("paper", dtype=F64)
    nominal = TwoLinkArm.paper_nominal("paper", dtype=F64)
    traj = PaperTrajectory(dtype=F64)
    members = {"pd": PDController(2, dtype=F64), "ct": ComputedTorqueController(nominal),
               "sl": SlotineLiController(nominal, batch_shape=(2,))}
    bank = ControllerBank(members, [1, 1, 2])
    q0 = torch.tensor([[-1.5, -1.2]] * 4, dtype=F64)
    res = simulate(robot, bank, traj, q0, torch.zeros_like(q0), t_end=0.3)
    singles = [
        simulate(robot, PDController(2, dtype=F64), traj, q0[:1], torch.zeros_like(q0[:1]), t_end=0.3).q,
        simulate(robot, ComputedTorqueController(nominal), traj, q0[:1], torch.zeros_like(q0[:1]), t_end=0.3).q,
        simulate(robot, SlotineLiController(nominal, batch_shape=(2,)), traj, q0[:2], torch.zeros_like(q0[:2]),
                 t_end=0.3).q,
    ]
    assert torch.allclose(res.q, torch.cat(singles, 1), atol=1e-12, rtol=0)


def test_slotine_li_refuses_other_robots():
    from neurofuzzy import PlanarArm

    with pytest.raises(ValueError, match="two-link"):
        SlotineLiController(PlanarArm(3, masses=[1.0] * 3, lengths=[1.0] * 3, armature=[1.0] * 3))


class _Reports(nn.Module):
    """A controller that applies no torque and whose ``adapt_`` returns the given per-row diagnostics."""

    def __init__(self, **makers):
        super().__init__()
        self.makers = makers
        self.register_buffer("z", torch.zeros(1, dtype=F64))

    def forward(self, t, q, qd, ref):
        return torch.zeros_like(q)

    def adapt_(self, t, q, qd, ref, u, dt, active=None):
        return {key: make(q.shape[0]) for key, make in self.makers.items()}


def _law(theta=3.0):
    """A stand-in for the adaptive controller's diagnostics (``period_stats.LAW_DIAGNOSTICS``)."""
    return _Reports(in_dead_zone=lambda k: torch.ones(k, dtype=torch.bool),
                    projecting_joints=lambda k: torch.ones(k, 2, dtype=torch.bool),
                    rescaled_joints=lambda k: torch.zeros(k, 2, dtype=torch.bool),
                    theta_norms=lambda k: torch.full((k, 2), theta, dtype=F64))


def _adapt(bank, B):
    q = torch.zeros(B, 2, dtype=F64)
    return bank.adapt_(0.0, q, q, Reference(q, q, q), q, 1e-3)


def test_a_bank_merges_its_members_diagnostics_and_marks_only_the_laws_rows():
    """Law rows are those of members that return the law's diagnostics, through a nested bank
    too; a member returning other diagnostics adds its key and no law rows; PD returns none."""
    inner = ControllerBank({"law": _law(), "pd": PDController(2, dtype=F64)}, [2, 1])
    bank = ControllerBank({"inner": inner, "v": _Reports(V=lambda k: torch.full((k,), 7.0, dtype=F64)),
                           "law2": _law(5.0)}, [3, 1, 2])
    d = _adapt(bank, 6)
    assert d[LAW_ROWS].tolist() == [True, True, False, False, True, True]
    assert d["in_dead_zone"].tolist() == [True, True, False, False, True, True]
    assert d["theta_norms"][:, 0].tolist() == [3.0, 3.0, 0.0, 0.0, 5.0, 5.0]
    assert d["V"].tolist() == [0.0, 0.0, 0.0, 7.0, 0.0, 0.0]
    assert _adapt(ControllerBank({"pd": PDController(2, dtype=F64)}, [2]), 2) is None


def test_a_bank_refuses_one_diagnostic_with_two_dtypes_or_shapes():
    for other in (lambda k: torch.ones(k, dtype=torch.bool), lambda k: torch.ones(k, 2, dtype=F64)):
        bank = ControllerBank({"a": _Reports(V=lambda k: torch.ones(k, dtype=F64)), "b": _Reports(V=other)}, [1, 1])
        with pytest.raises(ValueError, match="member 'b' returns diagnostic 'V'"):
            _adapt(bank, 2)
