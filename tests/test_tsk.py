"""The TSK / ANFIS toolkit: exact least squares, log-domain firing, guards, batching, save/load."""
import pytest
import torch
from torch.autograd import gradcheck

from neurofuzzy.errors import ConfigError
from neurofuzzy.fuzzy import functional as Fn
from neurofuzzy.fuzzy.membership import Gaussian, GeneralizedBell, Triangular
from neurofuzzy.fuzzy.tsk import (Antecedent, ClusterRules, Consequent, GridRules, RuleBaseTooLargeError, RuleList,
                            ZeroFiringWarning, build_tsk, controller_rules_as_text, fit_adam, fit_hybrid, fuzzy_cmeans,
                            jang_step_factor, kmeans, least_squares_, load_model, rmse, rules_as_text, save_model,
                            tsk_from_data)
from neurofuzzy.fuzzy.tsk.guards import check_rule_memory

D64 = torch.float64


def _data(N=300, d=3, seed=0):
    g = torch.Generator().manual_seed(seed)
    x = torch.rand(N, d, generator=g, dtype=D64) * 4 - 2
    return x, g


def test_first_order_least_squares_recovers_tsk_target_to_rounding():
    x, g = _data()
    teacher = tsk_from_data(x, x[:, 0], rules="grid", num_labels=2, membership="gaussian", firing="linear")
    with torch.no_grad():
        teacher.consequent.theta.normal_(generator=g)
        y = teacher(x)  # a TSK-generated target with the same premises
    student = tsk_from_data(x, y, rules="grid", num_labels=2, membership="gaussian", firing="linear")
    student.load_state_dict({k: v for k, v in teacher.state_dict().items() if "consequent" not in k}, strict=False)
    student.y_offset.copy_(teacher.y_offset), student.y_scale.copy_(teacher.y_scale)
    least_squares_(student, x, y, ridge=0.0)
    assert float(rmse(student, x, y)) < 1e-12
    torch.testing.assert_close(student.consequent.theta, teacher.consequent.theta, rtol=1e-9, atol=1e-9)


def test_regressor_form_equals_model_output():
    x, g = _data(50, 2)
    for order, spread in [(0, False), (1, False), (1, True), (0, True)]:
        cons = Consequent(2, 3, 5, order=order, spread=spread, dtype=D64)
        with torch.no_grad():
            for p in cons.parameters():
                p.normal_(generator=g)
        gg = torch.softmax(torch.randn(50, 5, generator=g, dtype=D64), -1)
        phi = cons.regressor(gg, x)  # (N, P)
        coef = torch.cat([cons.theta.reshape(3, -1)] + ([cons.alpha] if spread else []), -1)  # (o, P)
        torch.testing.assert_close(phi @ coef.T, cons(gg, x))


@pytest.mark.parametrize("tnorm", ["product", "min", "geometric"])
def test_log_and_product_firing_agree_where_finite(tnorm):
    x, _ = _data(64, 3)
    for mem in (Gaussian(3, [-1.0, 0.0, 1.0], 0.8, dtype=D64), GeneralizedBell(3, [-1.0, 1.0], 1.0, 2.0, dtype=D64),
                Triangular(3, [-1.0, 0.0, 1.0], 1.5, dtype=D64)):
        for rules in (GridRules(), RuleList([[0, 1, -1], [1, 0, 1], [0, 0, 0]])):
            lin = Antecedent(mem, rules, tnorm=tnorm, firing="linear")
            log = Antecedent(mem, rules, tnorm=tnorm, firing="log")
            torch.testing.assert_close(log(x), lin(x), rtol=1e-12, atol=1e-14)
            raw = lin.raw_firing(x)
            fin = raw > 0
            torch.testing.assert_close(log.log_firing(x)[fin], raw[fin].log(), rtol=1e-12, atol=1e-12)


def test_log_firing_survives_where_product_underflows():
    d = 40
    mem = Gaussian(d, [-1.0, 1.0], 0.3, dtype=torch.float32)
    rules = ClusterRules()
    x = torch.full((5, d), 4.0)
    lin = Antecedent(mem, rules, firing="linear").fire(x)
    assert bool(lin.no_rule.all()) and bool((lin.g == 0).all())
    auto = Antecedent(mem, rules, firing="auto").fire(x)
    torch.testing.assert_close(auto.g.sum(-1), torch.ones(5))
    assert bool(auto.underflow.all()) and not bool(auto.no_rule.any())
    # the far label (centre -1) has relative weight exp(-40 (5² - 3²)/0.09) = 0 and the near one takes it all
    assert bool((auto.g[:, 1] == 1).all())


@pytest.mark.parametrize("tnorm", ["product", "geometric"])
def test_gaussian_cluster_firing_by_matrix_products_equals_the_degrees(tnorm):
    x, g = _data(50, 4)
    fam = Gaussian(4, torch.randn(3, 4, 5, generator=g, dtype=D64), torch.rand(3, 4, 5, generator=g, dtype=D64) + 0.3,
                   batch_shape=(3,), dtype=D64)
    a = Antecedent(fam, ClusterRules(), tnorm=tnorm, firing="log")
    z = x.unsqueeze(1)  # (N, 1, d): shared inputs, 3 models
    by_degrees = a.rules.log_fire(fam.log_forward(z), tnorm)  # the (N, 3, d, R) degrees
    torch.testing.assert_close(a.log_firing(z), by_degrees, rtol=1e-12, atol=1e-12)
    torch.testing.assert_close(a.raw_firing(z), by_degrees.exp(), rtol=1e-12, atol=1e-300)
    xs, c, w = (t[:6].clone().requires_grad_() for t in (x, fam.centre.detach()[0], fam.width.detach()[0]))
    assert gradcheck(lambda xs, c, w: Fn.gaussian_cluster_log_firing(xs, c, w, tnorm), (xs, c, w))


def test_zero_firing_is_counted_and_warned():
    mem = Triangular(1, [0.0, 1.0], 0.5, dtype=D64)
    ante = Antecedent(mem, GridRules(), firing="log")
    x = torch.tensor([[0.2], [5.0], [-3.0]], dtype=D64)
    f = ante.fire(x)
    assert f.no_rule.tolist() == [False, True, True]
    assert bool((f.g[1:] == 0).all()) and torch.allclose(f.g[0].sum(), torch.tensor(1.0, dtype=D64))
    model = build_tsk(tsk_from_data(x, x[:, 0], membership="triangular").config)
    with pytest.warns(ZeroFiringWarning, match="samples fire no rule"):
        fit_hybrid(model, torch.tensor([[0.0], [50.0]], dtype=D64), torch.zeros(2, dtype=D64), epochs=1)


def test_normalize_log_firing_zero_gradient_where_nothing_fires():
    lg = torch.tensor([[float("-inf")] * 3, [0.0, -1.0, float("-inf")]], dtype=D64, requires_grad=True)
    out = Fn.normalize_log_firing(lg)
    (out * torch.arange(3.0, dtype=D64)).sum().backward()
    assert out[0].tolist() == [0.0, 0.0, 0.0] and bool(torch.isfinite(lg.grad).all())


def test_gradcheck_new_ops():
    g = torch.Generator().manual_seed(1)
    x = (torch.rand(6, 2, generator=g, dtype=D64) * 3 - 1.5).requires_grad_()
    c = torch.randn(2, 3, generator=g, dtype=D64).requires_grad_()

    def pos(*s):
        return (torch.rand(*s, generator=g, dtype=D64) + 0.5).requires_grad_()

    h, sl, sr, w = pos(2, 3), pos(2, 3), pos(2, 3), pos(2, 3)
    assert gradcheck(Fn.trapezoidal_membership, (x, c, h, sl, sr))
    assert gradcheck(Fn.triangular_membership, (x, c, sl, sr))
    assert gradcheck(Fn.pi_membership, (x, c, h, sl, sr))
    assert gradcheck(Fn.s_membership, (x, c, w))
    assert gradcheck(Fn.z_membership, (x, c, w))
    assert gradcheck(Fn.log_gaussian_membership, (x, c, w))
    assert gradcheck(Fn.log_generalized_bell_membership, (x, c, w, pos(2, 3)))
    assert gradcheck(Fn.log_sigmoid_membership, (x, c, w))
    lmu = torch.randn(4, 2, 3, generator=g, dtype=D64).requires_grad_()
    for t in ("product", "geometric"):
        assert gradcheck(lambda m: Fn.normalize_log_firing(Fn.log_rule_firing(m, t)), (lmu,))
        assert gradcheck(lambda m: Fn.reduce_tnorm(m.sigmoid(), t), (lmu,))
    th = torch.randn(2, 3, 2 + 1, generator=g, dtype=D64).requires_grad_()
    gg = torch.rand(6, 3, generator=g, dtype=D64).requires_grad_()
    assert gradcheck(lambda a, b, z: Fn.consequent_sum(Fn.linear_consequents(a, z), None, b), (th, gg, x))


def test_membership_shapes_and_values():
    from neurofuzzy.fuzzy.membership import PiShaped, SShaped, Trapezoidal, ZShaped
    r = torch.tensor([[-2.0], [-1.0], [-0.5], [0.0], [0.5], [1.0], [2.0]], dtype=D64)
    tri = Triangular(1, [0.0], 1.0, dtype=D64)(r)[..., 0, 0]
    assert tri.tolist() == [0.0, 0.0, 0.5, 1.0, 0.5, 0.0, 0.0]
    trap = Trapezoidal(1, [0.0], core=0.5, left=0.5, dtype=D64)(r)[..., 0, 0]
    assert trap.tolist() == [0.0, 0.0, 1.0, 1.0, 1.0, 0.0, 0.0]
    s = SShaped(1, [0.0], 1.0, dtype=D64)(r)[..., 0, 0]
    z = ZShaped(1, [0.0], 1.0, dtype=D64)(r)[..., 0, 0]
    assert s.tolist() == [0.0, 0.0, 0.125, 0.5, 0.875, 1.0, 1.0]
    torch.testing.assert_close(s + z, torch.ones_like(s))
    pi = PiShaped(1, [0.0], core=0.5, left=1.0, dtype=D64)(r)[..., 0, 0]
    assert pi.tolist() == [0.0, 0.5, 1.0, 1.0, 1.0, 0.5, 0.0]
    with pytest.raises(ValueError, match="must be > 0"):
        Triangular(1, [0.0], -1.0)


@pytest.mark.parametrize("algo", [kmeans, fuzzy_cmeans])
def test_cluster_init_reproducible_with_seed(algo):
    x, _ = _data(60, 4)  # unclustered data: fuzzy c-means runs all its iterations, each O(N)
    a, b = algo(x, 6, batch_shape=(3,), seed=7), algo(x, 6, batch_shape=(3,), seed=7)
    assert torch.equal(a.centres, b.centres) and torch.equal(a.spreads, b.spreads)
    c = algo(x, 6, batch_shape=(3,), seed=8)
    assert not torch.equal(a.centres, c.centres)
    assert a.centres.shape == (3, 6, 4) and bool((a.spreads > 0).all())
    m1 = tsk_from_data(x, x[:, 0], rules="cluster", num_rules=6, seed=3, cluster="kmeans")
    m2 = tsk_from_data(x, x[:, 0], rules="cluster", num_rules=6, seed=3, cluster="kmeans")
    assert all(torch.equal(p, q) for p, q in zip(m1.state_dict().values(), m2.state_dict().values()))


def test_kmeans_finds_separated_clusters():
    g = torch.Generator().manual_seed(0)
    centres = torch.tensor([[-5.0, 0.0], [5.0, 0.0], [0.0, 5.0]], dtype=D64)
    x = (centres.repeat_interleave(50, 0) + 0.1 * torch.randn(150, 2, generator=g, dtype=D64))
    got = kmeans(x, 3, seed=0).centres
    dist = torch.cdist(got, centres).amin(0)
    assert float(dist.max()) < 0.1


def test_memory_guard_fires_before_allocation(monkeypatch):
    calls = []
    real = torch.empty
    monkeypatch.setattr(torch, "empty", lambda *a, **k: calls.append(a) or real(*a, **k))
    with pytest.raises(RuleBaseTooLargeError, match=r"3486784401 rules need .* cluster"):
        Consequent(20, 1, 3 ** 20, order=1)
    assert calls == []
    from neurofuzzy.fuzzy.layers import ImplicationLayer
    with pytest.raises(RuleBaseTooLargeError, match="ImplicationLayer"):
        ImplicationLayer(10, 3 ** 20)
    assert calls == []
    with pytest.raises(RuleBaseTooLargeError):
        Antecedent(Gaussian(20, [-1.0, 0.0, 1.0]), GridRules(), max_bytes=2 ** 20)
    assert check_rule_memory(10, 4, (2,), D64) == 10 * 4 * 2 * 8


def test_batched_models_equal_separate_models():
    x, _ = _data(120, 2)
    y = torch.sin(x[:, 0]) * x[:, 1]
    B = 3
    batched = tsk_from_data(x, y, rules="cluster", num_rules=4, batch_shape=(B,), seed=5)
    singles = []
    for b in range(B):
        m = tsk_from_data(x, y, rules="cluster", num_rules=4, seed=5)
        sd = {k: (v[b] if v.dim() and k.startswith(("antecedent", "consequent")) else v)
              for k, v in batched.state_dict().items()}
        m.load_state_dict(sd)
        singles.append(m)
    hb = fit_hybrid(batched, x, y, epochs=5, lr=0.02)
    for b, m in enumerate(singles):
        h = fit_hybrid(m, x, y, epochs=5, lr=0.02)
        torch.testing.assert_close(batched(x)[:, b], m(x), rtol=1e-9, atol=1e-10)
        torch.testing.assert_close(hb.train_rmse[-1][b], h.train_rmse[-1], rtol=1e-9, atol=1e-12)
    ha = fit_adam(batched, x, y, epochs=3, lr=0.01)
    assert ha.stacked("train_rmse").shape == (3, B)


def test_jang_step_factor_grows_after_four_decreases_and_shrinks_after_alternation():
    E = torch.tensor([[5.0, 4.0, 3.0, 2.0, 1.0],  # four decreases
                      [1.0, 2.0, 1.0, 2.0, 1.0],  # up, down, up, down
                      [2.0, 1.0, 2.0, 1.0, 2.0],  # down, up, down, up
                      [5.0, 4.0, 3.0, 3.0, 1.0],  # a stall breaks the run
                      [1.0, 2.0, 3.0, 4.0, 5.0]], dtype=D64).T  # (5, 5): errors oldest first, one column a model
    torch.testing.assert_close(jang_step_factor(E), torch.tensor([1.1, 0.9, 0.9, 1.0, 1.0], dtype=D64))
    with pytest.raises(ValueError, match="last 5 errors"):
        jang_step_factor(E[:4])


def test_hybrid_with_jangs_steepest_descent_learns_and_batches():
    x, _ = _data(200, 2)
    y = torch.sin(2 * x[:, 0]) * torch.cos(x[:, 1])
    m = tsk_from_data(x, y, num_labels=3, membership="generalized_bell", batch_shape=(2,))
    least_squares_(m, x, y)
    ls_only = rmse(m, x, y)
    single = tsk_from_data(x, y, num_labels=3, membership="generalized_bell")
    single.load_state_dict({k: (v[1] if k.startswith(("antecedent", "consequent")) else v)
                            for k, v in m.state_dict().items()})
    h = fit_hybrid(m, x, y, epochs=15, lr=0.05, premise="jang")
    assert bool((h.train_rmse[-1] < 0.8 * ls_only).all())
    k = h.stacked("step_size")  # (records, 2): one step length per model, adapted by the heuristic
    assert k.shape == (16, 2) and bool((k[-1] != 0.05).all())
    hs = fit_hybrid(single, x, y, epochs=15, lr=0.05, premise="jang")
    torch.testing.assert_close(m(x)[:, 1], single(x), rtol=1e-9, atol=1e-10)
    torch.testing.assert_close(h.step_size[-1][1], hs.step_size[-1], rtol=1e-12, atol=0.0)
    with pytest.raises(ValueError, match="premise must be one of"):
        fit_hybrid(single, x, y, epochs=1, premise="sgd")


@pytest.mark.parametrize("fit", [fit_hybrid, fit_adam])
def test_training_in_groups_of_models_equals_one_group(fit):
    x, _ = _data(120, 3)
    y = torch.stack([x.sum(1), x[:, 0] * x[:, 2]], 1)
    init = tsk_from_data(x, y, rules="cluster", num_rules=4, batch_shape=(2, 3), seed=1).state_dict()
    out = {}
    for chunk in (4, None, 6):  # 4 splits the 6 models 4 + 2, None is the automatic size (here all 6)
        m = tsk_from_data(x, y, rules="cluster", num_rules=4, batch_shape=(2, 3), seed=1)
        m.load_state_dict(init)
        h = fit(m, x, y, epochs=3, models_per_chunk=chunk)
        out[chunk] = (m(x), h.stacked("train_rmse"))
        assert out[chunk][0].shape == (120, 2, 3, 2) and out[chunk][1].shape[1:] == (2, 3)
    for chunk in (4, None):
        torch.testing.assert_close(out[chunk][0], out[6][0], rtol=1e-11, atol=1e-12)
        torch.testing.assert_close(out[chunk][1], out[6][1], rtol=1e-11, atol=1e-12)
    with pytest.raises(ValueError, match="models_per_chunk must be >= 1"):
        fit(m, x, y, epochs=1, models_per_chunk=0)


def test_hybrid_beats_least_squares_only_and_adam_learns():
    x, _ = _data(300, 2)
    y = torch.sin(2 * x[:, 0]) * torch.cos(x[:, 1])
    m = tsk_from_data(x, y, num_labels=3)
    least_squares_(m, x, y)
    ls_only = float(rmse(m, x, y))
    h = fit_hybrid(m, x, y, epochs=60, lr=0.02)
    assert float(h.train_rmse[-1]) < 0.7 * ls_only
    m0 = tsk_from_data(x, y, rules="cluster", num_rules=8, order=0)
    start = float(rmse(m0, x, y))
    fit_adam(m0, x, y, epochs=100, lr=0.05)
    assert float(rmse(m0, x, y)) < 0.6 * start


def test_save_load_round_trip_exact(tmp_path):
    x, _ = _data(80, 3)
    y = torch.stack([x.sum(1), x[:, 0] * x[:, 1]], 1)
    for kw in ({"rules": "cluster", "num_rules": 5, "batch_shape": (2,), "membership": "generalized_bell"},
               {"rules": "list", "num_labels": 3, "rule_table": [[0, 1, 2], [2, -1, 0]], "spread": True,
                "tnorm": "geometric", "firing": "log"}):
        m = tsk_from_data(x, y, **kw)
        fit_hybrid(m, x, y, epochs=3)
        p = save_model(m, tmp_path / "m.pt")
        back = load_model(p)
        assert torch.equal(back(x), m(x))
        assert back.config == m.config
    (tmp_path / "bad.pt").write_bytes(b"not a model")
    with pytest.raises(ValueError, match="cannot read"):
        load_model(tmp_path / "bad.pt")


def test_rules_as_text_and_plots():
    import matplotlib
    matplotlib.use("Agg")
    from neurofuzzy.fuzzy.tsk import plot_memberships, plot_surface
    x, _ = _data(60, 2)
    m = tsk_from_data(x, x.sum(1), num_labels=2)
    least_squares_(m, x, x.sum(1))
    lines = rules_as_text(m, label_names=["LO", "HI"])
    assert len(lines) == 4 and lines[3].startswith("R4: IF x1 is HI AND x2 is HI THEN y1 = ")
    assert len(plot_memberships(m).axes) == 2
    assert plot_surface(m).axes


def test_controller_rules_as_text_lists_the_learned_rules():
    from neurofuzzy import AdaptiveFuzzyController
    ctrl = AdaptiveFuzzyController(2, dtype=D64)
    before = ctrl.implication.theta_c.detach().clone()
    with torch.no_grad():
        ctrl.implication.theta_c[:, 37] += torch.tensor([3.0, -4.0], dtype=D64)
    lines = controller_rules_as_text(ctrl, before, top=3)
    # rule 37 = (0, 2, 1, 1) in base 4, l_1 most significant
    assert len(lines) == 3 and lines[0].startswith("R38: IF q1 is NB AND q2 is PS AND qd1 is NS AND qd2 is NS")
    assert "learned |Δθ_c| = 5" in lines[0]
    assert len(controller_rules_as_text(ctrl)) == 256


def test_bad_configuration_errors():
    x, _ = _data(20, 2)
    with pytest.raises(ValueError, match="tnorm must be one of"):
        tsk_from_data(x, x[:, 0], tnorm="max")
    with pytest.raises(ValueError, match="firing must be one of"):
        tsk_from_data(x, x[:, 0], firing="exp")
    with pytest.raises(ValueError, match="number of clusters"):
        tsk_from_data(x, x[:, 0], rules="cluster", num_rules=50)
    with pytest.raises(ValueError, match="rule list"):
        RuleList([[0.5, 1.0]])
    with pytest.raises(ValueError, match="order must be"):
        Consequent(2, 1, 3, order=2)


def test_stacked_models_compute_each_model_and_unstack_to_copies_of_them():
    """stack_models puts unbatched models into one batch whose model k outputs model k's values
    exactly; unstack_model(k) gives back model k's state bitwise; mismatched structures or
    scaling are refused."""
    from neurofuzzy.fuzzy.tsk import stack_models, unstack_model

    g = torch.Generator().manual_seed(0)
    x = torch.rand(80, 3, generator=g, dtype=torch.float64)
    y = x.sum(1)
    models = [tsk_from_data(x, y, rules="cluster", num_rules=4, seed=s) for s in range(3)]
    batch = stack_models(models)
    assert batch.batch_shape == (3,) and batch.config.batch_shape == (3,)
    with torch.no_grad():
        out = batch(x)
        for k, m in enumerate(models):
            assert torch.equal(out[:, k], m(x))
    for k, m in enumerate(models):
        one = unstack_model(batch, k)
        assert one.batch_shape == () and all(torch.equal(a, b) for a, b in
                                             zip(one.state_dict().values(), m.state_dict().values()))
    with pytest.raises(ConfigError, match="structure differs"):
        stack_models([models[0], tsk_from_data(x, y, rules="cluster", num_rules=5)])
    with pytest.raises(ConfigError, match="cannot be shared"):
        stack_models([models[0], tsk_from_data(x[:40], y[:40], rules="cluster", num_rules=4)])
    with pytest.raises(ConfigError, match="range"):
        unstack_model(batch, 3)
