"""Per-period step statistics: what ``simulate(..., stats_period=P)`` accumulates from
every control step, whatever ``record_every`` is.

Control step ``k`` starts at ``t_k``; it belongs to the period of absolute index
``p = floor(t_k / P)`` (:func:`neurofuzzy.sim.metrics.period_index`: absolute time, so a run
chunked with ``t0 ≠ 0`` lands in the same periods as one call). Each statistic is a sum,
a count or a maximum over the steps of a period, so chunks of one run and shards of one
batch combine exactly (:meth:`PeriodStats.combine`, :meth:`PeriodStats.cat`); RMS values
and fractions are derived from them on demand.

A step counts for an element when the element is live at its start (not frozen by a
divergence; the step at which it diverges still counts). For every counted step:

- ``e = q − q_ref`` of the **true** state (not the measured one) and ``u`` the torque
  the plant **received** (after torque saturation);
- the adaptation law's quantities, on the steps where the law ran (an
  ``AdaptiveFuzzyController`` with ``adapt=True``, or such a member's rows of a
  ``ControllerBank``: ``LAW_ROWS``): the dead-zone test of Sec. 4.2
  (``Σ_i s_i² ≤ d0²``, one test for all joints: :func:`neurofuzzy.control.adaptation.in_dead_zone`),
  the projection of eqs. (22)–(23) (``d_M > 0``, per joint), the discrete projection
  rescale (per joint; ``neurofuzzy.control.controller``'s docstring) and ``|θ_i|`` per joint
  after the step (the norm whose bound ``radius + ε*`` the theorem's ``M_θ`` uses,
  ``θ_i = (θ_{c,i}, α_i, ω_i1, …, ω_in)``).

Sums are accumulated in float64 whatever the working dtype.

Shape symbols: ``B`` elements, ``P`` periods of the run (``first … first + P − 1``), ``n`` joints.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, fields, replace

import torch

from ..control.diagnostics import (
    JOINT_DIAGNOSTICS,
    LAW_DIAGNOSTICS,
    LAW_ROWS,
    STATS_ONLY,
)
from ..errors import ConfigError
from .metrics import rms_from_sums

__all__ = ["PeriodStats", "SUMS", "MAXIMA", "LAW_DIAGNOSTICS", "JOINT_DIAGNOSTICS", "LAW_ROWS", "STATS_ONLY",
           "check_period"]

#: Fields that add up over chunks and shards (counts and sums), and those that take the maximum.
SUMS = ("steps", "e_sq", "u_sq", "saturated", "law_steps", "dead_zone", "projecting", "rescaled")
MAXIMA = ("e_max", "u_peak", "theta_max")


def check_period(period) -> float | None:
    """``stats_period`` as a float (``None`` stays ``None``); ``ConfigError`` unless it is a
    finite positive number of seconds."""
    if period is None:
        return None
    ok = not isinstance(period, bool) and isinstance(period, (int, float)) and math.isfinite(period) and period > 0
    if not ok:
        raise ConfigError(f"stats_period must be None or a finite positive number of seconds, got {period!r}")
    return float(period)


@dataclass
class PeriodStats:
    """Statistics of every control step, per element and period (``SimulationResult.stats``).

    Shape:
        steps: ``(B, P)`` int64, counted steps (module docstring);
        e_sq, u_sq: ``(B, P, n)`` float64, ``Σ e²`` and ``Σ u²``;
        e_max, u_peak: ``(B, P, n)`` float64, ``max |e|`` and peak ``|u|`` (0 with no step);
        saturated: ``(B, P, n)`` int64, steps at which the commanded torque exceeded
        ``u_max`` (the plant got ``± u_max``);
        law_steps: ``(B, P)`` int64, steps at which the adaptation law ran;
        dead_zone: ``(B, P)`` int64, of those, steps inside the dead-zone;
        projecting: ``(B, P, n)`` int64, steps with ``d_M > 0`` on joint ``i`` (eqs. 22–23);
        rescaled: ``(B, P, n)`` int64, steps at which the discrete projection rescale shrank ``θ_i``;
        theta_max: ``(B, P, n)`` float64, ``max |θ_i|`` after the law's steps (0 where it never ran).

    ``period`` is the period length (s); ``first`` the absolute index of period 0 of the
    arrays, so column ``j`` is the period ``[(first + j) P, (first + j + 1) P)``.

    Examples:
        Two periods of 20 control steps each, for 2 robots of 2 joints:

        >>> robot = neurofuzzy.TwoLinkArm("paper", dtype=torch.float64)
        >>> pd = neurofuzzy.PDController(2, dtype=torch.float64)
        >>> q0 = torch.zeros(2, 2, dtype=torch.float64)
        >>> res = neurofuzzy.simulate(robot, pd, neurofuzzy.PaperTrajectory(dtype=torch.float64), q0,
        ...                           torch.zeros_like(q0), t_end=0.04, stats_period=0.02, engine="eager")
        >>> res.stats.steps.tolist(), res.stats.rms_e().shape
        ([[20, 20], [20, 20]], torch.Size([2, 2, 2]))
        >>> bool((res.stats.max_e() >= res.stats.whole_rms_e()).all())
        True
    """

    period: float
    first: int
    steps: torch.Tensor
    e_sq: torch.Tensor
    e_max: torch.Tensor
    u_sq: torch.Tensor
    u_peak: torch.Tensor
    saturated: torch.Tensor
    law_steps: torch.Tensor
    dead_zone: torch.Tensor
    projecting: torch.Tensor
    rescaled: torch.Tensor
    theta_max: torch.Tensor

    @classmethod
    def zeros(cls, period: float, first: int, B: int, P: int, n: int, device=None) -> "PeriodStats":
        """Empty statistics (every count, sum and maximum 0)."""
        f64, i64 = dict(dtype=torch.float64, device=device), dict(dtype=torch.int64, device=device)
        per_joint = {"e_sq", "e_max", "u_sq", "u_peak", "saturated", "projecting", "rescaled", "theta_max"}
        floats = {"e_sq", "e_max", "u_sq", "u_peak", "theta_max"}
        return cls(period, first, **{
            name: torch.zeros((B, P, n) if name in per_joint else (B, P), **(f64 if name in floats else i64))
            for name in SUMS + MAXIMA})

    @property
    def periods(self) -> torch.Tensor:
        """Absolute period indices of the columns: ``(P,)`` int64."""
        return torch.arange(self.first, self.first + self.steps.shape[1], device=self.steps.device)

    def add_step(self, col: int, live: torch.Tensor, e: torch.Tensor, u: torch.Tensor,
                 saturated: torch.Tensor | None = None, law: dict | None = None) -> None:
        """Add one control step (period column ``col``) for the ``live`` elements, in place.

        ``law``: the law's diagnostics of this step (``LAW_DIAGNOSTICS``, and ``LAW_ROWS`` where
        the law ran for some rows only), ``None`` when no law ran. (The numba kernels'
        ``add_step_stats`` is the same in compiled code.)

        Shape: ``live: (B,)`` bool; ``e, u: (B, n)``; ``saturated: (B, n)`` bool.
        """
        f64 = torch.float64
        lj = live[:, None]
        e64, u64 = e.to(f64), u.to(f64)
        zero = torch.zeros((), dtype=f64, device=e.device)
        self.steps[:, col] += live
        self.e_sq[:, col] += torch.where(lj, e64 * e64, zero)
        self.u_sq[:, col] += torch.where(lj, u64 * u64, zero)
        self.e_max[:, col] = torch.maximum(self.e_max[:, col], torch.where(lj, e64.abs(), zero))
        self.u_peak[:, col] = torch.maximum(self.u_peak[:, col], torch.where(lj, u64.abs(), zero))
        if saturated is not None:
            self.saturated[:, col] += lj & saturated
        if law is None or not all(k in law for k in LAW_DIAGNOSTICS):
            return
        ran = live & law[LAW_ROWS] if LAW_ROWS in law else live
        rj = ran[:, None]
        self.law_steps[:, col] += ran
        self.dead_zone[:, col] += ran & law["in_dead_zone"]
        self.projecting[:, col] += rj & law["projecting_joints"]
        self.rescaled[:, col] += rj & law["rescaled_joints"]
        self.theta_max[:, col] = torch.maximum(self.theta_max[:, col],
                                               torch.where(rj, law["theta_norms"].to(f64), zero))

    # ------------------------------------------------------------------ derived values
    def rms_e(self) -> torch.Tensor:
        """RMS of ``e`` per period. Shape: ``(B, P, n)`` (NaN for a period without steps)."""
        return rms_from_sums(self.e_sq, self.steps[..., None])

    def rms_u(self) -> torch.Tensor:
        """RMS of the applied torque per period. Shape: ``(B, P, n)``."""
        return rms_from_sums(self.u_sq, self.steps[..., None])

    def last_rms_e(self) -> torch.Tensor:
        """RMS of ``e`` over the last period of the run (column ``P − 1``). Shape: ``(B, n)``."""
        return self.rms_e()[:, -1]

    def last_rms_u(self) -> torch.Tensor:
        """RMS of the applied torque over the last period. Shape: ``(B, n)``."""
        return self.rms_u()[:, -1]

    def whole_rms_e(self) -> torch.Tensor:
        """RMS of ``e`` over every counted step of the run. Shape: ``(B, n)``."""
        return rms_from_sums(self.e_sq.sum(1), self.steps.sum(1)[:, None])

    def whole_rms_u(self) -> torch.Tensor:
        """RMS of the applied torque over the whole run. Shape: ``(B, n)``."""
        return rms_from_sums(self.u_sq.sum(1), self.steps.sum(1)[:, None])

    def peak_u(self) -> torch.Tensor:
        """Peak ``|u|`` over the whole run. Shape: ``(B, n)``."""
        return self.u_peak.amax(1)

    def max_e(self) -> torch.Tensor:
        """``max |e|`` over the whole run. Shape: ``(B, n)``."""
        return self.e_max.amax(1)

    def dead_zone_fraction(self) -> torch.Tensor:
        """Share of the law's steps inside the dead-zone, per period. Shape: ``(B, P)``
        float64 (NaN where the law did not run)."""
        return self.dead_zone / self.law_steps.to(torch.float64)

    # ------------------------------------------------------------------ combining
    def combine(self, later: "PeriodStats") -> "PeriodStats":
        """The statistics of this run followed by ``later`` (the next chunk, same elements):
        periods they share are merged (sums added, maxima taken), the others concatenated."""
        if later.period != self.period or later.steps.shape[0] != self.steps.shape[0]:
            raise ConfigError("chunks must have the same period and the same elements to combine")
        first = min(self.first, later.first)
        last = max(self.first + self.steps.shape[1], later.first + later.steps.shape[1])
        B, n = self.steps.shape[0], self.e_sq.shape[-1]
        out = PeriodStats.zeros(self.period, first, B, last - first, n, device=self.steps.device)
        for part in (self, later):
            cols = slice(part.first - first, part.first - first + part.steps.shape[1])
            for name in SUMS:
                getattr(out, name)[:, cols] += getattr(part, name)
            for name in MAXIMA:
                x = getattr(out, name)
                x[:, cols] = torch.maximum(x[:, cols], getattr(part, name))
        return out

    @staticmethod
    def cat(parts: list["PeriodStats"]) -> "PeriodStats":
        """Shards of one run (the same periods, different elements) as one, in element order."""
        first = parts[0]
        for p in parts[1:]:
            if p.period != first.period or p.first != first.first or p.steps.shape[1] != first.steps.shape[1]:
                raise ConfigError("shards of one run must cover the same periods")
        return replace(first, **{f.name: torch.cat([getattr(p, f.name) for p in parts], 0)
                                 for f in fields(PeriodStats) if f.name not in ("period", "first")})

    def rows(self, s: slice) -> "PeriodStats":
        """The elements ``s`` (a slice of the batch)."""
        return replace(self, **{f.name: getattr(self, f.name)[s]
                                for f in fields(PeriodStats) if f.name not in ("period", "first")})
