"""From a scenario's :class:`~neurofuzzy.experiments.scenarios.Outcome` s to the rows of the results tables.

A row holds, for one controller of one scenario, the per-seed values of every metric of
:func:`neurofuzzy.sim.metrics.entry_metrics` (lists over the seeds, so nothing is lost), their
median and 95 % order-statistic interval of the median (:mod:`neurofuzzy.experiments.intervals`) under
``"summary"``, the seed count, the learning curve (median and interval per period) and,
for the adaptive controller, the theorem's quantities (:func:`theorem_row`).

:func:`long_horizon` reads the learning curves of a long run: the period from which
``max |e|`` stays inside the tolerance band and the period at which each adaptive variant
overtakes the no-learning ablation, over the seeds (median and range).

Shape symbols: ``S`` seeds, ``P`` periods, ``n`` joints.
"""
from __future__ import annotations

import math
from dataclasses import fields, replace

import torch

from ..sim import metrics as M
from ..sim.period_stats import MAXIMA, SUMS, PeriodStats
from .intervals import median_interval, median_interval_along

__all__ = ["METRICS", "median_interval", "row_of", "scenario_rows", "curve_summary", "long_horizon", "theorem_row",
           "coarsen", "ABLATION"]

#: (key, table header, number format) of the per-joint metrics, in table order.
METRICS = [
    ("rms_last_period", "RMS e, last period (rad)", ".2e"),
    ("max_abs_after_first", "max abs e after period 1 (rad)", ".2e"),
    ("rms_torque", "RMS torque, whole run (N m)", ".3g"),
    ("rms_torque_last_period", "RMS torque, last period (N m)", ".3g"),
    ("peak_torque", "peak torque (N m)", ".3g"),
]
#: Label prefix of the no-learning ablation (:func:`neurofuzzy.experiments.scenarios.paper_variants`).
ABLATION = "no learning"


def _intervals(values: torch.Tensor) -> list[dict]:
    """Per joint (or one) interval dicts of ``values: (S, n)`` or ``(S,)``."""
    if values.dim() == 1:
        return [median_interval(values).to_dict()]
    return [median_interval(values[:, j]).to_dict() for j in range(values.shape[1])]


def coarsen(stats: PeriodStats, k: int) -> PeriodStats:
    """Merge every ``k`` consecutive periods of ``stats`` into one (sums added, maxima taken; a last,
    shorter group is kept): the ``--quick`` run's fine periods back into trajectory periods."""
    P = stats.steps.shape[1]
    groups = [slice(a, min(P, a + k)) for a in range(0, P, k)]
    kw = {}
    for f in fields(PeriodStats):
        if f.name in SUMS or f.name in MAXIMA:
            v = getattr(stats, f.name)
            op = (lambda x: x.sum(1)) if f.name in SUMS else (lambda x: x.amax(1))
            kw[f.name] = torch.stack([op(v[:, g]) for g in groups], 1)
    return replace(stats, period=stats.period * k, first=stats.first // k, **kw)


def curve_summary(curve: torch.Tensor) -> dict:
    """Median and interval over the seeds of a per-period curve. Shape: ``(S, P, n)`` → lists ``(P, n)``."""
    med, lo, hi, cov = median_interval_along(curve.nan_to_num(math.inf), dim=0)
    return {"median": med.tolist(), "lo": lo.tolist(), "hi": hi.tolist(), "coverage": cov}


def theorem_row(stats: PeriodStats, cfg: dict) -> dict:
    """The theorem's quantities of an adaptive entry, per seed (lists) and as intervals.

    * ``dead_zone_fraction`` / ``dead_zone_fraction_last``: share of the law's steps (whole run
      / last period) inside the dead-zone ``Σ s_i² ≤ d0²`` (Sec. 4.2), where the law is frozen;
    * ``in_residual_set``: seeds whose error stayed in that set for the whole last period
      (every step of it inside the dead-zone), i.e. where the theorem says ``e`` ends;
    * ``theta_max``: the largest ``|θ_i|`` of the run over the joints, against ``radius + ε*``
      (the bound the projection (22)–(23) keeps: ``theta_within_bound`` seeds stay inside), and
      ``projection_fraction``: the share of the law's steps with the projection engaged on some joint.
    """
    steps = stats.law_steps.sum(1).clamp_min(1).to(torch.float64)
    bound = cfg["radius"] + cfg["eps_star"]
    theta = stats.theta_max.amax(1).amax(-1)  # (S,)
    per = {
        "dead_zone_fraction": M.dead_zone_fraction(stats), "dead_zone_fraction_last": M.dead_zone_fraction(stats, True),
        "theta_max": theta, "projection_fraction": stats.projecting.amax(-1).sum(1) / steps,
    }
    out = {k: v.tolist() for k, v in per.items()}
    out["summary"] = {k: _intervals(v)[0] for k, v in per.items()}
    last = stats.law_steps[:, -1]
    out["in_residual_set"] = int(((stats.dead_zone[:, -1] == last) & (last > 0)).sum())
    out["theta_bound"] = bound
    out["theta_within_bound"] = int((theta <= bound * (1 + 1e-9)).sum())
    out["d0"] = cfg["d0"]
    return out


def row_of(outcome, cfg: dict, periods_per_window: int = 1) -> dict:
    """The metrics row of one entry. ``periods_per_window``: windows merged into a period (a
    ``--quick`` run has finer windows for its curves)."""
    fine = outcome.stats
    stats = coarsen(fine, periods_per_window) if periods_per_window > 1 else fine
    per_seed = M.entry_metrics(stats, outcome.diverged, cfg["tolerance"])
    row = {k: v.tolist() for k, v in per_seed.items()}
    row["seeds"] = len(outcome.seeds)
    row["seed_list"] = list(outcome.seeds)
    row["diverged"] = outcome.diverged.tolist()
    row["diverged_fraction"] = float(outcome.diverged.to(torch.float64).mean())
    row["summary"] = {k: _intervals(v) for k, v in per_seed.items()}
    row["curve_window"] = fine.period
    row["curve"] = curve_summary(fine.rms_e())
    if int(stats.law_steps.sum()) > 0:
        row["theorem"] = theorem_row(stats, cfg)
    row.update({k: v for k, v in outcome.extra.items()})
    return row


def scenario_rows(runs: dict, cfg: dict, periods_per_window: int = 1) -> dict[str, dict]:
    """label → :func:`row_of` for every entry of a scenario (labels starting with ``_`` skipped)."""
    return {label: row_of(o, cfg, periods_per_window) for label, o in runs.items() if not label.startswith("_")}


def _range(values: torch.Tensor) -> dict:
    """Median, min, max and count of per-seed values (``nan`` or ``inf``: never, counted apart)."""
    values = values.nan_to_num(math.inf, posinf=math.inf)
    ok = torch.isfinite(values)
    iv = median_interval(values)
    return {"median": iv.median, "lo": iv.lo, "hi": iv.hi,
            "min": float(values[ok].min()) if ok.any() else math.inf,
            "max": float(values[ok].max()) if ok.any() else math.inf,
            "reached": int(ok.sum()), "seeds": values.numel()}


def long_horizon(runs: dict, tol: float, at=(10, 100)) -> dict[str, dict]:
    """For each adaptive entry with an ablation beside it (same seeds): periods to the band,
    the overtaking period, and the median RMS error at the periods ``at`` and at the end.

    Returns label → ``{"periods_to_band": range, "overtakes_ablation": range,
    "rms_at": {period: [interval per joint]}}`` (ranges from :func:`_range`; "periods" count
    whole periods before the condition holds for good, as :func:`neurofuzzy.sim.metrics.stays_from`).
    """
    ablation = next((o for label, o in runs.items() if label.startswith(ABLATION)), None)
    out = {}
    for label, o in runs.items():
        if label.startswith("_") or int(o.stats.law_steps.sum()) == 0:
            continue
        s = o.stats
        P = s.steps.shape[1]
        band = M.periods_to_band(s, tol)
        entry = {"periods_to_band": _range(torch.where(o.diverged, math.inf, band))}
        if ablation is not None and not label.startswith(ABLATION):
            over = M.overtaking_period(s.rms_e(), ablation.stats.rms_e())
            entry["overtakes_ablation"] = _range(torch.where(o.diverged, math.inf, over))
        rms = s.rms_e()
        entry["rms_at"] = {str(p): _intervals(rms[:, p - 1]) for p in (*at, P) if p <= P}
        out[label] = entry
    return out
