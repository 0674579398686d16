"""Guards instead of silence: rule-base memory before allocation, zero-firing samples after.

A grid of ``L`` labels on ``d`` inputs has ``L**d`` rules; at ``d = 20, L = 3``
its consequents alone would need terabytes. :func:`check_rule_memory` refuses
such a rule base *before* anything is allocated, with one message that gives
the rule count, the bytes and the way out (one rule per cluster).
:func:`check_pass_memory` does the same for the tensors of one training pass
(the firing of ``N`` samples, the least-squares design matrix ``Φ`` of ``N × P``
and its normal equations ``ΦᵀΦ`` of ``P × P``, ``P = R (d + 1)`` for first-order
rules), which grow with the sample count and the square of the rule count long
after the parameters fit.

Zero firing: where every rule's matching degree is 0 (or below the dtype's
smallest normal number) a normalised TSK output and its gradient are silently
0. :func:`warn_zero_firing` turns the count into a :class:`ZeroFiringWarning`.

Parameters against samples: a model with more free parameters than training
samples (a 3**6 grid of first-order rules has 5,103 consequent coefficients) can
interpolate them and generalise poorly; :func:`warn_overparameterized` says so.
"""
from __future__ import annotations

import math
import warnings
from typing import Sequence

import torch

from ...errors import OverparameterizedWarning, RuleBaseTooLargeError, ZeroFiringWarning

__all__ = ["DEFAULT_MAX_BYTES", "OverparameterizedWarning", "RuleBaseTooLargeError", "ZeroFiringWarning",
           "check_pass_memory", "check_rule_memory", "warn_overparameterized", "warn_zero_firing"]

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


def check_pass_memory(sizes: dict, num_rules: int, *, what: str, advice: str, max_bytes: int | None = None) -> int:
    """Raise :class:`RuleBaseTooLargeError` unless every tensor of ``sizes`` fits the limit.

    Nothing is allocated here: the caller computes the sizes from the shapes it is
    about to create, and calls this first.

    Args:
        sizes: ``{description with its shape: bytes}`` of the tensors one pass creates.
        num_rules: ``R``, for the message; what: the pass (``"hybrid least squares"``).
        advice: the ways out, for the message.
        max_bytes: the limit per tensor (default :data:`DEFAULT_MAX_BYTES`).

    Returns:
        the largest of the sizes.
    """
    limit = DEFAULT_MAX_BYTES if max_bytes is None else int(max_bytes)
    over = {k: int(v) for k, v in sizes.items() if int(v) > limit}
    if over:
        listed = "; ".join(f"{k} needs {v} bytes ({v / 2**30:.3g} GiB)" for k, v in over.items())
        raise RuleBaseTooLargeError(
            f"{what} with {num_rules} rules: {listed}; above the limit of {limit} bytes ({limit / 2**30:.3g} GiB) "
            f"per tensor; nothing was allocated. {advice}, or raise max_bytes")
    return max((int(v) for v in sizes.values()), default=0)


def warn_zero_firing(count: int, total: int, dtype: torch.dtype, stacklevel: int = 3) -> None:
    """Warn that ``count`` of ``total`` samples fire no rule (total firing ``<= finfo(dtype).tiny``)."""
    if count:
        warnings.warn(
            f"{count} of {total} samples fire no rule (total firing <= {torch.finfo(dtype).tiny:.3g} in "
            f"{dtype}): their normalised output and gradient are 0; use firing='log' (or 'auto'), wider "
            f"labels, or cluster rules", ZeroFiringWarning, stacklevel=stacklevel)


def warn_overparameterized(num_params: int, n_samples: int, num_rules: int, stacklevel: int = 3) -> None:
    """Warn (:class:`OverparameterizedWarning`) when one model's ``num_params`` exceed the ``n_samples``."""
    if num_params > n_samples:
        warnings.warn(
            f"{num_params} parameters per model ({num_rules} rules) for {n_samples} training samples: the model "
            f"can interpolate the data and generalise poorly; use fewer rules (rules='cluster' with fewer rules, "
            f"or fewer labels), a larger ridge, or early stopping on a validation split (n_iter_no_change)",
            OverparameterizedWarning, stacklevel=stacklevel)
