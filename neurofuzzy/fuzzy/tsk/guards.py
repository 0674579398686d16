"""Guards instead of silence: rule-base memory before allocation, zero-firing samples after.

A grid of ``L`` labels on ``d`` inputs has ``L**d`` rules; at ``d = 20, L = 3``
its consequents alone would need terabytes. :func:`check_rule_memory` refuses
such a rule base *before* anything is allocated, with one message that gives
the rule count, the bytes and the way out (one rule per cluster).

Zero firing: where every rule's matching degree is 0 (or below the dtype's
smallest normal number) a normalised TSK output and its gradient are silently
0. :func:`warn_zero_firing` turns the count into a :class:`ZeroFiringWarning`.
"""
from __future__ import annotations

import math
import warnings
from typing import Sequence

import torch

from ...errors import RuleBaseTooLargeError, ZeroFiringWarning

__all__ = ["DEFAULT_MAX_BYTES", "RuleBaseTooLargeError", "ZeroFiringWarning", "check_rule_memory",
           "warn_zero_firing"]

#: Default limit of :func:`check_rule_memory`: 2 GiB.
DEFAULT_MAX_BYTES = 2 * 1024 ** 3


def check_rule_memory(num_rules: int, per_rule: int, batch_shape: Sequence[int] = (), dtype=None, *,
                      what: str = "rule base", max_bytes: int | None = None) -> int:
    """Raise :class:`RuleBaseTooLargeError` unless ``num_rules × per_rule`` numbers fit the limit.

    Args:
        num_rules: ``R``; per_rule: numbers stored per rule (and per batch element).
        batch_shape: independent models; dtype: element type (default: torch's default).
        what: what is being allocated, for the message.
        max_bytes: the limit (default :data:`DEFAULT_MAX_BYTES`).

    Returns:
        the number of bytes that will be allocated.
    """
    limit = DEFAULT_MAX_BYTES if max_bytes is None else int(max_bytes)
    itemsize = (dtype if dtype is not None else torch.get_default_dtype()).itemsize
    nbytes = int(num_rules) * int(per_rule) * math.prod(batch_shape) * itemsize
    if nbytes > limit:
        raise RuleBaseTooLargeError(
            f"{what}: {num_rules} rules need {nbytes} bytes ({nbytes / 2**30:.3g} GiB), above the limit of "
            f"{limit} bytes ({limit / 2**30:.3g} GiB); a grid grows as L**d, so use one rule per cluster "
            f"(rules='cluster', neurofuzzy.fuzzy.tsk.ClusterRules) or fewer labels, or raise max_bytes")
    return nbytes


def warn_zero_firing(count: int, total: int, dtype: torch.dtype, stacklevel: int = 3) -> None:
    """Warn that ``count`` of ``total`` samples fire no rule (total firing ``<= finfo(dtype).tiny``)."""
    if count:
        warnings.warn(
            f"{count} of {total} samples fire no rule (total firing <= {torch.finfo(dtype).tiny:.3g} in "
            f"{dtype}): their normalised output and gradient are 0; use firing='log' (or 'auto'), wider "
            f"labels, or cluster rules", ZeroFiringWarning, stacklevel=stacklevel)
