"""Torque disturbances ``d(q, q̇, t)`` of eq. (1): ``M q̈ + c + g = u + d``.

A disturbance is any callable ``d(q, qd, t) -> (*, n)``; the ones here are
``nn.Module``s so that ``.to()`` moves their coefficients with the robot.

Shape
-----
``q, qd: (*, n)``, ``t``: python float, 0-dim tensor or a tensor that broadcasts
against ``*``; result ``(*, n)``. ``B`` is a batch of independent robots, ``n``
the number of joints.
"""
from __future__ import annotations

from typing import Callable

import torch
from torch import nn

from .._checks import check_trailing
from ..errors import ConfigError, ShapeError


def _time_like(t, like: torch.Tensor) -> torch.Tensor:
    """``t`` as a tensor of ``like``'s dtype and device (no copy if it already is)."""
    return torch.as_tensor(t, dtype=like.dtype, device=like.device)


class NoDisturbance(nn.Module):
    """``d = 0``.

    Shape: ``q, qd: (*, n)`` -> ``(*, n)``.

    Examples:
        >>> d = neurofuzzy.NoDisturbance()
        >>> d(torch.zeros(4, 2), torch.ones(4, 2), 0.5).abs().max().item()
        0.0
    """

    def forward(self, q: torch.Tensor, qd: torch.Tensor, t) -> torch.Tensor:
        return torch.zeros_like(qd)


class FrictionDisturbance(nn.Module):
    """Velocity friction and a sinusoidal external torque, added to ``u`` in eq. (1):
    ``d = K sin(q̇) + k_t sin t`` for any number of joints.

    Args:
        velocity_gain: ``K``, ``(n, n)``.
        time_gain: ``k_t``, ``(n,)``.

    Shape: ``q, qd: (*, n)``, ``t`` broadcasting against ``*`` -> ``(*, n)``.

    Examples:
        >>> d = neurofuzzy.FrictionDisturbance([[2.0, 0.0], [0.0, 1.0]], [0.5, 0.0], dtype=torch.float64)
        >>> qd = torch.tensor([torch.pi / 2, 0.0], dtype=torch.float64)
        >>> [round(v, 6) for v in d(torch.zeros(2, dtype=torch.float64), qd, torch.pi / 2).tolist()]  # K sin(q̇) + k_t sin t
        [2.5, 0.0]
    """

    def __init__(self, velocity_gain, time_gain, *, device=None, dtype=None):
        super().__init__()
        factory = dict(device=device, dtype=dtype if dtype is not None else torch.get_default_dtype())
        K = torch.as_tensor(velocity_gain, **factory)
        kt = torch.as_tensor(time_gain, **factory)
        if K.dim() != 2 or K.shape[0] != K.shape[1] or kt.shape != K.shape[:1]:
            raise ShapeError(f"velocity_gain must be (n, n) and time_gain (n,), got {tuple(K.shape)} and "
                             f"{tuple(kt.shape)}")
        self.register_buffer("velocity_gain", K.clone())  # (n, n)
        self.register_buffer("time_gain", kt.clone())  # (n,)

    def forward(self, q: torch.Tensor, qd: torch.Tensor, t) -> torch.Tensor:
        n = self.time_gain.shape[0]
        if qd.shape[-1] != n:
            raise ShapeError(
                f"{type(self).__name__} is defined for n = {n} joints; got qd of shape {tuple(qd.shape)}. "
                f"Use NoDisturbance, FrictionDisturbance of n = {qd.shape[-1]} or FunctionDisturbance."
            )
        t = _time_like(t, qd)
        friction = torch.matmul(torch.sin(qd), self.velocity_gain.transpose(-1, -2))  # (*, n)
        return friction + torch.sin(t)[..., None] * self.time_gain


class PaperDisturbance(FrictionDisturbance):
    """Friction and external torque of Sec. 6, added to ``u`` in eq. (1).

    ``d1 = 2.0 sin q̇1 + 2.5 sin q̇2 + 0.5 sin t``,
    ``d2 = 5.0 sin q̇1 + 4.0 sin q̇2 + 0.4 sin t``,
    i.e. ``d = K sin(q̇) + k_t sin t`` with ``K = [[2.0, 2.5], [5.0, 4.0]]`` and
    ``k_t = (0.5, 0.4)``. Defined for the two-link arm only (``n = 2``); other
    ``n`` raise ``ShapeError``.

    Shape: ``q, qd: (*, 2)``, ``t`` broadcasting against ``*`` -> ``(*, 2)``.

    Examples:
        >>> d = neurofuzzy.PaperDisturbance(dtype=torch.float64)
        >>> qd = torch.tensor([torch.pi / 2, 0.0], dtype=torch.float64)
        >>> [round(v, 6) for v in d(torch.zeros(2, dtype=torch.float64), qd, 0.0).tolist()]  # 2.0 sin q̇1, 5.0 sin q̇1
        [2.0, 5.0]
    """

    def __init__(self, *, device=None, dtype=None):
        super().__init__([[2.0, 2.5], [5.0, 4.0]], [0.5, 0.4], device=device, dtype=dtype)


class FunctionDisturbance(nn.Module):
    """Wrap a plain callable ``fn(q, qd, t) -> (*, n)`` as a disturbance.

    The result is checked for shape ``(*, n)`` matching ``qd`` (broadcast).

    Shape: ``q, qd: (*, n)`` -> ``(*, n)``.

    Examples:
        >>> d = neurofuzzy.FunctionDisturbance(lambda q, qd, t: -0.5 * qd)  # viscous friction
        >>> d(torch.zeros(2), torch.tensor([1.0, -2.0]), 0.0).tolist()
        [-0.5, 1.0]
    """

    def __init__(self, fn: Callable):
        super().__init__()
        if not callable(fn):
            raise ConfigError(f"FunctionDisturbance needs a callable fn(q, qd, t), got {type(fn).__name__}")
        self.fn = fn

    def forward(self, q: torch.Tensor, qd: torch.Tensor, t) -> torch.Tensor:
        d = self.fn(q, qd, t)
        check_trailing("disturbance output", d, (qd.shape[-1],), "(*, n)")
        return d.expand_as(qd) if d.shape != qd.shape else d

    def extra_repr(self) -> str:
        return f"fn={getattr(self.fn, '__name__', repr(self.fn))}"


DISTURBANCES: dict[str, type[nn.Module]] = {
    "none": NoDisturbance,
    "paper": PaperDisturbance,
}


def make_disturbance(spec, *, device=None, dtype=None) -> nn.Module:
    """Build a disturbance from ``None`` (no disturbance), a ``DISTURBANCES`` key,
    an ``nn.Module`` (returned as is) or a plain callable (wrapped).
    """
    if spec is None:
        return NoDisturbance()
    if isinstance(spec, str):
        if spec not in DISTURBANCES:
            raise ConfigError(f"unknown disturbance {spec!r}; choose one of {sorted(DISTURBANCES)}")
        cls = DISTURBANCES[spec]
        return cls(device=device, dtype=dtype) if cls is PaperDisturbance else cls()
    if isinstance(spec, nn.Module):
        return spec
    if callable(spec):
        return FunctionDisturbance(spec)
    raise ConfigError(f"disturbance must be None, a name in {sorted(DISTURBANCES)} or a callable, got {spec!r}")
