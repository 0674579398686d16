"""Implication layer of Fig. 3: singleton consequents (eq. 10) and TS error rules (eq. 11)."""
from __future__ import annotations

from typing import NamedTuple, Optional, Sequence

import torch
from torch import nn

from ..._checks import check_input
from ...errors import ConfigError
from .. import functional as Fn
from ..tsk.guards import check_rule_memory


class Implication(NamedTuple):
    """Output of :class:`ImplicationLayer`: ``F`` and ``h`` of eq. (12).

    Shape:
        F: ``(*, n)``; h: ``(*, n)``.

    Examples:
        >>> layer = neurofuzzy.ImplicationLayer(2, 16)
        >>> out = layer(torch.full((16,), 1 / 16), torch.zeros(2, 2), torch.ones(2))
        >>> isinstance(out, neurofuzzy.Implication), out.F.shape, out.h.shape
        (True, torch.Size([2]), torch.Size([2]))
    """

    F: torch.Tensor
    h: torch.Tensor


class ImplicationLayer(nn.Module):
    """Implication layer (Sec. 3.2, eqs. 10–12).

    Parameters (all with leading ``batch_shape``):

    - ``theta_c``: ``(*batch, n, m)`` credit-weighted consequent centres
      ``θ_c = ω_ii c_u`` (eq. 12, first block of ``θ^{(ca)}``);
    - ``alpha``: ``(*batch, n, m)`` spread differences (second block; ½ of
      eq. (10)'s ``α`` under ``β = 1/ω``, see :func:`~neurofuzzy.fuzzy.functional.consequent_sum`);
    - ``gains``: ``(*batch, n, m_e, 2)`` TS gains ``a_i^j = (k_p, k_v)`` (eq. 11).

    Outputs ``F_i = Σ_j θ_{c,ij} ĝ_j - Σ_j α_ij f~_j`` and
    ``h_i = Σ_j ĝ_{e,i}^j (q̈_id - a_i^{jT} e_i)`` (``g_e=None`` with
    ``m_e = 1``: ``h_i = q̈_id - a_i^T e_i``).

    Args:
        n: joints; m: x-rules; num_error_rules: ``m_e``.
        kp, kv: initial TS gains (paper Sec. 6: 100, 65).
        validate: check input shapes, dtypes and finiteness (host sync); off in hot loops.
        max_bytes: memory limit of ``θ_c`` and ``α`` together, checked before allocating
            (:func:`~neurofuzzy.fuzzy.tsk.guards.check_rule_memory`).

    ``F`` is the generic zero-order TSK output with the spread-credit term,
    :func:`~neurofuzzy.fuzzy.functional.consequent_sum`, as in :class:`neurofuzzy.fuzzy.tsk.Consequent`.

    Shape:
        g: ``(*, m)``; e: ``(*, n, 2)``; qdd_ref: ``(*, n)``; g_e: ``(*, n, m_e)``
        or None; returns ``Implication(F: (*, n), h: (*, n))``.

    Examples:
        At its initial state (``θ_c = α = 0``, gains 100 and 65) ``F = 0`` and ``h = q̈_d − 100 e − 65 ė``:

        >>> layer = neurofuzzy.ImplicationLayer(1, 4)
        >>> g = torch.full((4,), 0.25)
        >>> e = torch.tensor([[0.01, -0.02]])  # (n, 2): position and velocity error of the joint
        >>> out = layer(g, e, torch.tensor([1.0]))
        >>> out.F.tolist(), round(out.h.item(), 4)
        ([0.0], 1.3)
    """

    def __init__(self, n: int, m: int, *, batch_shape: Sequence[int] = (), num_error_rules: int = 1,
                 device=None, dtype=None, kp: float = 100.0, kv: float = 65.0,
                 validate: bool = True, max_bytes: Optional[int] = None) -> None:
        super().__init__()
        if n < 1 or m < 1 or num_error_rules < 1:
            raise ConfigError(f"n, m, num_error_rules must be >= 1, got {n}, {m}, {num_error_rules}")
        check_rule_memory(m, 2 * n, batch_shape, dtype, what="ImplicationLayer (theta_c, alpha)",
                          max_bytes=max_bytes)
        self.n, self.m, self.num_error_rules = n, m, num_error_rules
        self.batch_shape = torch.Size(batch_shape)
        self.kp, self.kv = float(kp), float(kv)
        self.validate = validate
        fk = {"device": device, "dtype": dtype}
        self.theta_c = nn.Parameter(torch.empty(*self.batch_shape, n, m, **fk))
        self.alpha = nn.Parameter(torch.empty(*self.batch_shape, n, m, **fk))
        self.gains = nn.Parameter(torch.empty(*self.batch_shape, n, num_error_rules, 2, **fk))
        self.reset_parameters()

    def reset_parameters(self) -> None:
        """``θ_c = 0``, ``α = 0``, ``a_i^j = (kp, kv)``."""
        with torch.no_grad():
            self.theta_c.zero_()
            self.alpha.zero_()
            self.gains[..., 0].fill_(self.kp)
            self.gains[..., 1].fill_(self.kv)

    def consequent_sum(self, g: torch.Tensor) -> torch.Tensor:
        """``F = -θ^{(ca)T} f̂`` (eq. 12). Shape: ``(*, m) -> (*, n)``."""
        if self.validate:
            check_input("g", g, (self.m,), "(*, m)")
        return Fn.consequent_sum(self.theta_c, self.alpha, g)

    def forward(self, g: torch.Tensor, e: torch.Tensor, qdd_ref: torch.Tensor,
                g_e: Optional[torch.Tensor] = None) -> Implication:
        if self.validate:
            check_input("e", e, (self.n, 2), "(*, n, 2)")
            check_input("qdd_ref", qdd_ref, (self.n,), "(*, n)")
            if g_e is not None:
                check_input("g_e", g_e, (self.n, self.num_error_rules), "(*, n, m_e)")
        F = self.consequent_sum(g)  # (*, n)
        h = Fn.takagi_sugeno_output(e, qdd_ref, self.gains, g_e)  # (*, n)
        return Implication(F, h)

    def extra_repr(self) -> str:
        return (f"n={self.n}, m={self.m}, num_error_rules={self.num_error_rules}, "
                f"batch_shape={tuple(self.batch_shape)}")
