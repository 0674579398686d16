"""The names of the diagnostics an adaptive controller's ``adapt_`` returns.

They are part of the controller protocol (:mod:`neurofuzzy.sim.simulation`): the simulation
records them and :class:`~neurofuzzy.sim.period_stats.PeriodStats` sums them per period;
:class:`~neurofuzzy.control.baselines.ControllerBank` merges its members' ones.
"""
from __future__ import annotations

__all__ = ["LAW_DIAGNOSTICS", "JOINT_DIAGNOSTICS", "LAW_ROWS", "STATS_ONLY"]

#: The diagnostics an adaptation law's ``adapt_`` returns for these statistics:
#: ``in_dead_zone (B,)``, and per joint ``projecting_joints``, ``rescaled_joints`` (bool)
#: and ``theta_norms`` (``|θ_i|`` after the step), ``(B, n)``.
LAW_DIAGNOSTICS = ("in_dead_zone", "projecting_joints", "rescaled_joints", "theta_norms")
#: Those of them that are per joint: they feed the statistics and are not recorded as ``(T, B)`` diagnostics.
JOINT_DIAGNOSTICS = LAW_DIAGNOSTICS[1:]
#: Optional ``(B,)`` bool beside them: the rows a law ran for (a ``ControllerBank`` of adaptive and
#: other controllers; every row when absent). The law's statistics count those rows only.
LAW_ROWS = "law_rows"
#: The diagnostics that feed only the statistics (not recorded as ``(T, B)`` diagnostics).
STATS_ONLY = (*JOINT_DIAGNOSTICS, LAW_ROWS)
