"""Rule bases: which label of each input every rule takes (eq. 3's ``A_k^j``).

- :class:`GridRules`: every combination of labels, ``R = L**d`` (Fig. 3, the paper).
- :class:`ClusterRules`: one rule per cluster, each rule its own label on every
  input (``R = L``): the rule count does not grow with ``d``.
- :class:`RuleList`: an explicit ``(R, d)`` table of label indices (``-1``: the
  input is absent from the rule).

Each maps label degrees ``mu: (*, d, L)`` to matching degrees ``(*, R)`` with a
t-norm (:data:`neurofuzzy.fuzzy.functional.TNORMS`), in the linear or the log domain.
"""
from __future__ import annotations

import itertools

import torch
from torch import nn

from ...errors import ConfigError
from .. import functional as Fn

__all__ = ["GridRules", "ClusterRules", "RuleList", "RULE_BASES"]


class GridRules(nn.Module):
    """Grid partition: rule ``j ↔ (l_1, ..., l_d)``, ``l_1`` most significant (row-major).

    Shape:
        mu: ``(*, d, L)`` -> ``(*, L**d)``.

    Examples:
        >>> rules = neurofuzzy.GridRules()
        >>> rules.num_rules(2, 3), rules.antecedents(2, 3)[:4].tolist()
        (9, [[0, 0], [0, 1], [0, 2], [1, 0]])
        >>> mu = torch.rand(4, 2, 3, generator=torch.Generator().manual_seed(0))  # (*, d, L)
        >>> rules.fire(mu, "product").shape
        torch.Size([4, 9])
    """

    kind = "grid"

    def num_rules(self, d: int, L: int) -> int:
        return L ** d

    def antecedents(self, d: int, L: int) -> torch.Tensor:
        """Label index of every rule on every input. Shape: ``(L**d, d)`` long."""
        return torch.tensor(list(itertools.product(range(L), repeat=d)), dtype=torch.long).reshape(-1, d)

    def fire(self, mu: torch.Tensor, tnorm: str) -> torch.Tensor:
        return Fn.rule_firing(mu, tnorm)

    def log_fire(self, log_mu: torch.Tensor, tnorm: str) -> torch.Tensor:
        return Fn.log_rule_firing(log_mu, tnorm)


class ClusterRules(nn.Module):
    """One rule per cluster: rule ``j`` takes label ``j`` of every input (``R = L``).

    Shape:
        mu: ``(*, d, R)`` -> ``(*, R)``.

    Examples:
        >>> rules = neurofuzzy.ClusterRules()
        >>> rules.num_rules(2, 3), rules.antecedents(2, 3).tolist()
        (3, [[0, 0], [1, 1], [2, 2]])
        >>> mu = torch.rand(4, 2, 3, generator=torch.Generator().manual_seed(0))
        >>> torch.equal(rules.fire(mu, "min"), mu.amin(-2))
        True
    """

    kind = "cluster"

    def num_rules(self, d: int, L: int) -> int:
        return L

    def antecedents(self, d: int, L: int) -> torch.Tensor:
        return torch.arange(L).unsqueeze(-1).expand(L, d).clone()

    def fire(self, mu: torch.Tensor, tnorm: str) -> torch.Tensor:
        return Fn.reduce_tnorm(mu, tnorm)

    def log_fire(self, log_mu: torch.Tensor, tnorm: str) -> torch.Tensor:
        return Fn.log_reduce_tnorm(log_mu, tnorm)


class RuleList(nn.Module):
    """An explicit rule table: rule ``j`` takes label ``table[j, k]`` on input ``k``.

    Args:
        table: ``(R, d)`` integers in ``[-1, L)``; ``-1`` leaves input ``k`` out of rule ``j``.

    Shape:
        mu: ``(*, d, L)`` -> ``(*, R)``.

    Examples:
        Rule 0 uses input 1's label 0 only, rule 2 input 2's label 0 only:

        >>> rules = neurofuzzy.RuleList([[0, -1], [1, 2], [-1, 0]])
        >>> mu = torch.rand(4, 2, 3, generator=torch.Generator().manual_seed(0))
        >>> g = rules.fire(mu, "product")
        >>> g.shape, torch.equal(g[:, 0], mu[:, 0, 0]), torch.equal(g[:, 2], mu[:, 1, 0])
        (torch.Size([4, 3]), True, True)
    """

    kind = "list"

    def __init__(self, table) -> None:
        super().__init__()
        t = torch.as_tensor(table)
        if t.dim() != 2 or t.shape[0] < 1 or t.dtype.is_floating_point or bool((t < -1).any()):
            raise ConfigError(f"a rule list must be an (R, d) table of label indices >= -1, got {table!r}")
        if bool((t < 0).all(-1).any()):
            raise ConfigError("every rule of a rule list needs at least one input (a row of -1 fires always)")
        self.register_buffer("table", t.long())

    def num_rules(self, d: int, L: int) -> int:
        if self.table.shape[1] != d or int(self.table.max()) >= L:
            raise ConfigError(f"rule list of shape {tuple(self.table.shape)} with labels up to "
                              f"{int(self.table.max())} does not fit d = {d} inputs with L = {L} labels")
        return self.table.shape[0]

    def antecedents(self, d: int, L: int) -> torch.Tensor:
        return self.table.cpu()

    def fire(self, mu: torch.Tensor, tnorm: str) -> torch.Tensor:
        return Fn.reduce_tnorm(Fn.select_antecedents(mu, self.table, 1.0), tnorm)

    def log_fire(self, log_mu: torch.Tensor, tnorm: str) -> torch.Tensor:
        return Fn.log_reduce_tnorm(Fn.select_antecedents(log_mu, self.table, 0.0), tnorm)

    def extra_repr(self) -> str:
        return f"num_rules={self.table.shape[0]}"


RULE_BASES = {"grid": GridRules, "cluster": ClusterRules, "list": RuleList}
