"""Input layer of Fig. 3: ``x = (q, q̇)`` to rule matching, ``e_i`` and ``q̈_id`` onward."""
from __future__ import annotations

from typing import NamedTuple, Optional

import torch
from torch import nn

from .._checks import check_input
from ..errors import ConfigError


class LayerInput(NamedTuple):
    """Output of :class:`InputLayer`.

    Shape:
        x: ``(*, d)`` with ``d = 2n``; e: ``(*, n, 2)``; qdd_ref: ``(*, n)``.
    """

    x: torch.Tensor
    e: torch.Tensor
    qdd_ref: torch.Tensor


class InputLayer(nn.Module):
    """Input layer (Sec. 3.2): passes the rule inputs and the tracking errors.

    ``x = (q, q̇) ⊙ x_scale`` (optional input scaling, a buffer; default ones)
    and ``e_i = (q_i - q_id, q̇_i - q̇_id)``.

    Args:
        n: number of joints.
        x_scale: ``(2n,)`` or scalar scaling of ``x``, or None for no scaling.
        validate: check shapes, dtypes and finiteness of the inputs (one host
            sync per call); turn off in hot loops.

    Shape:
        q, qd, q_ref, qd_ref, qdd_ref: ``(*, n)`` (broadcastable);
        returns ``LayerInput(x: (*, 2n), e: (*, n, 2), qdd_ref: (*, n))``.
    """

    def __init__(self, n: int, x_scale: Optional[torch.Tensor] = None, device=None, dtype=None,
                 *, validate: bool = True) -> None:
        super().__init__()
        if n < 1:
            raise ConfigError(f"n (joints) must be >= 1, got {n}")
        self.n = n
        self.validate = validate
        fk = {"device": device, "dtype": dtype if dtype is not None else torch.get_default_dtype()}
        scale = torch.ones(2 * n, **fk) if x_scale is None else torch.as_tensor(x_scale, **fk)
        try:
            scale = torch.broadcast_to(scale, (2 * n,)).clone()  # (d,)
        except RuntimeError:
            raise ConfigError(f"x_scale must broadcast to (d,) = ({2 * n},), got {tuple(scale.shape)}") from None
        self.register_buffer("x_scale", scale)

    def forward(self, q, qd, q_ref, qd_ref, qdd_ref) -> LayerInput:
        if self.validate:
            for name, t in (("q", q), ("qd", qd), ("q_ref", q_ref), ("qd_ref", qd_ref), ("qdd_ref", qdd_ref)):
                check_input(name, t, (self.n,), "(*, n)")
        q, qd = torch.broadcast_tensors(q, qd)
        x = torch.cat([q, qd], dim=-1) * self.x_scale  # (*, 2n)
        e = torch.stack(torch.broadcast_tensors(q - q_ref, qd - qd_ref), dim=-1)  # (*, n, 2)
        return LayerInput(x, e, qdd_ref)

    def extra_repr(self) -> str:
        return f"n={self.n}"
