"""Reading a model: rule text in original units, one model of a batch by index, legible many-label plots."""
import matplotlib
import pytest
import torch

matplotlib.use("Agg")

from neurofuzzy import ConfigError  # noqa: E402
from neurofuzzy.fuzzy.tsk import least_squares_, plot_memberships, plot_surface, rules_as_text, tsk_from_data  # noqa: E402
from neurofuzzy.fuzzy.tsk.model import consequents_in_original_units  # noqa: E402

D64 = torch.float64


def _data(seed, n=80, d=2):
    g = torch.Generator().manual_seed(seed)
    x = 10.0 + 10.0 * torch.rand(n, d, generator=g, dtype=D64)  # offsets and scales far from 0 and 1
    return x, torch.sin(x).sum(1) + 0.1 * x[:, 0]


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_rules_in_original_units_reproduce_the_model(seed):
    """The consequents with the standardisation folded in, weighted by the normalised firing, give the model's
    outputs to 1e-12 (float64), for a single model and a batch, first and zero order."""
    x, y = _data(seed)
    for kw in ({"num_labels": 2}, {"rules": "cluster", "num_rules": 4, "batch_shape": (2,), "seed": seed},
               {"num_labels": 3, "order": 0}):
        m = tsk_from_data(x, y, **kw)
        least_squares_(m, x, y)
        a = consequents_in_original_units(m)  # (*b, o, R, d + 1)
        with torch.no_grad():
            g = m.fire(x).g  # (N, *b, R), normalised
            xb = x.reshape(len(x), *(1,) * len(m.batch_shape), 1, 1, x.shape[1])
            rule_y = (a[..., :-1] * xb).sum(-1) + a[..., -1]  # (N, *b, o, R)
            torch.testing.assert_close((rule_y * g.unsqueeze(-2)).sum(-1), m(x), rtol=1e-12, atol=1e-12)


def test_rule_text_is_written_in_the_inputs_own_units_by_default():
    """y = 3 x + 100 on x in [10, 20]: every rule's text reads 'y = 3 x + 100' in original units (the default),
    while units='standardised' writes the same rule on z with the scaled output."""
    x = torch.linspace(10, 20, 60, dtype=D64).unsqueeze(-1)
    y = 3 * x[:, 0] + 100
    m = tsk_from_data(x, y, num_labels=2)
    least_squares_(m, x, y, ridge=0.0)
    for line in rules_as_text(m, input_names=["x"], output_names=["y"], digits=6):
        assert line.endswith("THEN y = 3 x +100"), line
    z = rules_as_text(m, digits=6, units="standardised")
    assert all(" z1 " in line and "+100" not in line for line in z)
    with pytest.raises(ConfigError, match="units"):
        rules_as_text(m, units="metric")


def test_a_batched_model_must_say_which_model_it_shows():
    """rules_as_text, plot_memberships and plot_surface of a batch of 3 refuse a missing index naming
    batch_shape=(3,), take index=(i,) (different models, different text), refuse an index out of range and an
    index for an unbatched model; plot_surface refuses an output the model lacks rather than picking a model."""
    x, y = _data(3)
    batch = tsk_from_data(x, torch.stack([y, -y], 1), rules="cluster", num_rules=3, batch_shape=(3,), seed=0)
    least_squares_(batch, x, torch.stack([y, -y], 1))
    for call in (lambda **k: rules_as_text(batch, **k), lambda **k: plot_memberships(batch, **k),
                 lambda **k: plot_surface(batch, output=1, points=5, **k)):
        with pytest.raises(ConfigError, match=r"batch_shape=\(3,\)"):
            call()
        with pytest.raises(ConfigError, match=r"batch_shape=\(3,\)"):
            call(index=(3,))
        call(index=(1,))
    assert rules_as_text(batch, index=(0,)) != rules_as_text(batch, index=2)
    single = tsk_from_data(x, y, num_labels=2)
    with pytest.raises(ConfigError, match="not batched"):
        rules_as_text(single, index=(0,))
    with pytest.raises(ConfigError, match="output"):
        plot_surface(single, output=1)


@pytest.mark.parametrize("L", [7, 20, 30])
def test_many_labels_get_distinct_colours_and_a_legend_beside_the_panels(L):
    """A grid of L labels on 2 inputs: one legend entry per label, L distinct line colours per panel, and the
    drawn legend inside the figure and clear of every panel; the same with axes the caller made."""
    import matplotlib.pyplot as plt
    x, y = _data(L, d=2)
    m = tsk_from_data(x, y, num_labels=L)
    fig = plot_memberships(m)
    _, given = plt.subplots(2, 1, figsize=(9, 4))
    for f, legend in ((fig, lambda: fig.legends[0]), (given[0].figure, lambda: given[0].get_legend())):
        if f is not fig:
            plot_memberships(m, axes=given)
        f.canvas.draw()
        leg = legend()
        assert len(leg.get_texts()) == L and [t.get_text() for t in leg.get_texts()][-1] == f"A{L}"
        colours = {tuple(line.get_color()) if not isinstance(line.get_color(), str) else line.get_color()
                   for line in f.axes[0].get_lines()}
        assert len(colours) == L
        box = leg.get_window_extent()
        assert not any(ax.get_window_extent().overlaps(box) for ax in f.axes)
        plt.close(f)


def test_membership_panels_are_drawn_in_the_inputs_own_units():
    """Each panel's axis is its input in original units (offset ± 3 scales), and a Gaussian label peaks at
    x_offset + x_scale * centre; units='standardised' draws the labels' own axis, [-3, 3]."""
    x, y = _data(4)
    m = tsk_from_data(x, y, num_labels=3)
    fig = plot_memberships(m, points=601)
    for k, ax in enumerate(fig.axes[:2]):
        line = ax.get_lines()[1]
        xs, mu = line.get_xdata(), line.get_ydata()
        off, sc = float(m.x_offset[k]), float(m.x_scale[k])
        assert xs[0] == pytest.approx(off - 3 * sc) and xs[-1] == pytest.approx(off + 3 * sc)
        centre = off + sc * float(m.antecedent.membership.centre[k, 1].detach())
        assert abs(xs[mu.argmax()] - centre) <= 6 * sc / 600
    z = plot_memberships(m, units="standardised").axes[0].get_lines()[0].get_xdata()
    assert z[0] == pytest.approx(-3.0) and z[-1] == pytest.approx(3.0)
