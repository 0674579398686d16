"""The tuner's one objective, the same for every controller, and the batched run that evaluates it.

For a trial (one parameter set) on ``R`` training robots, with every control step counted
(``record_every = 1``, in chunks of at most :data:`CHUNK_STEPS` steps so memory stays bounded)::

    E_r = RMS over the last period (or the whole run, if shorter) of e, mean over joints   (rad)
    U_r = RMS over the whole run of u, mean over joints                                    (N m)
    J_r = E_r + TORQUE_WEIGHT · U_r            for a robot that did not diverge
    J_r = DIVERGED_PENALTY                     for a robot that diverged
    J   = mean_r J_r  +  [peak > PEAK_LIMIT] · DIVERGED_PENALTY · (1 + log10(peak / PEAK_LIMIT))

``peak = max |u_i(t)|`` over every step, joint and robot of the trial. Lower is better. A
trial over the torque limit is penalised, not dropped, and the penalty grows with the
violation so that a sampler can still tell bad from worse.

Shape symbols: ``T`` trials, ``R`` robots, ``B = T·R`` elements (trial-major), ``n`` joints.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import torch

from ...errors import ConfigError
from ..scenarios import PERIOD, Setup, _tile_robot, build_setup, run, scenario_config

__all__ = ["TORQUE_WEIGHT", "PEAK_LIMIT", "DIVERGED_PENALTY", "CHUNK_STEPS", "TrialScores", "evaluate_batch",
           "objective_definition", "TUNING_SEED_MIN", "training_setup"]

#: Weight of the whole-run RMS torque (rad per N m): 1000 N m of RMS torque count as 1 mrad of error.
TORQUE_WEIGHT = 1e-6
#: Peak torque limit (N m, any joint, any step): about twice what computed torque with Sec. 6's gains
#: (k_p, k_v) = (100, 65) asks at t = 0 from q(0) on the training robots.
PEAK_LIMIT = 1e4
#: J of a diverged robot, and the scale of the peak-torque penalty (rad): far above any tracking error.
DIVERGED_PENALTY = 1.0
#: Control steps per simulate call (each call records every step of its chunk).
CHUNK_STEPS = 2000


def objective_definition() -> dict:
    """The objective's constants, as written into every study and preset."""
    return {"formula": "mean_r [E_r + w U_r, or P if robot r diverged] + [peak > U_max] P (1 + log10(peak/U_max))",
            "E": "last-period RMS tracking error, mean over joints (rad)",
            "U": "whole-run RMS torque, mean over joints (N m), every control step",
            "w": TORQUE_WEIGHT, "U_max": PEAK_LIMIT, "P": DIVERGED_PENALTY}


@dataclass
class TrialScores:
    """Per-trial results of one batch. Shape: every field ``(T,)``."""

    value: torch.Tensor  # J
    e_last: torch.Tensor  # mean over the trial's non-diverged robots of E_r (nan if all diverged)
    u_rms: torch.Tensor  # mean over the trial's non-diverged robots of U_r
    peak: torch.Tensor  # max |u| (N m)
    diverged: torch.Tensor  # robots of the trial that diverged (int)


def _scores(e_sq_last, n_last, u_sq, n_all, peak, diverged, T: int, R: int) -> TrialScores:
    """Combine per-element sums into the per-trial objective (see the module docstring).

    Shape: ``e_sq_last, u_sq: (B, n)``; ``peak, diverged: (B,)`` → :class:`TrialScores` of ``(T,)``."""
    E = (e_sq_last / n_last).sqrt().mean(-1).view(T, R)
    U = (u_sq / n_all).sqrt().mean(-1).view(T, R)
    div = diverged.view(T, R)
    per_robot = torch.where(div, torch.full_like(E, DIVERGED_PENALTY), E + TORQUE_WEIGHT * U)
    pk = peak.view(T, R).amax(-1)
    over = pk > PEAK_LIMIT
    value = per_robot.mean(-1) + torch.where(
        over, DIVERGED_PENALTY * (1 + torch.log10(pk.clamp_min(PEAK_LIMIT) / PEAK_LIMIT)), torch.zeros_like(pk))
    ok = (~div).to(E.dtype)
    count = ok.sum(-1)
    mean_ok = lambda x: torch.where(count > 0, (torch.where(div, 0.0, x) * ok).sum(-1) / count.clamp_min(1),  # noqa: E731
                                    torch.full_like(count, math.nan))
    return TrialScores(value, mean_ok(E), mean_ok(U), pk, div.sum(-1))


def evaluate_batch(setup: Setup, controller, trials: int, robots: int, *, engine: str = "auto",
                   progress=None) -> TrialScores:
    """Run ``controller`` (batch ``trials · robots``, trial-major) on the setup's robots for the
    setup's horizon (``setup.t_end``) in one batched run, and score every trial.

    The run is one simulation cut into chunks of :data:`CHUNK_STEPS` control steps (continued
    with ``resume_kwargs``, bit-identical to one call), each recording every control step.
    ``progress(done_steps, total_steps)`` is called after each chunk.
    """
    cfg = setup.cfg
    if cfg.record_every != 1:
        raise ConfigError("the objective needs every control step: the setup's record_every must be 1")
    B = trials * robots
    cp = cfg.control_period
    n_steps = math.floor(setup.t_end / cp + 1e-9)
    window = min(n_steps, round(PERIOD / cp))  # the last period's steps (the whole run if shorter)
    robot = _tile_robot(setup.robot, B)
    f64 = dict(dtype=torch.float64, device=setup.device)
    e_sq_last, u_sq = torch.zeros(B, setup.n, **f64), torch.zeros(B, setup.n, **f64)
    peak = torch.zeros(B, **f64)
    state, t, k, res = None, 0.0, 0, None
    while k < n_steps:
        steps = min(CHUNK_STEPS, n_steps - k)
        res = run(setup, controller, B=B, t0=t, t_end=t + steps * cp, state=state, robot=robot, engine=engine)
        got = res.u.shape[0]
        u, e = res.u.to(torch.float64), res.e.to(torch.float64)
        u_sq += u.square().sum(0)
        peak = torch.maximum(peak, u.abs().amax((0, 2)))
        first_last = max(0, n_steps - window - k)  # index in this chunk of the first step of the last period
        if first_last < got:
            e_sq_last += e[first_last:].square().sum(0)
        k += got
        t, state = res.t_final, res.resume_kwargs()
        if progress is not None:
            progress(k, n_steps)
    diverged = res.diverged if res is not None else torch.zeros(B, dtype=torch.bool)
    return _scores(e_sq_last, window, u_sq, n_steps, peak, diverged, trials, robots)


#: Training draws (robots, c_u(0), least-squares samples) use seeds from here up; 0–99 999 are the evaluation's.
TUNING_SEED_MIN = 100_000


def training_setup(robots: int = 8, periods: float = 4.0, seed: int = TUNING_SEED_MIN, dtype: str = "float64",
                   device: str = "cpu") -> Setup:
    """The training set: ``robots`` physical two-link arms with the Monte Carlo scenario's ±20 %
    inertial uncertainty (and its disturbance, q(0) and trajectory), drawn from ``seed`` (≥ 100 000);
    every step recorded; ``periods`` trajectory periods.

    The draws are those of :func:`~neurofuzzy.experiments.scenarios.build_setup` and
    :func:`~neurofuzzy.experiments.scenarios.build_fuzzy`: robots from a generator seeded ``seed + 1000``,
    least-squares samples and c_u(0) from one seeded ``seed``."""
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < TUNING_SEED_MIN:
        raise ConfigError(f"a tuning seed must be an int >= {TUNING_SEED_MIN} (0-99999 are the evaluation's), "
                          f"got {seed!r}")
    cfg = scenario_config("montecarlo", dict(batch=robots, periods=periods, seed=seed, dtype=dtype, device=device,
                                             record_every=1, engine="auto"))
    return build_setup(cfg)
