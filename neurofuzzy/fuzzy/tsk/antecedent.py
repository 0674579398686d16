"""Antecedent: memberships + rule base + t-norm -> (normalised) rule firing (eqs. 3, 4, 8).

The firing is computed in one of three domains (``firing=``):

- ``"linear"``: products of the degrees, then ``ĝ / Σ ĝ``
  (:func:`~neurofuzzy.fuzzy.functional.normalize_firing`); the paper's computation.
- ``"log"``: sums of log-degrees, normalised by logsumexp
  (:func:`~neurofuzzy.fuzzy.functional.normalize_log_firing`); no underflow however
  many inputs, and the memberships' closed-form logs are used.
- ``"auto"``: linear, except for the samples whose total linear firing is below
  ``finfo.tiny / finfo.eps`` (the product underflowed or lost precision in the
  working dtype): those take the log-domain value. Costs one host sync, and the
  log path only runs when some sample needs it.

Gaussian labels with one rule per cluster and the product or geometric
t-norm take the matrix-product form of the log-firing in every domain
(:func:`~neurofuzzy.fuzzy.functional.gaussian_cluster_log_firing`).

Shape symbols: ``N`` samples (any leading dims ``*``), ``d`` inputs, ``L``
labels, ``R`` rules.
"""
from __future__ import annotations

import math
from typing import NamedTuple, Optional

import torch
from torch import nn

from ...errors import ConfigError
from .. import functional as Fn
from ..membership import Gaussian
from .guards import check_rule_memory
from .rules import GridRules

__all__ = ["Antecedent", "Firing", "FIRING_DOMAINS"]

FIRING_DOMAINS = ("linear", "log", "auto")


class Firing(NamedTuple):
    """Firing with its diagnostics.

    Shape:
        g: ``(*, R)``; no_rule: ``(*,)`` bool, the sample fires no rule (its ``g``
        is all 0); underflow: ``(*,)`` bool, its linear-domain total firing is
        ``<= finfo.tiny`` (0 or subnormal), whatever domain was used.
    """

    g: torch.Tensor
    no_rule: torch.Tensor
    underflow: torch.Tensor


class Antecedent(nn.Module):
    """``ĝ^j = T(A_1^j(x_1), ..., A_d^j(x_d))``, optionally normalised (eqs. 3, 4).

    Args:
        membership: module ``(*, d) -> (*, d, L)`` with ``d``, ``num_labels``
            (and ``log_forward`` for the log domain).
        rules: a rule base of :mod:`neurofuzzy.fuzzy.tsk.rules` (default the grid).
        tnorm: ``"product"``, ``"min"`` or ``"geometric"`` (HTSK).
        normalize: return fuzzy basis functions ``ĝ / Σ ĝ``.
        firing: ``"linear"``, ``"log"`` or ``"auto"`` (module docstring).
        eps: linear normalisation guard (:func:`~neurofuzzy.fuzzy.functional.normalize_firing`).
        max_bytes: memory limit of the firing of one call (see
            :func:`~neurofuzzy.fuzzy.tsk.guards.check_rule_memory`), checked before allocating.

    Shape:
        x: ``(*, d)`` -> ĝ: ``(*, R)``.

    Examples:
        Three rules from an explicit table over three Gaussian labels per input; the normalised firing sums to 1:

        >>> labels = neurofuzzy.Gaussian(2, centres=[-1.0, 0.0, 1.0])
        >>> antecedent = neurofuzzy.Antecedent(labels, neurofuzzy.RuleList([[0, -1], [1, 2], [-1, 0]]))
        >>> g = antecedent(torch.zeros(5, 2))
        >>> g.shape, antecedent.num_rules
        (torch.Size([5, 3]), 3)
        >>> torch.allclose(g.sum(-1), torch.ones(5))
        True
    """

    def __init__(self, membership: nn.Module, rules: Optional[nn.Module] = None, tnorm: str = "product",
                 normalize: bool = True, firing: str = "linear", eps: Optional[float] = None, *,
                 max_bytes: Optional[int] = None) -> None:
        super().__init__()
        if tnorm not in Fn.TNORMS:
            raise ConfigError(f"tnorm must be one of {sorted(Fn.TNORMS)}, got {tnorm!r}")
        if firing not in FIRING_DOMAINS:
            raise ConfigError(f"firing must be one of {FIRING_DOMAINS}, got {firing!r}")
        self.membership = membership
        self.rules = GridRules() if rules is None else rules
        self.tnorm, self.normalize, self.firing, self.eps = tnorm, normalize, firing, eps
        self.max_bytes = max_bytes
        self._num_rules = self.rules.num_rules(membership.d, membership.num_labels)
        check_rule_memory(self._num_rules, 1, (), self._dtype(), what="rule firing of one sample",
                          max_bytes=max_bytes)

    def _dtype(self) -> torch.dtype:
        p = next(iter(self.membership.parameters()), None)
        return p.dtype if p is not None else torch.get_default_dtype()

    @property
    def num_rules(self) -> int:
        """``R`` (``L**d`` for the grid)."""
        return self._num_rules

    def _guard(self, x: torch.Tensor) -> None:
        samples = math.prod(x.shape[:-1]) if x.dim() > 1 else 1
        check_rule_memory(self._num_rules, 2 * samples, (), x.dtype, what=f"rule firing of {samples} samples",
                          max_bytes=self.max_bytes)

    def _gaussian_clusters(self) -> bool:
        """Gaussian labels, one rule per cluster, product or geometric t-norm: the matrix-product path."""
        return (isinstance(self.membership, Gaussian) and self.rules.kind == "cluster"
                and self.tnorm in ("product", "geometric"))

    def raw_firing(self, x: torch.Tensor) -> torch.Tensor:
        """Unnormalised matching degrees (linear domain). Shape: ``(*, d) -> (*, R)``."""
        self._guard(x)
        if self._gaussian_clusters():
            m = self.membership
            return torch.exp(Fn.gaussian_cluster_log_firing(x, m.centre, m.width, self.tnorm))
        return self.rules.fire(self.membership(x), self.tnorm)

    def log_firing(self, x: torch.Tensor) -> torch.Tensor:
        """``log ĝ`` (``-inf`` where a rule does not fire). Shape: ``(*, d) -> (*, R)``."""
        self._guard(x)
        if not hasattr(self.membership, "log_forward"):
            raise ConfigError(f"firing='log' needs a membership with log_forward; "
                              f"{type(self.membership).__name__} has none")
        if self._gaussian_clusters():
            m = self.membership
            return Fn.gaussian_cluster_log_firing(x, m.centre, m.width, self.tnorm)
        return self.rules.log_fire(self.membership.log_forward(x), self.tnorm)

    def fire(self, x: torch.Tensor) -> Firing:
        """Firing in the selected domain with its diagnostics (see :class:`Firing`)."""
        tiny = torch.finfo(x.dtype).tiny
        if self.firing == "log":
            lg = self.log_firing(x)  # (*, R)
            top = lg.detach().amax(-1)
            no_rule = ~torch.isfinite(top)
            underflow = torch.logsumexp(lg.detach(), -1) <= math.log(tiny)
            g = Fn.normalize_log_firing(lg) if self.normalize else torch.exp(lg)
            return Firing(g, no_rule, underflow)
        raw = self.raw_firing(x)  # (*, R)
        total = raw.detach().sum(-1)
        underflow = total <= tiny
        g = Fn.normalize_firing(raw, self.eps) if self.normalize else raw
        no_rule = total <= (tiny if self.eps is None else self.eps)
        if self.firing == "auto" and self.normalize:
            lost = total <= tiny / torch.finfo(x.dtype).eps  # (*,)
            if bool(lost.any()):
                lg = self.log_firing(x)
                g = torch.where(lost.unsqueeze(-1), Fn.normalize_log_firing(lg), g)
                no_rule = ~torch.isfinite(lg.detach().amax(-1))
        return Firing(g, no_rule, underflow)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if self.firing == "linear":  # the lean path (the controller's hot loop): no diagnostics
            g = self.raw_firing(x)  # (*, R)
            return Fn.normalize_firing(g, self.eps) if self.normalize else g
        return self.fire(x).g

    def extra_repr(self) -> str:
        return (f"num_rules={self.num_rules}, rules={self.rules.kind!r}, tnorm={self.tnorm!r}, "
                f"normalize={self.normalize}, firing={self.firing!r}")
