"""Strict JSON for results: ±inf kept apart from a missing value, NaN as ``null``."""
from __future__ import annotations

import math

import torch

__all__ = ["strict_json", "from_strict_json"]


def strict_json(x):
    """``x`` in strict JSON (``json.dumps(allow_nan=False)`` accepts it): ±inf as the strings
    ``"inf"`` / ``"-inf"``, NaN as ``None``. The infinities stay apart from a missing value: a
    diverged seed's cost and "never" are +inf. :func:`from_strict_json` reads them back."""
    if isinstance(x, float):
        if math.isfinite(x):
            return x
        return None if math.isnan(x) else ("inf" if x > 0 else "-inf")
    if isinstance(x, dict):
        return {str(k): strict_json(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [strict_json(v) for v in x]
    if isinstance(x, torch.Tensor):
        return strict_json(x.tolist())
    return x


def from_strict_json(x):
    """``x`` read from :func:`strict_json`'s output: ``"inf"`` / ``"-inf"`` back to ±inf."""
    if isinstance(x, str) and x in ("inf", "-inf"):
        return math.inf if x == "inf" else -math.inf
    if isinstance(x, dict):
        return {k: from_strict_json(v) for k, v in x.items()}
    if isinstance(x, list):
        return [from_strict_json(v) for v in x]
    return x
