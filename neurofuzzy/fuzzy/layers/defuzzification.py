"""Defuzzification layer of Fig. 3: the computed-torque form of eq. (6), eq. (12).

Generic in what it computes: a matrix-gain defuzzifier over ``R`` rules and
``o`` outputs, ``u = D(ĝ)^-1 v`` with ``D(ĝ) = Σ_j ĝ_j Ω_j + C`` (``o × o``), for
any normalised firing ``ĝ`` and right-hand side ``v = F + h``. In the
controller ``o = n`` joints, ``R = m`` x-rules and ``u`` is the torque.

Shape symbols: ``*`` any leading dims (``N`` samples, ``B`` batch elements),
``R`` rules, ``o`` outputs.
"""
from __future__ import annotations

from typing import Optional, Sequence

import torch
from torch import nn

from ..._checks import check_input
from ...errors import ConfigError
from .. import functional as Fn
from ..tsk.guards import check_rule_memory


class DefuzzificationLayer(nn.Module):
    """Defuzzification (Sec. 3.2, eq. 6 in the form 12): ``u = D^-1 (F + h)``.

    ``D_ik = ω_ik^T ĝ + c_ik``. Parameter ``omega``: ``(*batch, o, o, R)``;
    the bias matrix ``C`` is a buffer ``(*batch, o, o)`` (a constant: scalar or
    ``(o, o)`` matrix, broadcast). ``reset_parameters()`` sets
    ``ω_ik^j = δ_ik``, so with normalised ``ĝ`` the initial ``D = I + C`` is
    invertible for the paper's ``C = 1`` (``ω = 0`` would give the singular
    all-ones ``D``); the least-squares initialisation of Sec. 5.2 overwrites it.

    Args:
        n: outputs ``o`` (the controller's joints); m: rules ``R`` (its x-rules);
        bias: ``C`` (paper Sec. 6: ``c_ij = 1``).
        on_singular, rcond: see :func:`neurofuzzy.fuzzy.functional.solve_gain`.
        validate: check input shapes, dtypes and finiteness (host sync); off in hot loops.
        max_bytes: memory limit of ``ω``, checked before allocating
            (:func:`~neurofuzzy.fuzzy.tsk.guards.check_rule_memory`).

    This is the robot-specific defuzzifier of eq. (12) (a matrix gain solved
    for the torque); the generic TSK defuzzifier, a normalised weighted sum,
    is :func:`~neurofuzzy.fuzzy.functional.consequent_sum`.

    Shape:
        g: ``(*, R)``; F, h: ``(*, o)``; returns u: ``(*, o)``.

    Examples:
        At its initial state ``D = I + C`` with ``C`` all ones, so for two joints ``u = D⁻¹ (F + h)``:

        >>> layer = neurofuzzy.DefuzzificationLayer(2, 16, dtype=torch.float64)
        >>> g = torch.full((16,), 1 / 16, dtype=torch.float64)
        >>> layer.gain_matrix(g).tolist()
        [[2.0, 1.0], [1.0, 2.0]]
        >>> u = layer(g, torch.tensor([3.0, 0.0], dtype=torch.float64), torch.zeros(2, dtype=torch.float64))
        >>> [round(v, 6) for v in u.tolist()]
        [2.0, -1.0]
    """

    def __init__(self, n: int, m: int, *, batch_shape: Sequence[int] = (), bias=1.0, device=None,
                 dtype=None, on_singular: str = "raise", rcond: float = 1e-8,
                 validate: bool = True, max_bytes: Optional[int] = None) -> None:
        super().__init__()
        if n < 1 or m < 1:
            raise ConfigError(f"n, m must be >= 1, got {n}, {m}")
        check_rule_memory(m, n * n, batch_shape, dtype, what="DefuzzificationLayer (omega)", max_bytes=max_bytes)
        if on_singular not in ("raise", "nan"):
            raise ConfigError(f"on_singular must be 'raise' or 'nan', got {on_singular!r}")
        self.n, self.m = n, m
        self.batch_shape = torch.Size(batch_shape)
        self.on_singular, self.rcond, self.validate = on_singular, float(rcond), validate
        fk = {"device": device, "dtype": dtype}
        self.omega = nn.Parameter(torch.empty(*self.batch_shape, n, n, m, **fk))
        C = torch.as_tensor(bias, dtype=self.omega.dtype, device=self.omega.device)
        try:
            C = torch.broadcast_to(C, (*self.batch_shape, n, n)).clone()  # (*batch, n, n)
        except RuntimeError:
            raise ConfigError(f"bias must broadcast to (*batch, n, n) = "
                              f"{(*self.batch_shape, n, n)}, got {tuple(C.shape)}") from None
        self.register_buffer("bias", C)
        self.reset_parameters()

    def reset_parameters(self) -> None:
        """``ω_ik^j = δ_ik`` for every rule ``j``."""
        with torch.no_grad():
            eye = torch.eye(self.n, dtype=self.omega.dtype, device=self.omega.device)
            self.omega.copy_(eye.unsqueeze(-1).expand_as(self.omega))

    def gain_matrix(self, g: torch.Tensor) -> torch.Tensor:
        """``D`` of eq. (12). Shape: ``(*, R) -> (*, o, o)``."""
        if self.validate:
            check_input("g", g, (self.m,), "(*, m)")
        return Fn.gain_matrix(self.omega, g, self.bias)

    def forward(self, g: torch.Tensor, F: torch.Tensor, h: torch.Tensor) -> torch.Tensor:
        if self.validate:
            check_input("F", F, (self.n,), "(*, n)")
            check_input("h", h, (self.n,), "(*, n)")
        D = self.gain_matrix(g)  # (*, o, o)
        return Fn.solve_gain(D, F + h, rcond=self.rcond, on_singular=self.on_singular)

    def extra_repr(self) -> str:
        return (f"n={self.n}, m={self.m}, batch_shape={tuple(self.batch_shape)}, "
                f"on_singular={self.on_singular!r}, rcond={self.rcond:g}")
