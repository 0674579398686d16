"""Membership labels from data: evenly spaced for the grid, from clusters for cluster rules.

Every family gets its labels from centres ``c`` and a half-distance ``s``, the
offset from the centre at which the label should be about ½:

| family | parameters from ``(c, s)`` |
|---|---|
| ``gaussian``, ``partition_bell`` | ``σ = s / sqrt(ln 2)`` |
| ``generalized_bell`` | ``a = s``, ``b = 2`` (Jang's ANFIS) |
| ``triangular`` | ``s_l = s_r = 2 s`` |
| ``trapezoidal``, ``pi`` | ``h = s/2``, ``s_l = s_r = s`` |
| ``s``, ``z`` | ``w = s`` |

The grid places ``L`` labels evenly over the data range of each input, ``s``
half the spacing (neighbours cross at ½). Cluster rules place one label per
cluster, ``s = 1.18 ×`` the cluster's standard deviation along that input
(where a Gaussian of that deviation is ½).

Shape symbols: ``N`` samples, ``d`` inputs, ``L`` labels, ``R`` rules, ``B`` models.
"""
from __future__ import annotations

import math
from typing import Sequence

import torch

from ...errors import ConfigError
from .. import membership as M
from .clustering import CLUSTERINGS

__all__ = ["DATA_FAMILIES", "make_family", "grid_labels", "cluster_labels"]

_HALF = math.sqrt(2.0 * math.log(2.0))  # Gaussian of unit deviation is ½ at this offset


def _kwargs(name: str, s: torch.Tensor) -> dict:
    if name in ("gaussian", "partition_bell"):
        return {"widths": s / math.sqrt(math.log(2.0))}
    if name == "generalized_bell":
        return {"widths": s, "shapes": 2.0}
    if name == "triangular":
        return {"left": 2 * s, "right": 2 * s}
    if name in ("trapezoidal", "pi"):
        return {"core": 0.5 * s, "left": s, "right": s}
    return {"widths": s}  # s, z


DATA_FAMILIES = ("gaussian", "partition_bell", "generalized_bell", "triangular", "trapezoidal", "pi", "s", "z")


def make_family(name: str, d: int, centres: torch.Tensor, s: torch.Tensor, *, batch_shape: Sequence[int] = (),
                dtype=None, device=None):
    """The family ``name`` with labels from centres and half-distances (table above).

    Shape:
        centres, s: ``(d, L)`` or ``(*batch_shape, d, L)``.
    """
    if name not in DATA_FAMILIES:
        raise ConfigError(f"membership for a data-initialised model must be one of {DATA_FAMILIES}, got {name!r}"
                          " (build other labels by hand and pass them to neurofuzzy.fuzzy.tsk.Antecedent)")
    return M.MEMBERSHIPS[name](d, centres, **_kwargs(name, s), batch_shape=batch_shape, validate=False,
                               dtype=dtype, device=device)


def grid_labels(x: torch.Tensor, num_labels: int) -> tuple[torch.Tensor, torch.Tensor]:
    """Evenly spaced centres over each input's range and half their spacing.

    Shape:
        x: ``(N, d)`` -> centres, s: ``(d, L)``.
    """
    if num_labels < 1:
        raise ConfigError(f"num_labels must be >= 1, got {num_labels}")
    lo, hi = x.amin(0), x.amax(0)  # (d,)
    span = (hi - lo).clamp_min(torch.finfo(x.dtype).eps)
    t = torch.linspace(0.0, 1.0, num_labels, dtype=x.dtype, device=x.device) if num_labels > 1 else \
        torch.full((1,), 0.5, dtype=x.dtype, device=x.device)
    centres = lo.unsqueeze(-1) + span.unsqueeze(-1) * t  # (d, L)
    s = (span / (2 * max(num_labels - 1, 1))).unsqueeze(-1).expand_as(centres)
    return centres, s.clone()


def cluster_labels(x: torch.Tensor, num_rules: int, *, batch_shape: Sequence[int] = (), method: str = "kmeans",
                   seed: int = 0) -> tuple[torch.Tensor, torch.Tensor]:
    """One label per cluster per input, from k-means (``"kmeans"``) or fuzzy c-means (``"fcm"``).

    Shape:
        x: ``(N, d)`` -> centres, s: ``(*batch_shape, d, R)``.
    """
    try:
        algo = CLUSTERINGS[method]
    except KeyError:
        raise ConfigError(f"cluster method must be one of {sorted(CLUSTERINGS)}, got {method!r}") from None
    cl = algo(x, num_rules, batch_shape=batch_shape, seed=seed)
    return cl.centres.transpose(-1, -2).contiguous(), (_HALF * cl.spreads).transpose(-1, -2).contiguous()
