"""Torque saturation of ``simulate(..., u_max=...)``: the actuators' limits.

The plant receives ``u_i = clamp(ũ_i, −u_max,i, u_max,i)`` of the controller's torque ``ũ``.
That clipped torque is the one recorded (``SimulationResult.u``), counted in the per-period
statistics (``u_sq``, ``u_peak``; ``saturated`` counts the steps a joint was clipped) and
given to the adaptation law (``adapt_(…, u, …)``): the law's regressor ``ĝ u`` of eq. (15)
then uses the torque that acted on the plant, as a controller that knows its actuators'
limits would. A non-finite ``ũ`` still freezes the element (``NONFINITE_TORQUE``) before
any clipping.

Shape symbols: ``B`` elements, ``n`` joints.
"""
from __future__ import annotations

import torch

from ..errors import ConfigError, ShapeError

__all__ = ["check_u_max", "saturate"]


def check_u_max(u_max, B: int, n: int, dtype: torch.dtype, device) -> torch.Tensor | None:
    """``u_max`` as a ``(1, n)`` or ``(B, n)`` tensor of ``dtype`` on ``device`` (``None`` stays
    ``None``). A number or ``(n,)`` is one limit for every element; ``(B, n)`` one per element.
    Entries must be ``> 0`` (``inf``: that joint unlimited)."""
    if u_max is None:
        return None
    if isinstance(u_max, bool):
        raise ConfigError(f"u_max must be a torque limit in N m (> 0), got {u_max!r}")
    try:
        x = torch.as_tensor(u_max, dtype=torch.float64).detach()
    except (TypeError, ValueError, RuntimeError) as err:
        raise ConfigError(f"u_max must be a number or a tensor of torque limits (N m), got {u_max!r}") from err
    if x.dim() == 0:
        x = x.expand(n)
    if x.dim() == 1:
        x = x[None]
    if x.shape not in ((1, n), (B, n)):
        raise ShapeError(f"u_max must be a number, (n,) = ({n},) or (B, n) = ({B}, {n}), got {tuple(x.shape)}")
    if not bool((x > 0).all()):  # NaN fails too
        raise ConfigError(f"u_max must be > 0 on every joint (N m; inf for no limit), got {x.tolist()}")
    return x.to(device=device, dtype=dtype).contiguous()


def saturate(u: torch.Tensor, u_max: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """``(clamp(u, −u_max, u_max), |u| > u_max)``: the applied torque and where it was clipped.

    Shape: ``u: (B, n)``; ``u_max: (1 | B, n)`` → ``(B, n)``, ``(B, n)`` bool.
    """
    return torch.minimum(torch.maximum(u, -u_max), u_max), u.abs() > u_max
