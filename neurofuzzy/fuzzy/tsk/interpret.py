"""Interpretability: rules as text, membership plots, control surfaces.

Works for any :class:`~neurofuzzy.fuzzy.tsk.TSK` model and for the paper's
controller (its rule-matching layer and learned consequents): for the latter
:func:`controller_rules_as_text` lists the 256 (or ``L**d``) rules with their
learned ``θ_c`` and, given the parameters before learning, sorts them by how
much each rule learned.

Shape symbols: ``d`` inputs, ``L`` labels, ``R`` rules, ``o`` outputs.
"""
from __future__ import annotations

import math
from typing import Optional, Sequence

import torch

from ...errors import ConfigError
from ..membership import PAPER_LABEL_NAMES
from .model import TSK, consequents_in_original_units

__all__ = ["rules_as_text", "controller_rules_as_text", "plot_memberships", "plot_surface", "pick_index"]


def _names(given, n, stem):
    if given is None:
        return [f"{stem}{i + 1}" for i in range(n)]
    if len(given) != n:
        raise ConfigError(f"expected {n} {stem} names, got {len(given)}")
    return list(given)


def _antecedent_text(table_row, inputs, labels) -> str:
    parts = [f"{inputs[k]} is {labels[k][int(l)]}" for k, l in enumerate(table_row) if int(l) >= 0]
    return " AND ".join(parts)


def _label_names(antecedent, label_names, d):
    L = antecedent.membership.num_labels
    if label_names is None:
        if antecedent.rules.kind == "cluster":
            return [[f"C{j + 1}" for j in range(L)] for _ in range(d)]
        return [[f"A{l + 1}" for l in range(L)] for _ in range(d)]
    if len(label_names) != L:
        raise ConfigError(f"expected {L} label names, got {len(label_names)}")
    return [list(label_names)] * d


UNITS = ("original", "standardised")


def pick_index(batch_shape, index, what: str) -> tuple:
    """``index`` as the tuple that picks one model of a batch of ``batch_shape``.

    A batched model must be given one entry per batch dimension (an int for one
    dimension), an unbatched one none; anything else is a :class:`ConfigError`
    naming the batch shape.
    """
    bs = tuple(int(b) for b in batch_shape)
    idx = (index,) if isinstance(index, int) else tuple(index)
    if not bs and idx:
        raise ConfigError(f"{what}: the model is not batched (batch_shape=()), so index must be (), got {index!r}")
    if len(idx) != len(bs) or not all(isinstance(i, int) and -b <= i < b for i, b in zip(idx, bs)):
        raise ConfigError(f"{what} shows one model and this one holds a batch, batch_shape={bs}: pass index= with "
                          f"{len(bs)} integer(s), entry k in range(-batch_shape[k], batch_shape[k]), got index={index!r}")
    return idx


def _check_units(units: str) -> None:
    if units not in UNITS:
        raise ConfigError(f"units must be one of {UNITS}, got {units!r}")


def _rule_outputs(coef, alpha, order: int, inputs, outputs, digits: int) -> str:
    """``"y1 = 0.5 x1 - 0.1 x2 + 0.3, y2 = ..."`` for one rule. Shape: coef ``(o, d + 1)``, alpha ``(o,)``."""
    outs = []
    for i, name in enumerate(outputs):
        if order == 0:
            expr = f"{float(coef[i, -1]):.{digits}g}"
        else:
            terms = [f"{float(coef[i, k]):+.{digits}g} {inputs[k]}" for k in range(len(inputs))]
            expr = " ".join(terms + [f"{float(coef[i, -1]):+.{digits}g}"]).lstrip("+")
        if alpha is not None:
            expr += f" (spread credit {float(alpha[i]):.{digits}g})"
        outs.append(f"{name} = {expr}")
    return ", ".join(outs)


def rules_as_text(model: TSK, input_names: Optional[Sequence[str]] = None,
                  output_names: Optional[Sequence[str]] = None, label_names: Optional[Sequence[str]] = None,
                  index: Sequence[int] = (), digits: int = 4, units: str = "original") -> list[str]:
    """One line per rule: ``"R3: IF x1 is A1 AND x2 is A2 THEN y1 = 0.5 x1 - 0.1 x2 + 0.3"``.

    ``units="original"`` (the default) writes the consequents on the inputs and
    outputs in their own units (default names ``x1 ..``, ``y1 ..``), the model's
    standardisation folded in (:func:`~neurofuzzy.fuzzy.tsk.model.consequents_in_original_units`;
    the spread credit times ``y_scale``); ``units="standardised"`` writes them on
    ``z = (x - x_offset) / x_scale``, on which the labels live (default names ``z1 ..``),
    with outputs before ``y_scale``, ``y_offset``. A batched model needs ``index``,
    one entry per batch dimension (:func:`pick_index`).

    Examples:
        >>> x = torch.linspace(-1, 1, 50, dtype=torch.float64).unsqueeze(-1)
        >>> model = neurofuzzy.tsk_from_data(x, 2 * x.squeeze(-1), num_labels=2)
        >>> _ = neurofuzzy.fit_hybrid(model, x, 2 * x.squeeze(-1), epochs=0)
        >>> lines = neurofuzzy.rules_as_text(model, input_names=["x"], output_names=["y"], digits=2)
        >>> len(lines), lines[0].split(" THEN ")[0]
        (2, 'R1: IF x is A1')
    """
    _check_units(units)
    idx = pick_index(model.batch_shape, index, "rules_as_text")
    ante, cons = model.antecedent, model.consequent
    d, o = model.d, model.o
    original = units == "original"
    zin = _names(input_names, d, "x" if original else "z")
    yout = _names(output_names, o, "y")
    labels = _label_names(ante, label_names, d)
    table = ante.rules.antecedents(d, ante.membership.num_labels)
    with torch.no_grad():
        if original:
            coef = consequents_in_original_units(model)[idx]  # (o, R, d + 1)
        else:
            th = cons.theta.detach()[idx]
            coef = th.unsqueeze(-1) if cons.order == 0 else th
        alpha = None if cons.alpha is None else cons.alpha.detach()[idx] * \
            (model.y_scale.detach()[:, None] if original else 1.0)  # (o, R)
    return [f"R{j + 1}: IF {_antecedent_text(row, zin, labels)} THEN "
            + _rule_outputs(coef[:, j], None if alpha is None else alpha[:, j], cons.order, zin, yout, digits)
            for j, row in enumerate(table.tolist())]


def controller_rules_as_text(controller, initial_theta_c: Optional[torch.Tensor] = None, *, index=(),
                             top: Optional[int] = None, digits: int = 4) -> list[str]:
    """The paper controller's x-rules: ``IF q1 is NB AND ... THEN F1 = θ_c,1j, F2 = θ_c,2j; ω_j = [...]``.

    ``initial_theta_c`` (``(*batch, n, m)``, e.g. a copy taken before
    ``simulate``) adds each rule's change and sorts by it, largest first: which
    rules the adaptation law taught. ``top`` keeps the first ``top`` lines.
    """
    rm = controller.rule_matching
    n = controller.implication.n
    index = pick_index(controller.implication.theta_c.shape[:-2], index, "controller_rules_as_text")
    d = rm.membership.d
    L = rm.membership.num_labels
    names = list(PAPER_LABEL_NAMES) if L == len(PAPER_LABEL_NAMES) else [f"A{l + 1}" for l in range(L)]
    inputs = [f"q{i + 1}" for i in range(n)] + [f"qd{i + 1}" for i in range(n)] if d == 2 * n else \
        [f"x{k + 1}" for k in range(d)]
    table = rm.rules.antecedents(d, L)
    tc = controller.implication.theta_c.detach()[tuple(index)]  # (n, m)
    om = controller.defuzzification.omega.detach()[tuple(index)]  # (n, n, m)
    order = list(range(table.shape[0]))
    delta = None
    if initial_theta_c is not None:
        delta = (tc - initial_theta_c.detach()[tuple(index)]).norm(dim=0)  # (m,)
        order = delta.argsort(descending=True).tolist()
    lines = []
    for j in order[:top]:
        then = ", ".join(f"F{i + 1} = {float(tc[i, j]):.{digits}g}" for i in range(n))
        gain = "; ".join(" ".join(f"{float(om[i, k, j]):.{digits}g}" for k in range(n)) for i in range(n))
        learned = "" if delta is None else f" (learned |Δθ_c| = {float(delta[j]):.{digits}g})"
        lines.append(f"R{j + 1}: IF {_antecedent_text(table[j].tolist(), inputs, [names] * d)} THEN {then}; "
                     f"ω_j = [{gain}]{learned}")
    return lines


def label_colours(L: int) -> list:
    """``L`` distinct colours: matplotlib's ``tab10`` up to 10 labels, ``tab20`` up to 20, else ``turbo`` sampled."""
    import matplotlib

    if L <= 10:
        return [matplotlib.colormaps["tab10"](i) for i in range(L)]
    if L <= 20:
        return [matplotlib.colormaps["tab20"](i) for i in range(L)]
    return [matplotlib.colormaps["turbo"](t) for t in torch.linspace(0.0, 1.0, L).tolist()]


def _membership_of(obj):
    """``(membership, model or None)``: a membership module, a TSK model's, or the controller's."""
    mem = getattr(getattr(obj, "antecedent", None), "membership", None) or \
        getattr(getattr(obj, "rule_matching", None), "membership", None) or obj
    return mem, (obj if isinstance(obj, TSK) else None)


def plot_memberships(membership, *, lo: Optional[float] = None, hi: Optional[float] = None, input_names=None,
                     label_names=None, index=(), points: int = 400, axes=None, units: str = "original"):
    """One panel per input with every label's degree. Returns the matplotlib figure.

    ``membership`` is a membership module or anything with ``.antecedent.membership``
    (a TSK model) or ``.rule_matching.membership`` (the controller). For a TSK model
    with ``units="original"`` (the default) each panel's axis is that input in its own
    units, ``x = x_offset + x_scale z``; otherwise the labels' own (standardised)
    axis. The range is ``[lo, hi]`` in the plotted units, by default ``z`` in
    ``[-3, 3]``. Every label has its own colour (:func:`label_colours`) and one legend
    entry; the legend sits beside the panels (outside them, in as many columns as
    keep it within the figure's height), so no label count covers the curves. A
    batched membership needs ``index`` (:func:`pick_index`).
    """
    import matplotlib.pyplot as plt

    _check_units(units)
    mem, model = _membership_of(membership)
    d, L = mem.d, mem.num_labels
    batch = tuple(getattr(mem, "batch_shape", ()))
    idx = pick_index(batch, index, "plot_memberships")
    p = next(iter(mem.parameters()))
    fk = {"dtype": p.dtype, "device": p.device}
    off, sc = (model.x_offset.detach(), model.x_scale.detach()) if model is not None and units == "original" \
        else (torch.zeros(d, **fk), torch.ones(d, **fk))
    a = off - 3 * sc if lo is None else torch.full((d,), float(lo), **fk)
    b = off + 3 * sc if hi is None else torch.full((d,), float(hi), **fk)
    X = a + (b - a) * torch.linspace(0.0, 1.0, points, **fk).unsqueeze(-1)  # (points, d): panel k's axis
    z = ((X - off) / sc).reshape(points, *(1,) * len(batch), d).expand(points, *batch, d)
    with torch.no_grad():
        mu = mem(z)[(slice(None), *idx)].cpu()  # (points, d, L)
    own = axes is None
    if own:
        fig, axes = plt.subplots(d, 1, figsize=(6 + 1.2 * math.ceil(L / 16), 1.8 * d), squeeze=False,
                                 layout="constrained")
        axes = axes[:, 0]
    fig = axes[0].figure
    inputs = _names(input_names, d, "x")
    labels = list(label_names) if label_names is not None else \
        _label_names(model.antecedent, None, 1)[0] if model is not None else [f"A{l + 1}" for l in range(L)]
    colours = label_colours(L)
    for k, ax in enumerate(axes):
        lines = [ax.plot(X[:, k].cpu(), mu[:, k, l], color=colours[l])[0] for l in range(L)]
        ax.set_ylabel(inputs[k])
        ax.set_ylim(-0.05, 1.05)
    rows = max(3, int(1.8 * d * 72 / 20) - 1)  # legend rows (about 20 pt each at small font) below its title
    kw = {"fontsize": "small", "ncols": math.ceil(L / rows), "title": "labels"}
    if own:
        fig.legend(lines, labels, loc="outside right upper", **kw)
    else:
        axes[0].legend(lines, labels, loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0, **kw)
    axes[-1].set_xlabel("input (original units)" if model is not None and units == "original" else
                        "input (standardised for a TSK model)")
    return fig


def plot_surface(model: TSK, inputs: tuple[int, int] = (0, 1), ranges=None, fixed=None, *, output: int = 0,
                 index=(), points: int = 40, ax=None):
    """Control surface ``y(x_i, x_j)`` with the other inputs at ``fixed`` (default their offsets).

    ``ranges``: ``((lo_i, hi_i), (lo_j, hi_j))`` in original units (default offset ± 2 scales);
    ``output``: which output; a batched model needs ``index`` (:func:`pick_index`).
    Returns the matplotlib figure.
    """
    import matplotlib.pyplot as plt

    idx = pick_index(model.batch_shape, index, "plot_surface")
    if not (isinstance(output, int) and 0 <= output < model.o):
        raise ConfigError(f"plot_surface: output must be an integer in [0, {model.o}), got {output!r}")
    i, j = inputs
    off, sc = model.x_offset, model.x_scale
    if ranges is None:
        ranges = [(float(off[k] - 2 * sc[k]), float(off[k] + 2 * sc[k])) for k in (i, j)]
    a = torch.linspace(*ranges[0], points, dtype=off.dtype, device=off.device)
    b = torch.linspace(*ranges[1], points, dtype=off.dtype, device=off.device)
    A, Bg = torch.meshgrid(a, b, indexing="ij")
    base = off.clone() if fixed is None else torch.as_tensor(fixed, dtype=off.dtype, device=off.device).clone()
    x = base.expand(points * points, model.d).clone()
    x[:, i], x[:, j] = A.reshape(-1), Bg.reshape(-1)
    with torch.no_grad():
        y = model(x)[(slice(None), *idx, output)].reshape(points, points).cpu()
    if ax is None:
        fig = plt.figure(figsize=(6, 4.5))
        ax = fig.add_subplot(projection="3d")
    else:
        fig = ax.figure
    ax.plot_surface(A.cpu().numpy(), Bg.cpu().numpy(), y.numpy(), cmap="viridis")
    ax.set_xlabel(f"x{i + 1}")
    ax.set_ylabel(f"x{j + 1}")
    ax.set_zlabel(f"y{output + 1}")
    return fig
