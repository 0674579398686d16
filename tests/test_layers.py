"""The four layers of Fig. 3: wiring, batch semantics, gradcheck, state, errors."""
import pytest
import torch
from torch.autograd import gradcheck

from neurofuzzy.fuzzy import functional as Fn
from neurofuzzy.errors import NonFiniteError, ShapeError, SingularGainError
from neurofuzzy.fuzzy.layers import DefuzzificationLayer, ImplicationLayer, InputLayer, RuleMatchingLayer
from neurofuzzy.fuzzy.membership import PartitionBell, paper_labels

D64 = torch.float64


def _inputs(*lead, n=2, dtype=D64):
    return [torch.randn(*lead, n, dtype=dtype) for _ in range(5)]


def test_input_layer():
    q, qd, qr, qdr, qddr = _inputs(3)
    out = InputLayer(2, x_scale=[1.0, 2.0, 3.0, 4.0], dtype=D64)(q, qd, qr, qdr, qddr)
    torch.testing.assert_close(out.x, torch.cat([q, qd], -1) * torch.tensor([1.0, 2, 3, 4], dtype=D64))
    torch.testing.assert_close(out.e, torch.stack([q - qr, qd - qdr], -1))
    assert out.qdd_ref is qddr
    with pytest.raises(ShapeError, match=r"\(\*, n\)"):
        InputLayer(2)(torch.zeros(3), *_inputs(dtype=torch.float32)[1:])
    bad = torch.tensor([float("inf"), 0.0])
    with pytest.raises(NonFiniteError):
        InputLayer(2)(bad, *_inputs(dtype=torch.float32)[1:])


def test_rule_matching_normalised_and_raw():
    rm = RuleMatchingLayer(paper_labels(4, dtype=D64))
    assert rm.num_rules == 256
    x = torch.randn(7, 4, dtype=D64)
    g = rm(x)
    torch.testing.assert_close(g.sum(-1), torch.ones(7, dtype=D64))
    raw = rm.raw_firing(x)
    mu = rm.membership(x)
    torch.testing.assert_close(raw[:, 0b01_10_11_00], mu[:, 0, 1] * mu[:, 1, 2] * mu[:, 2, 3] * mu[:, 3, 0])
    torch.testing.assert_close(RuleMatchingLayer(rm.membership, normalize=False)(x), raw)
    with pytest.raises(ShapeError):
        rm(torch.zeros(7, 3, dtype=D64))
    with pytest.raises(NonFiniteError):
        rm(torch.full((1, 4), float("nan"), dtype=D64))


def test_implication_reduces_to_computed_torque_h():
    n, m = 2, 16
    imp = ImplicationLayer(n, m, num_error_rules=3, dtype=D64)
    g = torch.softmax(torch.randn(5, m, dtype=D64), -1)
    e, qdd = torch.randn(5, n, 2, dtype=D64), torch.randn(5, n, dtype=D64)
    g_e = PartitionBell(n, centres=[-1.0, 0.0, 1.0], dtype=D64)(e[..., 0])  # (5, n, 3), eq. (9)
    out = imp(g, e, qdd, g_e)
    torch.testing.assert_close(out.h, qdd - 100 * e[..., 0] - 65 * e[..., 1])
    torch.testing.assert_close(out.F, torch.zeros(5, n, dtype=D64))  # θ_c = α = 0 at reset
    single = ImplicationLayer(n, m, dtype=D64)(g, e, qdd)
    torch.testing.assert_close(single.h, out.h)
    with pytest.raises(ShapeError, match=r"\(\*, n, 2\)"):
        imp(g, e[..., :1], qdd, g_e)


def test_defuzzification_solves_eq12():
    n, m = 2, 16
    de = DefuzzificationLayer(n, m, dtype=D64)
    with torch.no_grad():
        de.omega.normal_()
    g = torch.softmax(torch.randn(4, m, dtype=D64), -1)
    F, h = torch.randn(4, n, dtype=D64), torch.randn(4, n, dtype=D64)
    u = de(g, F, h)
    torch.testing.assert_close(de.gain_matrix(g) @ u.unsqueeze(-1), (F + h).unsqueeze(-1))
    torch.testing.assert_close(de.bias, torch.ones(n, n, dtype=D64))


def test_defuzzification_singular_raise_and_nan_isolates_element():
    n, m, B = 2, 4, 3
    g = torch.softmax(torch.randn(B, m, dtype=D64), -1)
    F, h = torch.randn(B, n, dtype=D64), torch.randn(B, n, dtype=D64)
    for mode in ("raise", "nan"):
        de = DefuzzificationLayer(n, m, batch_shape=(B,), dtype=D64, on_singular=mode)
        with torch.no_grad():
            de.omega[1].zero_()  # controller 1: D = C = ones, singular
        if mode == "raise":
            with pytest.raises(SingularGainError, match=r"\(1,\)"):
                de(g, F, h)
        else:
            u = de(g, F, h)
            assert bool(u[1].isnan().all()) and bool(torch.isfinite(u[[0, 2]]).all())


def _random_batched(B, n, m):
    """Batched implication and defuzzification layers with random parameters."""
    imp_b = ImplicationLayer(n, m, batch_shape=(B,), num_error_rules=2, dtype=D64)
    de_b = DefuzzificationLayer(n, m, batch_shape=(B,), bias=3 * torch.eye(n), dtype=D64)
    with torch.no_grad():
        for p in [*imp_b.parameters(), *de_b.parameters()]:
            p.add_(torch.randn_like(p))
    return imp_b, de_b


@pytest.mark.parametrize("B", [1, 2, 16])  # 1, n and m: sizes that collide with other dims
def test_batched_equals_stack_of_single(B):
    n, m = 2, 16
    imp_b, de_b = _random_batched(B, n, m)
    g = torch.softmax(torch.randn(B, m, dtype=D64), -1)
    e, qdd = torch.randn(B, n, 2, dtype=D64), torch.randn(B, n, dtype=D64)
    g_e = torch.softmax(torch.randn(B, n, 2, dtype=D64), -1)
    out = imp_b(g, e, qdd, g_e)
    u = de_b(g, out.F, out.h)
    imp_1 = ImplicationLayer(n, m, num_error_rules=2, dtype=D64)
    de_1 = DefuzzificationLayer(n, m, dtype=D64)
    us = []
    for b in range(B):
        imp_1.load_state_dict({k: v[b] for k, v in imp_b.state_dict().items()})
        de_1.load_state_dict({k: v[b] for k, v in de_b.state_dict().items()})
        o1 = imp_1(g[b], e[b], qdd[b], g_e[b])
        us.append(de_1(g[b], o1.F, o1.h))
    torch.testing.assert_close(u, torch.stack(us))
    # shared parameters (batch_shape=()) broadcast over arbitrary leading dims
    imp_1.load_state_dict({k: v[0] for k, v in imp_b.state_dict().items()})
    o = imp_1(g[None].expand(3, B, m), e[None].expand(3, B, n, 2), qdd, g_e)
    assert o.F.shape == (3, B, n)


def test_layers_gradcheck():
    n, m = 2, 16
    rm = RuleMatchingLayer(paper_labels(2, dtype=D64))  # d = 2, L = 4 -> m = 16
    imp = ImplicationLayer(n, m, num_error_rules=2, dtype=D64)
    de = DefuzzificationLayer(n, m, bias=2 * torch.eye(n), dtype=D64)
    with torch.no_grad():
        imp.alpha.normal_()
        imp.theta_c.normal_()
    mods = {"rm": rm, "imp": imp, "de": de}
    names = [(k, nm) for k, mod in mods.items() for nm, _ in mod.named_parameters()]
    params = [p.detach().clone().requires_grad_() for mod in mods.values() for p in mod.parameters()]
    x = torch.randn(3, 2, dtype=D64, requires_grad=True)
    e = torch.randn(3, n, 2, dtype=D64, requires_grad=True)
    qdd = torch.randn(3, n, dtype=D64, requires_grad=True)
    g_e = torch.softmax(torch.randn(3, n, 2, dtype=D64), -1).requires_grad_()

    def net(x, e, qdd, g_e, *ps):
        pd = {k: {} for k in mods}
        for (k, nm), p in zip(names, ps):
            pd[k][nm] = p
        call = torch.func.functional_call
        g = call(rm, pd["rm"], (x,))
        out = call(imp, pd["imp"], (g, e, qdd, g_e))
        return call(de, pd["de"], (g, out.F, out.h))

    assert gradcheck(net, (x, e, qdd, g_e, *params))


def test_state_dict_round_trip_and_to():
    imp, de = _random_batched(3, 2, 16)
    imp2 = ImplicationLayer(2, 16, batch_shape=(3,), num_error_rules=2, dtype=D64)
    de2 = DefuzzificationLayer(2, 16, batch_shape=(3,), dtype=D64)
    imp2.load_state_dict(imp.state_dict())
    de2.load_state_dict(de.state_dict())
    g = torch.softmax(torch.randn(3, 16, dtype=D64), -1)
    F, h = torch.randn(3, 2, dtype=D64), torch.randn(3, 2, dtype=D64)
    torch.testing.assert_close(de2(g, F, h), de(g, F, h))
    torch.testing.assert_close(imp2.consequent_sum(g), imp.consequent_sum(g))
    de32 = de.to(torch.float32)
    assert de32.bias.dtype == torch.float32
    assert de32(g.float(), F.float(), h.float()).dtype == torch.float32
    assert de32.to(torch.float64)(g, F, h).dtype == torch.float64
    il = InputLayer(2, x_scale=2.0).to(torch.float64)
    assert il(*_inputs(4)).x.dtype == torch.float64


def test_float32_pipeline():
    il, rm = InputLayer(2), RuleMatchingLayer(paper_labels(4))
    imp, de = ImplicationLayer(2, 256), DefuzzificationLayer(2, 256)
    li = il(*_inputs(5, dtype=torch.float32))
    g = rm(li.x)
    out = imp(g, li.e, li.qdd_ref)
    assert de(g, out.F, out.h).dtype == torch.float32
    assert Fn.normalize_firing(g).dtype == torch.float32
