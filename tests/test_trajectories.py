"""Trajectories: analytic derivatives vs finite differences, the Sec. 6 formulas, batching."""
import math

import pytest
import torch

from neurofuzzy.errors import ShapeError
from neurofuzzy.sim.trajectories import TRAJECTORIES, PaperTrajectory, QuinticTrajectory, Reference, SinusoidTrajectory

F64 = torch.float64


def trajectories():
    g = torch.Generator().manual_seed(0)
    return {
        "paper": PaperTrajectory(dtype=F64),
        "sinusoid_batched": SinusoidTrajectory(torch.rand(3, 2, 4, generator=g, dtype=F64),
                                               torch.rand(3, 2, 4, generator=g, dtype=F64) * 5,
                                               phase=torch.rand(3, 2, 4, generator=g, dtype=F64),
                                               offset=torch.rand(2, dtype=F64), dtype=F64),
        "quintic": QuinticTrajectory(torch.tensor([[0.0, 1.0], [-1.0, 2.0]], dtype=F64),
                                     torch.tensor([[1.0, -1.0], [0.5, 0.0]], dtype=F64),
                                     t_start=0.5, duration=torch.tensor([2.0, 3.0], dtype=F64), dtype=F64),
    }


@pytest.mark.parametrize("name", list(trajectories()))
def test_derivatives_match_central_differences(name):
    traj = trajectories()[name]
    h = 1e-5
    for t in (0.1, 0.9, 1.7, 2.6, 3.3):
        ref, up, dn = traj(t), traj(t + h), traj(t - h)
        torch.testing.assert_close(ref.qd, (up.q - dn.q) / (2 * h), rtol=0, atol=1e-8)
        torch.testing.assert_close(ref.qdd, (up.qd - dn.qd) / (2 * h), rtol=0, atol=1e-7)


def test_paper_trajectory_formulas_and_period():
    traj = PaperTrajectory(dtype=F64)
    t = torch.linspace(0, 16, 101, dtype=F64)
    ref = traj(t)
    assert ref.q.shape == (101, 2)
    torch.testing.assert_close(ref.q[:, 0], math.pi / 12 * torch.sin(0.5 * math.pi * t), rtol=0, atol=1e-14)
    want2 = 2.5 * math.pi / 12 * torch.cos(0.5 * math.pi * t) + 2.5 * math.pi / 24 * torch.cos(0.25 * math.pi * t)
    torch.testing.assert_close(ref.q[:, 1], want2, rtol=0, atol=1e-14)
    assert traj.period == 8.0
    for x, y in zip(traj(t + traj.period), ref):
        torch.testing.assert_close(x, y, rtol=0, atol=1e-12)
    torch.testing.assert_close(traj(0.0).q, torch.tensor([0.0, 2.5 * math.pi / 12 + 2.5 * math.pi / 24], dtype=F64))


@pytest.mark.parametrize("name", list(trajectories()))
def test_time_forms_agree(name):
    traj = trajectories()[name]
    a, b = traj(1.25), traj(torch.tensor(1.25, dtype=F64))
    c = traj(torch.full((3,) if name == "sinusoid_batched" else (2,), 1.25, dtype=F64))
    for x, y, z in zip(a, b, c):
        torch.testing.assert_close(x, y)
        torch.testing.assert_close(x.expand_as(z), z)


def test_batched_sinusoid_equals_single():
    traj = trajectories()["sinusoid_batched"]
    t = torch.tensor([0.3, 1.1, 2.0], dtype=F64)
    out = traj(t)
    assert out.q.shape == (3, 2)
    for b in range(3):
        single = SinusoidTrajectory(traj.amplitude[b], traj.omega[b], traj.phase[b], traj.offset[b], dtype=F64)
        for x, y in zip(out, single(float(t[b]))):
            torch.testing.assert_close(x[b], y, rtol=0, atol=1e-14)


def test_a_batched_sinusoid_over_a_grid_of_times_gives_each_robot_and_time_its_own_bits():
    """Times ``(T, B)`` against a batch of ``B`` trajectories: ``(T, B, n)``, each entry bitwise the
    robot's own trajectory at that time alone (the times broadcast along the batch dims)."""
    traj = trajectories()["sinusoid_batched"]
    t = torch.rand(5, 3, generator=torch.Generator().manual_seed(2), dtype=F64) * 9
    out = traj(t)
    assert out.q.shape == out.qd.shape == out.qdd.shape == (5, 3, 2)
    for b in range(3):
        single = SinusoidTrajectory(traj.amplitude[b], traj.omega[b], traj.phase[b], traj.offset[b], dtype=F64)
        for i in range(5):
            assert all(torch.equal(x[i, b], y) for x, y in zip(out, single(t[i, b])))


def test_quintic_rest_to_rest_and_hold():
    traj = trajectories()["quintic"]
    t_end = torch.tensor([2.5, 3.5], dtype=F64)
    start, end = traj(torch.tensor([0.5, 0.5], dtype=F64)), traj(t_end)
    torch.testing.assert_close(start.q, traj.q_start)
    torch.testing.assert_close(end.q, traj.q_start + traj.delta)
    for ref in (start, end, traj(-1.0), traj(10.0)):
        assert ref.qd.abs().max() == 0 and ref.qdd.abs().max() == 0
    torch.testing.assert_close(traj(10.0).q, traj.q_start + traj.delta)


def test_reference_is_named_tuple_and_registry():
    ref = PaperTrajectory()(0.0)
    assert isinstance(ref, Reference) and ref._fields == ("q", "qd", "qdd")
    assert set(TRAJECTORIES) == {"paper", "sinusoid", "quintic"}


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_dtype(dtype):
    for traj in (PaperTrajectory(dtype=dtype), QuinticTrajectory(torch.zeros(2), torch.ones(2), dtype=dtype)):
        assert traj(torch.tensor(0.5, dtype=torch.float64)).q.dtype == dtype


def test_bad_shapes():
    with pytest.raises(ShapeError):
        SinusoidTrajectory(torch.ones(2), torch.ones(2))
    with pytest.raises(ShapeError):
        SinusoidTrajectory(torch.ones(2, 3), torch.ones(2, 4))
    with pytest.raises(ShapeError):
        QuinticTrajectory(torch.zeros(2), torch.ones(3))
    with pytest.raises(ValueError, match="duration"):
        QuinticTrajectory(torch.zeros(2), torch.ones(2), duration=0.0)


@pytest.mark.parametrize("dtype", [torch.float32, F64])
def test_sinusoid_terms_add_in_order_whatever_the_times(dtype):
    """``q_d``, ``q̇_d``, ``q̈_d`` add their K terms in the order of k: a vector of times gives each
    time's bits alone, and with the paper's two terms the bits of torch's ``sum`` over them."""
    g = torch.Generator().manual_seed(3)
    traj = SinusoidTrajectory(torch.rand(2, 5, generator=g, dtype=F64), torch.rand(2, 5, generator=g, dtype=F64) * 5,
                              phase=torch.rand(2, 5, generator=g, dtype=F64), offset=[0.1, -0.2], dtype=dtype)
    t = torch.linspace(0.0, 7.0, 301, dtype=dtype)
    ref = traj(t)
    arg = traj.omega * t[:, None, None] + traj.phase
    terms = traj.amplitude * torch.sin(arg)
    expect = terms[..., 0]
    for k in range(1, 5):
        expect = expect + terms[..., k]
    assert torch.equal(ref.q, traj.offset + expect)
    for i in (0, 150, 300):
        one = traj(t[i])
        assert all(torch.equal(a[i], b) for a, b in zip(ref, one))
    paper = PaperTrajectory(dtype=dtype)
    arg = paper.omega * t[:, None, None] + paper.phase
    aw = paper.amplitude * paper.omega
    got = paper(t)
    assert torch.equal(got.q, paper.offset + (paper.amplitude * torch.sin(arg)).sum(-1))
    assert torch.equal(got.qd, (aw * torch.cos(arg)).sum(-1))
    assert torch.equal(got.qdd, -(aw * paper.omega * torch.sin(arg)).sum(-1))


@pytest.mark.parametrize("dtype", [torch.float32, F64])
def test_a_tabulated_sinusoid_has_the_bits_of_its_calls_stacked(dtype):
    """``tabulate(t)``, computed with the times last, is bit for bit ``torch.stack(traj(t), 1)``:
    ``(S, 3, n)``, C-contiguous, for the paper's trajectory and one of five terms per joint."""
    g = torch.Generator().manual_seed(7)
    five = SinusoidTrajectory(torch.rand(3, 5, generator=g, dtype=F64), torch.rand(3, 5, generator=g, dtype=F64) * 5,
                              phase=torch.rand(3, 5, generator=g, dtype=F64), offset=[0.1, -0.2, 0.3], dtype=dtype)
    for traj in (PaperTrajectory(dtype=dtype), five):
        for t in (torch.linspace(0.0, 40.0, 16385, dtype=dtype), torch.tensor([2.5], dtype=dtype)):
            table = traj.tabulate(t)
            assert table.shape == (len(t), 3, traj.n) and table.is_contiguous()
            assert torch.equal(table, torch.stack(traj(t), 1))


def test_tabulate_refuses_a_batched_trajectory_and_a_grid_of_times():
    with pytest.raises(ShapeError, match="without batch dims"):
        trajectories()["sinusoid_batched"].tabulate(torch.zeros(4, dtype=F64))
    with pytest.raises(ShapeError, match=r"\(S,\)"):
        PaperTrajectory(dtype=F64).tabulate(torch.zeros(2, 3, dtype=F64))
