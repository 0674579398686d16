"""Inside the dead-zone the numba kernel's law step is the identity and is not applied: θ keeps
every bit, the sign of a zero included (float64; the kernel compiled once, as the other numba tests)."""
import pytest
import torch

import neurofuzzy as nf

F64 = torch.float64


def _bits(x: torch.Tensor) -> torch.Tensor:
    return x.detach().clone().view(torch.int64)


@pytest.mark.parametrize("seed", range(3))
def test_a_run_inside_the_dead_zone_leaves_theta_bitwise_as_it_was(seed):
    """With a dead-zone no error leaves, every step is inside it: the adapted parameters,
    −0.0 entries among them, keep their exact bits."""
    arm = nf.TwoLinkArm.paper_true("paper", dtype=F64).sample_uncertain(3, generator=torch.Generator().manual_seed(seed))
    c = nf.AdaptiveFuzzyController(2, batch_shape=(3,), dtype=F64, d0=1e6, validate=False)
    c.randomize_consequents_(generator=torch.Generator().manual_seed(10 + seed))
    state = [c.numba_spec().arrays[k] for k in ("theta_c", "omega")]
    with torch.no_grad():
        for x in state:
            x.view(-1)[::5] = -0.0
    before = [_bits(x) for x in state]
    q0 = torch.tensor([[-1.5, -1.2]] * 3, dtype=F64)
    res = nf.simulate(arm, c, nf.PaperTrajectory(dtype=F64), q0, torch.zeros_like(q0), t_end=0.05, engine="numba")
    assert bool(res.diagnostics["in_dead_zone"].all())
    for x, b in zip(state, before):
        assert torch.equal(_bits(x), b)
