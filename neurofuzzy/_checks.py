"""Input validation shared by the layers, robots and controllers (private)."""
from __future__ import annotations

from typing import Sequence

import torch

from .errors import ConfigError, NonFiniteError, ShapeError


def check_trailing(name: str, x: torch.Tensor, trailing: Sequence[int], symbols: str) -> None:
    """Raise ``ShapeError`` unless ``x`` has shape ``(*, *trailing)``.

    ``symbols`` is the human-readable expected shape, e.g. ``"(*, n, 2)"``.
    """
    if not isinstance(x, torch.Tensor):
        raise ShapeError(f"{name} must be a torch.Tensor of shape {symbols}, got {type(x).__name__}")
    k = len(trailing)
    if x.dim() < k or tuple(x.shape[x.dim() - k:]) != tuple(trailing):
        want = ", ".join(str(t) for t in trailing)
        raise ShapeError(
            f"{name} must have shape {symbols} = (*, {want}), got {tuple(x.shape)}"
        )


def check_floating(name: str, x: torch.Tensor) -> None:
    """Raise ``ValueError`` unless ``x`` is a floating-point tensor."""
    if not x.is_floating_point():
        raise ConfigError(f"{name} must be a floating-point tensor (float32 or float64), got {x.dtype}")


def check_finite(name: str, x: torch.Tensor) -> None:
    """Raise ``NonFiniteError`` if ``x`` holds NaN or inf (one host sync)."""
    if not bool(torch.isfinite(x).all()):
        bad = (~torch.isfinite(x)).nonzero()
        first = tuple(bad[0].tolist()) if bad.numel() else ()
        raise NonFiniteError(
            f"{name} holds NaN or infinite values (first at index {first}); finite values are required"
        )


def check_input(name: str, x: torch.Tensor, trailing: Sequence[int], symbols: str) -> None:
    """Shape, dtype and finiteness check in one call."""
    check_trailing(name, x, trailing, symbols)
    check_floating(name, x)
    check_finite(name, x)
