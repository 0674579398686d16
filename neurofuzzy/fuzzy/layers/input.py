"""Input layer of Fig. 3: the scaled rule inputs to rule matching, the error pairs and references onward.

Generic in what it computes: ``d = 2o`` rule inputs ``x = [p, v] ⊙ x_scale`` from
``o`` pairs of signals ``(p_i, v_i)``, and the ``o`` error pairs
``e_i = (p_i - p_i*, v_i - v_i*)`` against references. In the controller the
pairs are the joint positions and velocities (``o = n`` joints, ``p = q``,
``v = q̇``, eq. 12); a TSK model without such pairs standardises its ``(N, d)``
inputs itself (:class:`neurofuzzy.fuzzy.tsk.TSK`).

Shape symbols: ``*`` any leading dims (``N`` samples, ``B`` batch elements),
``o`` signal pairs (outputs of the controller), ``d = 2o`` rule inputs.
"""
from __future__ import annotations

from typing import NamedTuple, Optional

import torch
from torch import nn

from ..._checks import check_input
from ...errors import ConfigError


class LayerInput(NamedTuple):
    """Output of :class:`InputLayer`.

    Shape:
        x: ``(*, d)`` with ``d = 2o``; e: ``(*, o, 2)``; qdd_ref: ``(*, o)``.

    Examples:
        >>> out = neurofuzzy.InputLayer(2)(*(torch.zeros(2) for _ in range(5)))
        >>> isinstance(out, neurofuzzy.LayerInput), out._fields
        (True, ('x', 'e', 'qdd_ref'))
    """

    x: torch.Tensor
    e: torch.Tensor
    qdd_ref: torch.Tensor


class InputLayer(nn.Module):
    """Input layer (Sec. 3.2): passes the rule inputs and the error pairs.

    ``x = [p, v] ⊙ x_scale`` (optional input scaling, a buffer; default ones),
    ``e_i = (p_i - p_i*, v_i - v_i*)``, and the feed-forward reference passed on
    unchanged. The controller calls it with ``(q, q̇, q_d, q̇_d, q̈_d)``.

    Args:
        n: number of signal pairs ``o`` (the controller's joints); ``d = 2o``.
        x_scale: ``(d,)`` or scalar scaling of ``x``, or None for no scaling.
        validate: check shapes, dtypes and finiteness of the inputs (one host
            sync per call); turn off in hot loops.

    Shape:
        q, qd (``p``, ``v``), q_ref, qd_ref (``p*``, ``v*``), qdd_ref: ``(*, o)``
        (broadcastable); returns ``LayerInput(x: (*, d), e: (*, o, 2), qdd_ref: (*, o))``.

    Examples:
        >>> layer = neurofuzzy.InputLayer(2)  # two joints: d = 4 rule inputs
        >>> q, qd = torch.tensor([0.1, 0.2]), torch.tensor([0.0, -1.0])
        >>> out = layer(q, qd, torch.zeros(2), torch.zeros(2), torch.ones(2))
        >>> [round(v, 3) for v in out.x.tolist()]  # [q, q̇]
        [0.1, 0.2, 0.0, -1.0]
        >>> out.e.shape, out.qdd_ref.tolist()
        (torch.Size([2, 2]), [1.0, 1.0])
    """

    def __init__(self, n: int, x_scale: Optional[torch.Tensor] = None, *, device=None, dtype=None,
                 validate: bool = True) -> None:
        super().__init__()
        if n < 1:
            raise ConfigError(f"n (signal pairs, the controller's joints) must be >= 1, got {n}")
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
        x = torch.cat([q, qd], dim=-1) * self.x_scale  # (*, d)
        e = torch.stack(torch.broadcast_tensors(q - q_ref, qd - qd_ref), dim=-1)  # (*, o, 2)
        return LayerInput(x, e, qdd_ref)

    def extra_repr(self) -> str:
        return f"n={self.n}"
