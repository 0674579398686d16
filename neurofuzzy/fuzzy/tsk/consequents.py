"""TSK consequents: zero order, first order, optionally with the paper's spread-credit term.

Rule ``j`` has output ``c_oj`` (a constant, or linear in the inputs) and the
model output is the TSK defuzzifier, the normalised weighted sum
``y_o = Σ_j ĝ_j c_oj - Σ_j α_oj f~_j`` (:func:`~neurofuzzy.fuzzy.functional.consequent_sum`;
the ``α`` term is eq. (12)'s spread credit, off by default). The output is
linear in the coefficients (``θ``, ``α``), which is what hybrid learning's least
squares uses (:meth:`Consequent.regressor`).

Shape symbols: ``N`` samples (``*``), ``d`` inputs, ``R`` rules, ``o`` outputs,
``B`` models (``batch_shape``).
"""
from __future__ import annotations

import math
from typing import Optional, Sequence

import torch
from torch import nn

from ...errors import ConfigError
from .. import functional as Fn
from .guards import check_rule_memory

__all__ = ["Consequent"]


class Consequent(nn.Module):
    """Rule outputs and the TSK defuzzifier.

    Parameters: ``theta``: ``(*batch, o, R)`` (order 0) or ``(*batch, o, R, d + 1)``
    (order 1, last entry the constant); ``alpha``: ``(*batch, o, R)`` with
    ``spread=True``. ``reset_parameters()`` sets both to 0.

    Args:
        d: inputs; o: outputs; num_rules: ``R``; order: 0 or 1.
        spread: add eq. (12)'s spread-credit term ``-Σ_j α_oj f~_j``.
        max_bytes: parameter memory limit, checked before allocating.

    Shape:
        g: ``(*, R)``; x: ``(*, d)``; returns y: ``(*, o)``.

    Examples:
        First-order consequents start at 0; ``theta`` holds ``d + 1`` coefficients per output and rule:

        >>> consequent = neurofuzzy.Consequent(2, 1, 3)
        >>> consequent.theta.shape
        torch.Size([1, 3, 3])
        >>> y = consequent(torch.full((5, 3), 1 / 3), torch.zeros(5, 2))  # g: (*, R), x: (*, d)
        >>> y.shape, bool((y == 0).all())
        (torch.Size([5, 1]), True)
    """

    def __init__(self, d: int, o: int, num_rules: int, order: int = 1, spread: bool = False,
                 batch_shape: Sequence[int] = (), device=None, dtype=None, *,
                 max_bytes: Optional[int] = None) -> None:
        super().__init__()
        if order not in (0, 1):
            raise ConfigError(f"consequent order must be 0 (constant) or 1 (linear), got {order!r}")
        if min(d, o, num_rules) < 1:
            raise ConfigError(f"d, o, num_rules must be >= 1, got {d}, {o}, {num_rules}")
        self.d, self.o, self.num_rules, self.order, self.spread = d, o, num_rules, order, bool(spread)
        self.batch_shape = torch.Size(batch_shape)
        per_rule = o * ((d + 1) if order == 1 else 1) + (o if spread else 0)
        check_rule_memory(num_rules, per_rule, batch_shape, dtype, what="consequent parameters",
                          max_bytes=max_bytes)
        fk = {"device": device, "dtype": dtype}
        tail = (o, num_rules, d + 1) if order == 1 else (o, num_rules)
        self.theta = nn.Parameter(torch.empty(*self.batch_shape, *tail, **fk))
        self.alpha = nn.Parameter(torch.empty(*self.batch_shape, o, num_rules, **fk)) if spread else None
        self.reset_parameters()

    def reset_parameters(self) -> None:
        with torch.no_grad():
            self.theta.zero_()
            if self.alpha is not None:
                self.alpha.zero_()

    @property
    def num_coefficients(self) -> int:
        """``P``, the length of one output's row of :meth:`regressor`."""
        return math.prod(self.theta.shape[len(self.batch_shape) + 1:]) + (self.num_rules if self.spread else 0)

    def rule_outputs(self, x: torch.Tensor) -> torch.Tensor:
        """``c_oj``: ``(*batch, o, R)`` (order 0) or ``(*, o, R)`` (order 1)."""
        return self.theta if self.order == 0 else Fn.linear_consequents(self.theta, x)

    def forward(self, g: torch.Tensor, x: torch.Tensor) -> torch.Tensor:
        return Fn.consequent_sum(self.rule_outputs(x), self.alpha, g)  # (*, o)

    def regressor(self, g: torch.Tensor, x: torch.Tensor) -> torch.Tensor:
        """``φ`` with ``y_o = φ · coef_o``. Shape: ``(*, R), (*, d) -> (*, P)``."""
        return Fn.tsk_regressor(g, x if self.order == 1 else None, self.spread)

    @torch.no_grad()
    def set_coefficients_(self, coef: torch.Tensor) -> None:
        """Write ``coef: (*batch, o, P)`` (the layout of :meth:`regressor`) into ``θ`` and ``α``."""
        R = self.num_rules
        nt = self.num_coefficients - (R if self.spread else 0)
        self.theta.copy_(coef[..., :nt].reshape(self.theta.shape))
        if self.spread:
            self.alpha.copy_(coef[..., nt:])

    def extra_repr(self) -> str:
        return (f"d={self.d}, o={self.o}, num_rules={self.num_rules}, order={self.order}, spread={self.spread}, "
                f"batch_shape={tuple(self.batch_shape)}")
