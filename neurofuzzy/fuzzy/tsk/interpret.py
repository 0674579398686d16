"""Interpretability: rules as text, membership plots, control surfaces.

Works for any :class:`~neurofuzzy.fuzzy.tsk.TSK` model and for the paper's
controller (its rule-matching layer and learned consequents): for the latter
:func:`controller_rules_as_text` lists the 256 (or ``L**d``) rules with their
learned ``θ_c`` and, given the parameters before learning, sorts them by how
much each rule learned.

Shape symbols: ``d`` inputs, ``L`` labels, ``R`` rules, ``o`` outputs.
"""
from __future__ import annotations

from typing import Optional, Sequence

import torch

from ...errors import ConfigError
from ..membership import PAPER_LABEL_NAMES
from .model import TSK

__all__ = ["rules_as_text", "controller_rules_as_text", "plot_memberships", "plot_surface"]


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


def rules_as_text(model: TSK, input_names: Optional[Sequence[str]] = None,
                  output_names: Optional[Sequence[str]] = None, label_names: Optional[Sequence[str]] = None,
                  index: Sequence[int] = (), digits: int = 4) -> list[str]:
    """One line per rule: ``"R3: IF z1 is A1 AND z2 is A2 THEN y = 0.5 z1 - 0.1 z2 + 0.3"``.

    Inputs are the standardised ``z = (x - x_offset) / x_scale`` on which the
    labels live; outputs are before ``y_scale``, ``y_offset``. ``index`` picks
    one model of a batch.

    Examples:
        >>> x = torch.linspace(-1, 1, 50, dtype=torch.float64).unsqueeze(-1)
        >>> model = neurofuzzy.tsk_from_data(x, 2 * x.squeeze(-1), num_labels=2)
        >>> _ = neurofuzzy.fit_hybrid(model, x, 2 * x.squeeze(-1), epochs=0)
        >>> lines = neurofuzzy.rules_as_text(model, input_names=["x"], output_names=["y"], digits=2)
        >>> len(lines), lines[0].split(" THEN ")[0]
        (2, 'R1: IF x is A1')
    """
    ante, cons = model.antecedent, model.consequent
    d, o = model.d, model.o
    zin = _names(input_names, d, "z")
    yout = _names(output_names, o, "y")
    labels = _label_names(ante, label_names, d)
    table = ante.rules.antecedents(d, ante.membership.num_labels)
    theta = cons.theta.detach()[tuple(index)]
    alpha = None if cons.alpha is None else cons.alpha.detach()[tuple(index)]
    lines = []
    for j, row in enumerate(table.tolist()):
        outs = []
        for i in range(o):
            if cons.order == 0:
                expr = f"{float(theta[i, j]):.{digits}g}"
            else:
                terms = [f"{float(theta[i, j, k]):+.{digits}g} {zin[k]}" for k in range(d)]
                expr = " ".join(terms + [f"{float(theta[i, j, d]):+.{digits}g}"]).lstrip("+")
            if alpha is not None:
                expr += f" (spread credit {float(alpha[i, j]):.{digits}g})"
            outs.append(f"{yout[i]} = {expr}")
        lines.append(f"R{j + 1}: IF {_antecedent_text(row, zin, labels)} THEN " + ", ".join(outs))
    return lines


def controller_rules_as_text(controller, initial_theta_c: Optional[torch.Tensor] = None, *, index=(),
                             top: Optional[int] = None, digits: int = 4) -> list[str]:
    """The paper controller's x-rules: ``IF q1 is NB AND ... THEN F1 = θ_c,1j, F2 = θ_c,2j; ω_j = [...]``.

    ``initial_theta_c`` (``(*batch, n, m)``, e.g. a copy taken before
    ``simulate``) adds each rule's change and sorts by it, largest first: which
    rules the adaptation law taught. ``top`` keeps the first ``top`` lines.
    """
    rm = controller.rule_matching
    n = controller.implication.n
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


def plot_memberships(membership, *, lo: float = -3.0, hi: float = 3.0, input_names=None, label_names=None,
                     index=(), points: int = 400, axes=None):
    """One panel per input with every label's degree over ``[lo, hi]``. Returns the matplotlib figure.

    ``membership`` is a membership module or anything with ``.antecedent.membership``
    (a TSK model) or ``.rule_matching.membership`` (the controller).
    """
    import matplotlib.pyplot as plt

    mem = getattr(getattr(membership, "antecedent", None), "membership", None) or \
        getattr(getattr(membership, "rule_matching", None), "membership", None) or membership
    d, L = mem.d, mem.num_labels
    p = next(iter(mem.parameters()))
    r = torch.linspace(lo, hi, points, dtype=p.dtype, device=p.device)
    batch = tuple(getattr(mem, "batch_shape", ()))
    x = r.reshape(points, *(1,) * len(batch), 1).expand(points, *batch, d)
    with torch.no_grad():
        mu = mem(x)[(slice(None), *index)].cpu() if batch else mem(x).cpu()  # (points, d, L)
    if axes is None:
        fig, axes = plt.subplots(d, 1, figsize=(6, 1.8 * d), squeeze=False, sharex=True)
        axes = axes[:, 0]
    else:
        fig = axes[0].figure
    inputs = _names(input_names, d, "x")
    labels = label_names or [f"A{l + 1}" for l in range(L)]
    for k, ax in enumerate(axes):
        for l in range(L):
            ax.plot(r.cpu(), mu[:, k, l], label=labels[l] if L <= 12 else None)
        ax.set_ylabel(inputs[k])
        ax.set_ylim(-0.05, 1.05)
    if L <= 12:
        axes[0].legend(loc="upper right", fontsize="small", ncol=min(L, 6))
    axes[-1].set_xlabel("input (standardised for a TSK model)")
    fig.tight_layout()
    return fig


def plot_surface(model: TSK, inputs: tuple[int, int] = (0, 1), ranges=None, fixed=None, *, output: int = 0,
                 index=(), points: int = 40, ax=None):
    """Control surface ``y(x_i, x_j)`` with the other inputs at ``fixed`` (default their offsets).

    ``ranges``: ``((lo_i, hi_i), (lo_j, hi_j))`` in original units (default offset ± 2 scales).
    Returns the matplotlib figure.
    """
    import matplotlib.pyplot as plt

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
        y = model(x)[(slice(None), *index, output)].reshape(points, points).cpu()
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
