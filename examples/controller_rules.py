"""
Which rules did the adaptation law teach?
=========================================

Which of the paper controller's 256 rules did the adaptation law teach?

Runs the adaptive controller (Sec. 6 gains, LS initialisation) on the paper's arm and
trajectory for a few periods, then lists the rules whose consequents
``θ_c`` changed most, as readable text with their learned ``F`` and ``D``.

Run: ``python examples/controller_rules.py [--periods 2] [--top 10]`` (this page: ``--periods 1 --top 5``)
"""
from __future__ import annotations

import argparse

import torch

from neurofuzzy import AdaptiveFuzzyController, PaperTrajectory, TwoLinkArm, simulate
from neurofuzzy.fuzzy.tsk import controller_rules_as_text


def learned_rules(periods: float = 2.0, top: int = 10) -> list[str]:
    dt = torch.float64
    traj = PaperTrajectory(dtype=dt)
    ctrl = AdaptiveFuzzyController(2, batch_shape=(1,), rho=0.5, dtype=dt)
    ctrl.initialize_least_squares_(TwoLinkArm.paper_nominal(dtype=dt), traj, period=8.0)
    before = ctrl.implication.theta_c.detach().clone()
    q0 = torch.tensor([[-1.5, -1.2]], dtype=dt)  # (B, n) with B = 1
    simulate(TwoLinkArm.paper_true(dtype=dt), ctrl, traj, q0, torch.zeros_like(q0), t_end=8.0 * periods)
    return controller_rules_as_text(ctrl, before, index=(0,), top=top)


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.strip().split("\n")[0])
    ap.add_argument("--periods", type=float, default=2.0)
    ap.add_argument("--top", type=int, default=10)
    a = ap.parse_args()
    print("\n".join(learned_rules(a.periods, a.top)))
