"""Membership families: paper labels at known points, eq. (9), batching, gradcheck."""
import math

import pytest
import torch

from neurofuzzy.errors import ConfigError, NonFiniteError, ShapeError
from neurofuzzy.fuzzy.membership import (
    MEMBERSHIPS, Gaussian, GeneralizedBell, LabelSet, PartitionBell, Sigmoid, paper_labels,
)

D64 = torch.float64


def _families(batch_shape=(), dtype=D64):
    kw = {"batch_shape": batch_shape, "dtype": dtype}
    return [
        Sigmoid(3, centres=[-1.0, 1.0], slopes=[-5.0, 5.0], **kw),
        Gaussian(3, centres=[-0.6, 0.0, 0.6], widths=0.8, **kw),
        GeneralizedBell(3, centres=[-0.5, 0.5], widths=0.7, shapes=1.5, **kw),
        PartitionBell(3, centres=[-1.0, 0.0, 1.0], widths=0.9, **kw),
        paper_labels(3, dtype=dtype, batch_shape=batch_shape),
    ]


def test_paper_labels_at_known_points():
    mu = paper_labels(1, dtype=D64)
    nb, ns, ps, pb = (lambda r, k=k: mu(torch.tensor([[r]], dtype=D64))[0, 0, k].item() for k in range(4))
    assert nb(-1.0) == pytest.approx(0.5) and pb(1.0) == pytest.approx(0.5)
    assert ps(0.6) == pytest.approx(1.0) and ns(-0.6) == pytest.approx(1.0)
    for r in (-2.3, -0.4, 0.0, 0.7, 1.9):
        assert nb(r) == pytest.approx(1 / (1 + math.exp(5 * (r + 1))))
        assert ns(r) == pytest.approx(math.exp(-(r + 0.6) ** 2))
        assert ps(r) == pytest.approx(math.exp(-(r - 0.6) ** 2))
        assert pb(r) == pytest.approx(1 / (1 + math.exp(-5 * (r - 1))))


def test_other_families_match_formulas():
    r = torch.linspace(-2, 2, 9, dtype=D64)[:, None]  # (N, 1)
    g = GeneralizedBell(1, centres=[0.3], widths=0.5, shapes=2.0, dtype=D64)(r)[:, 0, 0]
    torch.testing.assert_close(g, 1 / (1 + ((r[:, 0] - 0.3) / 0.5).abs() ** 4))
    ga = Gaussian(1, centres=[0.3], widths=0.5, dtype=D64)(r)[:, 0, 0]
    torch.testing.assert_close(ga, torch.exp(-(((r[:, 0] - 0.3) / 0.5) ** 2)))


def test_partition_bell_sums_to_one_eq9():
    f = PartitionBell(2, centres=[-1.0, -0.2, 0.5, 2.0], widths=[0.3, 1.0, 0.6, 2.0], dtype=D64)
    x = torch.randn(100, 2, dtype=D64) * 10  # far from all centres too
    torch.testing.assert_close(f(x).sum(-1), torch.ones(100, 2, dtype=D64))


def test_label_set_order_and_shape():
    sig = Sigmoid(2, centres=[-1.0, 1.0], slopes=[-5.0, 5.0], dtype=D64)
    gau = Gaussian(2, centres=[-0.6, 0.6], dtype=D64)
    ls = LabelSet([sig, gau], order=[0, 2, 3, 1])
    x = torch.randn(5, 2, dtype=D64)
    mu = ls(x)
    assert mu.shape == (5, 2, 4)
    torch.testing.assert_close(mu[..., 0], sig(x)[..., 0])
    torch.testing.assert_close(mu[..., 3], sig(x)[..., 1])
    torch.testing.assert_close(mu[..., 1:3], gau(x))
    with pytest.raises(ConfigError):
        LabelSet([sig, gau], order=[0, 0, 1, 2])


def test_registry():
    assert set(MEMBERSHIPS) == {"sigmoid", "gaussian", "generalized_bell", "partition_bell", "triangular",
                                "trapezoidal", "pi", "s", "z"}
    assert MEMBERSHIPS["partition_bell"] is PartitionBell


@pytest.mark.parametrize("name", ["sigmoid", "gaussian", "generalized_bell", "partition_bell", "triangular",
                                  "trapezoidal", "pi", "s", "z"])
def test_every_family_log_forward_is_log_of_forward_and_batches(name):
    from neurofuzzy.fuzzy.tsk.init import make_family
    g = torch.Generator().manual_seed(3)
    x = torch.randn(7, 3, 2, generator=g, dtype=torch.float64)  # (N, B, d): B = 3 models
    c = torch.randn(3, 2, 4, generator=g, dtype=torch.float64)  # per-model centres (B, d, L)
    s = torch.rand(3, 2, 4, generator=g, dtype=torch.float64) + 0.3

    def build(cc, ss, batch):
        if name == "sigmoid":
            return MEMBERSHIPS[name](2, cc, 4.0 * ss, batch_shape=batch, dtype=torch.float64)
        return make_family(name, 2, cc, ss, batch_shape=batch, dtype=torch.float64)

    fam = build(c, s, (3,))
    mu, lmu = fam(x), fam.log_forward(x)  # (N, B, d, L)
    assert mu.shape == (7, 3, 2, 4)
    pos = mu > 0
    torch.testing.assert_close(lmu[pos], mu[pos].log())
    assert bool((lmu[~pos] == float("-inf")).all()) and bool(((mu >= 0) & (mu <= 1)).all())
    for b in range(3):  # batch element b is the model built from element b's labels
        torch.testing.assert_close(build(c[b], s[b], ())(x[:, b]), mu[:, b])


@pytest.mark.parametrize("k", range(5))
def test_gradcheck(k):
    f = _families()[k]
    x = torch.randn(4, 3, dtype=D64, requires_grad=True)
    names = [n for n, _ in f.named_parameters()]
    params = [p.detach().clone().requires_grad_() for p in f.parameters()]
    torch.autograd.gradcheck(
        lambda x, *ps: torch.func.functional_call(f, dict(zip(names, ps)), (x,)), (x, *params))


@pytest.mark.parametrize("B", [1, 3, 4])  # 1, d (= 3), L-ish sizes colliding with other dims
def test_batched_equals_stack_of_single(B):
    for fam_b, fam_1 in zip(_families((B,)), _families(())):
        with torch.no_grad():
            for p in fam_b.parameters():
                p.add_(torch.randn_like(p) * 0.1)
        x = torch.randn(B, 3, dtype=D64)
        out = fam_b(x)
        singles = []
        for b in range(B):
            sd = {k: v[b] if v.dim() > 2 else v for k, v in fam_b.state_dict().items()}  # (d, L)
            fam_1.load_state_dict({**fam_1.state_dict(), **sd})
            singles.append(fam_1(x[b]))
        torch.testing.assert_close(out, torch.stack(singles))


def test_positivity_by_transform_and_reset():
    g = Gaussian(2, centres=[0.0, 1.0], widths=[0.5, 2.0])
    with torch.no_grad():
        g.raw_width.fill_(-30.0)
    assert bool((g.width > 0).all())
    g.reset_parameters()
    torch.testing.assert_close(g.width, torch.tensor([[0.5, 2.0], [0.5, 2.0]]))
    s = Sigmoid(1, centres=[0.0, 0.0], slopes=[-3.0, 3.0])
    torch.testing.assert_close(s.slope, torch.tensor([[-3.0, 3.0]]))


def test_state_dict_round_trip_and_dtype():
    a, b = paper_labels(2), paper_labels(2)
    with torch.no_grad():
        for p in a.parameters():
            p.add_(0.1)
    b.load_state_dict(a.state_dict())
    x = torch.randn(3, 2)
    torch.testing.assert_close(a(x), b(x))
    a64 = a.to(torch.float64)
    assert a64(x.double()).dtype == torch.float64
    assert a64.to(torch.float32)(x).dtype == torch.float32


def test_bad_input():
    f = paper_labels(2)
    with pytest.raises(ShapeError, match=r"\(\*, d\)"):
        f(torch.zeros(3, 3))
    with pytest.raises(ValueError):
        f(torch.zeros(3, 2, dtype=torch.long))
    with pytest.raises(NonFiniteError):
        f(torch.tensor([[0.0, float("nan")]]))
    paper_labels(2, validate=False)(torch.tensor([[0.0, float("nan")]]))  # checks off
    with pytest.raises(ConfigError):
        Sigmoid(1, centres=[0.0], slopes=[0.0])
