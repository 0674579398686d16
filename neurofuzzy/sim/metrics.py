"""Tracking metrics (no state; pure functions).

Two kinds: over a recording (``(T, B, n)`` rows: :func:`rms_per_period`, :func:`last_period_rms`),
and over the per-period statistics of every control step
(:class:`~neurofuzzy.sim.period_stats.PeriodStats`, ``simulate(..., stats_period=…)``), which the
evaluation uses: :func:`entry_metrics`, the long-horizon summaries :func:`periods_to_band` and
:func:`overtaking_period` (both :func:`stays_from`), and :func:`dead_zone_fraction`.

Shape symbols: ``T`` recorded samples, ``B`` batch elements, ``n`` joints, ``P`` periods.
"""
from __future__ import annotations

import math

import torch

__all__ = ["period_index", "rms_from_sums", "rms_per_period", "last_period_rms", "stays_from", "periods_to_band",
           "overtaking_period", "max_abs_after_first", "dead_zone_fraction", "entry_metrics", "rms_torque_after_first",
           "step_response", "transient_metrics"]


def period_index(t: torch.Tensor, period: float) -> torch.Tensor:
    """Absolute index ``floor(t / period)`` of the period holding time ``t`` (a step that
    starts at ``k · period`` up to float64 rounding belongs to period ``k``).

    Shape: ``t: (T,)`` float64 → ``(T,)`` int64.
    """
    return torch.floor(t / period + 1e-9).long()  # (T,)


def rms_from_sums(sq_sum: torch.Tensor, count: torch.Tensor) -> torch.Tensor:
    """``sqrt(Σ x² / N)``: the RMS of ``N`` samples from their sum of squares (NaN where ``N = 0``).

    Shape: ``sq_sum`` and ``count`` broadcast → their broadcast shape, float64.
    """
    return (sq_sum.to(torch.float64) / count.to(torch.float64)).sqrt()


def rms_per_period(x: torch.Tensor, t: torch.Tensor, period: float) -> torch.Tensor:
    """RMS of ``x`` over each complete period ``[kP, (k+1)P)``.

    Shape: ``x: (T, B, n)``, ``t: (T,)`` → ``(P, B, n)`` for the ``P`` periods that hold samples.
    """
    idx = period_index(t.to(torch.float64), period)
    idx = idx - idx.min()
    P = int(idx.max()) + 1
    sq = torch.zeros(P, *x.shape[1:], dtype=torch.float64, device=x.device)
    sq.index_add_(0, idx.to(x.device), x.to(torch.float64).square())
    count = torch.bincount(idx, minlength=P)  # (P,)
    return rms_from_sums(sq, count.view(P, *([1] * (x.dim() - 1))).to(x.device))


def last_period_rms(x: torch.Tensor, t: torch.Tensor, period: float) -> torch.Tensor:
    """RMS over the last ``period`` seconds of the recording. Shape: ``(T, B, n)`` → ``(B, n)``."""
    keep = t >= t[-1] - period + 1e-9
    return x[keep].to(torch.float64).square().mean(0).sqrt()


def stays_from(ok: torch.Tensor) -> torch.Tensor:
    """Periods before ``ok`` holds for good: the smallest ``k`` with ``ok[:, p]`` for every ``p ≥ k``;
    ``nan`` where the last period is not ``ok``.

    Shape: ``ok: (B, P)`` bool → ``(B,)`` float64.
    """
    P = ok.shape[-1]
    idx = torch.arange(P, device=ok.device).expand_as(ok)
    last_bad = torch.where(~ok, idx, torch.full_like(idx, -1)).amax(-1)  # (B,)
    k = (last_bad + 1).to(torch.float64)
    return torch.where(~ok[..., -1], torch.full_like(k, math.nan), k)


def periods_to_band(stats, tol: float) -> torch.Tensor:
    """Periods until ``max_j |e_j|`` stays at most ``tol`` (0: inside from the start; ``nan``: outside
    in the last period), from the statistics of every step. Shape: ``→ (B,)``."""
    return stays_from(stats.e_max.amax(-1) <= tol)


def overtaking_period(rms_a: torch.Tensor, rms_b: torch.Tensor) -> torch.Tensor:
    """Periods until ``a``'s RMS error per period stays below ``b``'s (mean square over the joints;
    ``nan``: ``a`` is not below ``b`` in the last period). Shape: ``(B, P, n)`` twice → ``(B,)``."""
    return stays_from(rms_a.square().mean(-1) < rms_b.square().mean(-1))


def max_abs_after_first(stats) -> torch.Tensor:
    """``max |e|`` after the first period (``nan`` for a run of one period). Shape: ``→ (B, n)``."""
    if stats.e_max.shape[1] < 2:
        return torch.full((stats.e_max.shape[0], stats.e_max.shape[2]), math.nan, dtype=torch.float64)
    return stats.e_max[:, 1:].amax(1)


def dead_zone_fraction(stats, last: bool = False) -> torch.Tensor:
    """Share of the law's steps inside the dead-zone, whole run or last period (``nan`` where the law
    did not run). Shape: ``→ (B,)``."""
    if last:
        return stats.dead_zone[:, -1] / stats.law_steps[:, -1].to(torch.float64)
    return stats.dead_zone.sum(1) / stats.law_steps.sum(1).to(torch.float64)


def entry_metrics(stats, diverged: torch.Tensor, tol: float) -> dict[str, torch.Tensor]:
    """Per-robot metrics of one table entry from the statistics of every step. A diverged
    robot's metrics are ``+inf`` (worse than any finite value); a band never entered is
    ``+inf`` periods.

    Keys: ``rms_last_period``, ``max_abs_after_first``, ``rms_torque`` (whole run),
    ``rms_torque_last_period``, ``peak_torque``: ``(B, n)``; ``periods_to_band``: ``(B,)``.
    """
    div = diverged.view(-1, 1)
    out = {"rms_last_period": stats.last_rms_e(), "max_abs_after_first": max_abs_after_first(stats),
           "rms_torque": stats.whole_rms_u(), "rms_torque_last_period": stats.last_rms_u(),
           "peak_torque": stats.peak_u()}
    out = {k: torch.where(div, torch.full_like(v, math.inf), v) for k, v in out.items()}
    band = periods_to_band(stats, tol).nan_to_num(math.inf)
    out["periods_to_band"] = torch.where(diverged, torch.full_like(band, math.inf), band)
    return out


def rms_torque_after_first(stats) -> torch.Tensor:
    """RMS torque over every step after the first period (``nan`` for a run of one period): the
    torque of the tracking, without the start-up transient. Shape: ``→ (B, n)``."""
    if stats.u_sq.shape[1] < 2:
        return torch.full(stats.u_sq.shape[::2], math.nan, dtype=torch.float64)
    return rms_from_sums(stats.u_sq[:, 1:].sum(1), stats.steps[:, 1:].sum(1)[:, None])


def step_response(stats, t_step: float, tol: float) -> dict[str, torch.Tensor]:
    """The response to a plant change at time ``t_step`` (s), from the period holding it on:
    ``peak_error_after_step`` — ``max |e|`` per joint from that period to the end; and
    ``periods_to_reenter_band`` — whole periods, counted from that period, before ``max_j |e_j|``
    stays at most ``tol`` for good (0: inside throughout; ``+inf``: outside in the last period).
    A change inside a period counts that whole period (its steps before the change too).

    Shape: ``→ (B, n)`` and ``(B,)``.
    """
    p = max(0, math.floor(t_step / stats.period + 1e-9) - stats.first)
    after = stats.e_max[:, p:]
    return {"peak_error_after_step": after.amax(1),
            "periods_to_reenter_band": stays_from(after.amax(-1) <= tol).nan_to_num(math.inf)}


def transient_metrics(stats, diverged: torch.Tensor, t_step: float | None = None,
                      tol: float = 0.05) -> dict[str, torch.Tensor]:
    """Per-robot metrics of the whole run, beside :func:`entry_metrics` (the same ``+inf`` for a
    diverged robot): ``rms_whole_run`` and ``rms_first_period`` of ``e``, and
    ``rms_torque_after_first`` (:func:`rms_torque_after_first`), ``(B, n)``; where the plant
    changes at ``t_step``, :func:`step_response` too.
    """
    out = {"rms_whole_run": stats.whole_rms_e(), "rms_first_period": stats.rms_e()[:, 0],
           "rms_torque_after_first": rms_torque_after_first(stats)}
    if t_step is not None:
        out.update(step_response(stats, t_step, tol))
    return {k: torch.where(diverged.view(-1, *([1] * (v.dim() - 1))), torch.full_like(v, math.inf), v)
            for k, v in out.items()}
