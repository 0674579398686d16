"""Rule-matching layer of Fig. 3: matching degrees ``ĝ^j(x)`` of a grid partition."""
from __future__ import annotations

from typing import Optional

from torch import nn

from ..tsk.antecedent import Antecedent
from ..tsk.rules import GridRules


class RuleMatchingLayer(Antecedent):
    """Rule matching (Sec. 3.2, eqs. 3, 4, 8): ``ĝ^j = T(A_1^j(x_1), ..., A_d^j(x_d))``.

    The generic :class:`~neurofuzzy.fuzzy.tsk.Antecedent` with the grid rule base and
    linear-domain firing (the paper's computation). Every rule takes one label
    per input (grid partition), ``m = L**d`` rules, rule ``j`` <-> labels
    ``(l_1, ..., l_d)`` with ``l_1`` most significant
    (``j = Σ_k l_k L^(d-1-k)``, see :func:`neurofuzzy.fuzzy.functional.rule_firing`).

    ``normalize=True`` (default) returns fuzzy basis functions ``ĝ / Σ_j ĝ^j``.
    The paper does not normalise the x-rules, but in our reading (paper notes §2) the
    raw products diverged from the paper's initial state in every variant
    tried, while normalised basis functions tracked: with ``Σ_j ĝ^j = 1`` the
    gain matrix ``D = ω ĝ + C`` stays a convex combination of the rule gains
    plus ``C`` wherever the state goes, instead of shrinking to ``C`` where few
    rules fire. ``normalize=False`` gives the paper's raw products;
    :meth:`raw_firing` exposes them either way.

    Args:
        membership: module mapping ``(*, d) -> (*, d, L)`` with attributes ``d``
            and ``num_labels`` (e.g. :func:`neurofuzzy.fuzzy.membership.paper_labels`).
        tnorm: ``"product"`` (paper), ``"min"`` or ``"geometric"``.
        normalize: return normalised firing strengths.
        eps: normalisation guard, see :func:`neurofuzzy.fuzzy.functional.normalize_firing`.
        firing: ``"linear"`` (paper), ``"log"`` or ``"auto"``, see :mod:`neurofuzzy.fuzzy.tsk.antecedent`.

    Input validation is done by ``membership`` (its ``validate`` flag).

    Shape:
        x: ``(*, d)`` -> ĝ: ``(*, m)``.

    Examples:
        The normalised firing strengths of the paper's 4 labels on 2 inputs (16 rules) sum to 1:

        >>> layer = neurofuzzy.RuleMatchingLayer(neurofuzzy.paper_labels(2))
        >>> g = layer(torch.randn(5, 2, generator=torch.Generator().manual_seed(0)))
        >>> g.shape, layer.num_rules
        (torch.Size([5, 16]), 16)
        >>> torch.allclose(g.sum(-1), torch.ones(5))
        True
    """

    def __init__(self, membership: nn.Module, tnorm: str = "product", normalize: bool = True,
                 eps: Optional[float] = None, *, firing: str = "linear", max_bytes: Optional[int] = None) -> None:
        super().__init__(membership, GridRules(), tnorm=tnorm, normalize=normalize, firing=firing, eps=eps,
                         max_bytes=max_bytes)

    def extra_repr(self) -> str:
        return f"num_rules={self.num_rules}, tnorm={self.tnorm!r}, normalize={self.normalize}"
