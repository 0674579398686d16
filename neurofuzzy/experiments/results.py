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
from .scenarios import PERIOD
from .tuning.objective import PEAK_LIMIT

__all__ = ["METRICS", "WHOLE_RUN_METRICS", "STEP_METRICS", "step_time", "per_seed_metrics", "perturbation_row",
           "relative_change", "UNSTABLE", "median_interval", "row_of",
           "scenario_rows", "curve_summary", "long_horizon", "theorem_row",
           "coarsen", "ABLATION"]

#: (key, table header, number format) of the per-joint metrics, in table order.
METRICS = [
    ("rms_last_period", "RMS e, last period (rad)", ".2e"),
    ("max_abs_after_first", "max abs e after period 1 (rad)", ".2e"),
    ("rms_torque", "RMS torque, whole run (N m)", ".3g"),
    ("rms_torque_last_period", "RMS torque, last period (N m)", ".3g"),
    ("peak_torque", "peak torque (N m)", ".3g"),
]
#: (key, table header, number format) of the whole-run metrics (:func:`neurofuzzy.sim.metrics.transient_metrics`
#: and the peak torque over the tuner's limit), in the order of the whole-run table.
WHOLE_RUN_METRICS = [
    ("rms_whole_run", "RMS e, whole run (rad)", ".2e"),
    ("rms_first_period", "RMS e, first period (rad)", ".2e"),
    ("rms_torque_after_first", "RMS torque after period 1 (N m)", ".3g"),
    ("peak_torque_over_limit", f"peak torque / U_max (U_max = {PEAK_LIMIT:g} N m)", ".3g"),
]
#: The same for a scenario whose plant changes during the run (the payload step).
STEP_METRICS = [
    ("peak_error_after_step", "max abs e from the payload step on (rad)", ".2e"),
    ("periods_to_reenter_band", "periods from the payload step until max abs e stays in the band", ".0f"),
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


def step_time(cfg: dict) -> float | None:
    """Time (s) of the scenario's payload step (``payload_time``, or half-way), None without one."""
    if cfg.get("payload_factor", 1.0) == 1.0:
        return None
    t = cfg.get("payload_time")
    return cfg["periods"] * PERIOD / 2 if t is None else float(t)


def per_seed_metrics(stats: PeriodStats, diverged: torch.Tensor, cfg: dict) -> dict[str, torch.Tensor]:
    """Every per-seed metric of an entry: :func:`~neurofuzzy.sim.metrics.entry_metrics`, the whole-run
    ones (:func:`~neurofuzzy.sim.metrics.transient_metrics`, the payload step's where there is one)
    and ``peak_torque_over_limit`` — the peak ``|u|`` over joints and steps over the tuner's limit
    :data:`~neurofuzzy.experiments.tuning.objective.PEAK_LIMIT` (above 1: the tuner would penalise
    it), shape ``(S,)``."""
    out = M.entry_metrics(stats, diverged, cfg["tolerance"])
    out.update(M.transient_metrics(stats, diverged, step_time(cfg), cfg["tolerance"]))
    out["peak_torque_over_limit"] = out["peak_torque"].amax(-1) / PEAK_LIMIT
    return out


def relative_change(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """``|b − a| / |a|`` elementwise: 0 where ``a == b`` (two ``+inf`` too), ``+inf`` where only one
    of them is finite or ``a = 0 ≠ b``; ``nan`` (not applicable) stays ``nan``."""
    d = ((b - a).abs() / a.abs()).nan_to_num(math.inf, posinf=math.inf)
    d = torch.where(a == b, torch.zeros_like(d), d)
    return torch.where(a.isnan() | b.isnan(), torch.full_like(d, math.nan), d)


#: A metric whose relative change under the perturbation is above this, on some seed, is not stable.
UNSTABLE = 0.01


def perturbation_row(base: dict[str, torch.Tensor], twin: dict[str, torch.Tensor], rel: float) -> dict:
    """How far each per-seed metric moved when θ(0) was perturbed by ``rel`` (relative):
    ``change`` — per seed, :func:`relative_change` (lists); ``max`` — the largest over the seeds
    (per joint); ``over`` — seeds whose change exceeds :data:`UNSTABLE` (1 %), per joint."""
    change = {k: relative_change(v, twin[k]) for k, v in base.items()}

    def per_joint(d, op):
        cols = [d] if d.dim() == 1 else [d[:, j] for j in range(d.shape[1])]
        return [op(c[~c.isnan()]) if bool((~c.isnan()).any()) else math.nan for c in cols]

    return {"rel": rel, "unstable_above": UNSTABLE, "change": {k: d.tolist() for k, d in change.items()},
            "max": {k: per_joint(d, lambda c: float(c.max())) for k, d in change.items()},
            "over": {k: per_joint(d, lambda c: int((c > UNSTABLE).sum())) for k, d in change.items()}}


def row_of(outcome, cfg: dict, periods_per_window: int = 1) -> dict:
    """The metrics row of one entry. ``periods_per_window``: windows merged into a period (a
    ``--quick`` run has finer windows for its curves)."""
    fine = outcome.stats

    def coarse(s):
        return coarsen(s, periods_per_window) if periods_per_window > 1 else s

    stats = coarse(fine)
    per_seed = per_seed_metrics(stats, outcome.diverged, cfg)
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
    twin = outcome.perturbed
    if twin is not None:
        row["perturbation"] = perturbation_row(per_seed, per_seed_metrics(coarse(twin.stats), twin.diverged, cfg),
                                               twin.extra["perturb"])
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
