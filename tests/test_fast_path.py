"""The fast path's declared interface (``numba_spec()``, :class:`~neurofuzzy.fuzzy.fast_path.FastPathSpec`).

A controller or a membership family reaches the numba engine by what it declares, not by its
class: a new class declaring an existing kind runs there and equals the eager engine; a class
declaring nothing is refused with its name; every family of ``MEMBERSHIPS`` either runs there,
equal to the eager engine, or is refused with its name.
"""
import copy

import pytest
import torch
from torch import nn

from neurofuzzy import AdaptiveFuzzyController, PaperTrajectory, TwoLinkArm, simulate
from neurofuzzy.errors import ConfigError
from neurofuzzy.fuzzy.fast_path import FastPathSpec
from neurofuzzy.fuzzy.membership import MEMBERSHIPS, Gaussian, LabelSet, Sigmoid
from neurofuzzy.sim.engines import numba_engine
from tests.test_engines import initial_state

F64 = torch.float64


class ToyPD(nn.Module):
    """A PD controller written outside the package: it declares kind ``"pid"`` with its gains."""

    def __init__(self, kp, kv):
        super().__init__()
        self.register_buffer("kp", torch.tensor(kp, dtype=F64))
        self.register_buffer("kv", torch.tensor(kv, dtype=F64))

    def forward(self, t, q, qd, ref):
        return -self.kp * (q - ref.q) - self.kv * (qd - ref.qd)

    def numba_spec(self):
        return FastPathSpec("pid", arrays={"kp": self.kp, "kv": self.kv})


class Undeclared(ToyPD):
    numba_spec = None  # the same controller, declaring nothing


def _run(engine, c, B=2, t_end=0.1):
    c = copy.deepcopy(c)
    q0, qd0 = initial_state(B, spread=0.01)
    res = simulate(TwoLinkArm.paper_true("paper", dtype=F64), c, PaperTrajectory(dtype=F64), q0, qd0, t_end=t_end,
                   engine=engine)
    return res, c


def _assert_close(a, b, tol=1e-12):
    for f in ("q", "qd", "u", "q_final", "qd_final"):
        x, y = getattr(a, f), getattr(b, f)
        assert torch.allclose(x, y, rtol=tol, atol=tol), (f, (x - y).abs().max())


def test_a_new_controller_class_declaring_an_existing_kind_runs_on_numba_as_eager():
    c = ToyPD([900.0, 400.0], [120.0, 60.0])
    (a, _), (b, _) = _run("eager", c), _run("numba", c)
    _assert_close(a, b)
    assert numba_engine.controller_unsupported_reason(c, 2, True, 2, F64) is None


def test_a_controller_class_without_the_declaration_is_refused_by_name():
    c = Undeclared([900.0, 400.0], [120.0, 60.0])
    why = numba_engine.controller_unsupported_reason(c, 2, True, 2, F64)
    assert why is not None and "Undeclared" in why and "numba_spec" in why
    with pytest.raises(ConfigError, match="Undeclared"):
        _run("numba", c)


def test_a_declared_kind_the_kernels_do_not_know_is_refused_by_name():
    class Odd(ToyPD):
        def numba_spec(self):
            return FastPathSpec("lqr", arrays={"kp": self.kp})

    why = numba_engine.controller_unsupported_reason(Odd([1.0, 1.0], [1.0, 1.0]), 2, True, 2, F64)
    assert "Odd" in why and "'lqr'" in why


def _family(name, d):
    """A family of ``MEMBERSHIPS`` with four labels on each of ``d`` inputs, spread over [-1, 1]."""
    cls = MEMBERSHIPS[name]
    c = [-1.0, -0.35, 0.35, 1.0]
    if cls is Sigmoid:
        return cls(d, centres=c, slopes=[-5.0, -3.0, 3.0, 5.0], validate=False, dtype=F64)
    return cls(d, centres=c, validate=False, dtype=F64)


@pytest.mark.parametrize("name", sorted(MEMBERSHIPS))
def test_every_membership_family_runs_on_numba_as_eager_or_is_refused_by_name(name):
    fam = _family(name, 4)
    why = numba_engine.label_arrays(fam)
    mixed = LabelSet([fam, Gaussian(4, centres=[0.0], widths=0.7, validate=False, dtype=F64)])
    assert isinstance(numba_engine.label_arrays(mixed), str) == isinstance(why, str)  # a set is refused by its family
    c = AdaptiveFuzzyController(2, batch_shape=(2,), membership=fam, dtype=F64, validate=False, d0=1e-4)
    c.randomize_consequents_(generator=torch.Generator().manual_seed(1))
    reason = numba_engine.controller_unsupported_reason(c, 2, True, 2, F64)
    if isinstance(why, str):
        assert type(fam).__name__ in why and reason == why
        assert type(fam).__name__ in numba_engine.label_arrays(mixed)
        with pytest.raises(ConfigError, match=type(fam).__name__):
            _run("numba", c, t_end=0.02)
        return
    assert reason is None
    (a, ca), (b, cb) = _run("eager", c, t_end=0.05), _run("numba", c, t_end=0.05)
    _assert_close(a, b)
    assert torch.allclose(ca.theta, cb.theta, rtol=1e-12, atol=1e-12)


def test_a_family_without_the_declaration_is_refused_by_name():
    class Bare(nn.Module):
        d, num_labels, batch_shape = 4, 1, torch.Size()

        def forward(self, x):
            return torch.exp(-x[..., None] ** 2)

    why = numba_engine.label_arrays(Bare())
    assert "Bare" in why and "numba_spec" in why
