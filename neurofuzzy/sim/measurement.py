"""The measurement model of ``simulate``: the state the controller sees.

At control step ``j`` (absolute index ``j = round(t_j / control_period)``) the sensors
give, per joint ``i``,

    q̃_i = Δ_i · floor((q_i + σ_q,i ξ_{2i}) / Δ_i + ½)     (Gaussian noise, then an encoder of step Δ_i;
    q̃̇_i = q̇_i + σ_q̇,i ξ_{2i+1}                            Δ_i = 0: no quantisation)

with ``ξ`` standard normal, and the controller (torque and adaptation law) receives the
measurement taken ``delay`` control periods earlier: ``y_j = (q̃, q̃̇)_{j − delay}``. The
plant, the divergence checks, the record (``q``, ``e``, …) and the per-period statistics
use the true state. Before ``delay`` steps of history exist, the robot is taken to have
rested at its initial state: ``y_j`` for ``j < j0 + delay`` is the measurement of
``x(t0)`` taken at step ``j − delay``. The last ``delay`` measurements are state of the
run (``SimulationResult.delay_line``), so a run resumed with ``resume_kwargs`` continues
exactly as one call.

Noise. ``ξ`` is a counter-based generator: a hash of the element's key, the absolute step
index and the channel (``q`` of joint i: channel ``i``; ``q̇``: ``n + i``), so the noise an
element sees does not depend on the engine, on the shards a sweep splits the batch into,
nor on the chunks a run is split into. Each element's key is drawn on the driver from one
seed (:meth:`Measurement.from_seed`) and travels with the element. Evaluation draws use
seeds 0–99 999, tuning draws 100 000 and above.

The generator: ``splitmix64`` (Steele, Lea & Flood, 2014) mixes ``key``, the step and the
channel into two 64-bit words, their top 53 bits make two uniforms, Box–Muller makes a
normal. It is one ``@njit`` function (:func:`neurofuzzy.sim.engines.noise.measure_robot`), called
by the numba kernels and, through ``measure_rows``, by the eager engine, compiled without
fast-math, so both compute the same bits.

Shape symbols: ``B`` elements, ``n`` joints, ``k`` the delay in control periods.
"""
from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
import torch

from ..errors import ConfigError, ShapeError
from .engines.jit import load

__all__ = ["Measurement"]

def _per_joint(name: str, v, n: int, what: str) -> torch.Tensor:
    x = torch.as_tensor(v, dtype=torch.float64).detach().cpu()
    if x.dim() == 0:
        x = x.expand(n)
    if x.shape != (n,):
        raise ShapeError(f"{name} must be a number or one per joint, shape (n,) = ({n},), got {tuple(x.shape)}")
    if not bool((torch.isfinite(x) & (x >= 0)).all()):
        raise ConfigError(f"{name} must be finite and ≥ 0 ({what}), got {x.tolist()}")
    return x.contiguous()


@dataclass(frozen=True)
class Measurement:
    """A measurement model for ``simulate(..., measurement=...)`` (module docstring).

    Build it with :meth:`from_seed`. ``q_sigma``, ``qd_sigma``, ``q_step`` are ``None``
    until :meth:`resolved` fixes them per joint.

    Shape: ``keys: (B,)`` int64, one noise key per element; ``q_sigma, qd_sigma, q_step: (n,)``
    float64 (rad, rad/s, rad).

    Examples:
        >>> import math
        >>> m = neurofuzzy.Measurement.from_seed(0, 3, q_sigma=1e-4, q_step=2 * math.pi / 4096, delay=1)
        >>> m.keys.shape, m.delay
        (torch.Size([3]), 1)
        >>> table = m.resolved(3, 2).sigma_table()  # rows σ_q, σ_q̇, Δ per joint
        >>> table.shape, table[0].tolist(), table[1].tolist()
        ((3, 2), [0.0001, 0.0001], [0.0, 0.0])
    """

    keys: torch.Tensor
    q_sigma: object = 0.0
    qd_sigma: object = 0.0
    q_step: object = 0.0
    delay: int = 0

    @classmethod
    def from_seed(cls, seed: int, B: int, *, q_sigma=0.0, qd_sigma=0.0, q_step=0.0, delay: int = 0) -> "Measurement":
        """``B`` element keys drawn from ``seed`` (NumPy's ``SeedSequence``), and the model.

        ``q_sigma``, ``qd_sigma``: standard deviations of the noise on ``q`` (rad) and ``q̇``
        (rad/s); ``q_step``: the encoder step (rad, 0 for none); each a number or one per
        joint. ``delay``: control periods between measuring and acting (an int ≥ 0)."""
        if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
            raise ConfigError(f"seed must be an int ≥ 0 (evaluation draws 0–99 999, tuning ≥ 100 000), "
                              f"got {seed!r}")
        if isinstance(B, bool) or not isinstance(B, (int, np.integer)) or B < 1:
            raise ConfigError(f"B must be a positive int, got {B!r}")
        keys = np.random.SeedSequence(int(seed)).generate_state(int(B), np.uint64).view(np.int64)
        return cls(torch.from_numpy(keys.copy()), q_sigma, qd_sigma, q_step, delay)

    def resolved(self, B: int, n: int) -> "Measurement":
        """The model checked for ``B`` elements of ``n`` joints, with per-joint ``(n,)``
        float64 settings; ``ConfigError`` / ``ShapeError`` saying what is wrong."""
        if isinstance(self.delay, bool) or not isinstance(self.delay, (int, np.integer)) or self.delay < 0:
            raise ConfigError(f"measurement delay must be an int ≥ 0 (control periods), got {self.delay!r}")
        keys = self.keys
        if not isinstance(keys, torch.Tensor) or keys.dtype != torch.int64 or keys.shape != (B,):
            got = f"{keys.dtype} {tuple(keys.shape)}" if isinstance(keys, torch.Tensor) else type(keys).__name__
            raise ShapeError(f"measurement keys must be an int64 tensor of shape (B,) = ({B},), got {got}; "
                             f"use Measurement.from_seed(seed, B, ...)")
        return replace(self, keys=keys.detach().cpu().contiguous(), delay=int(self.delay),
                       q_sigma=_per_joint("q_sigma", self.q_sigma, n, "a standard deviation in rad"),
                       qd_sigma=_per_joint("qd_sigma", self.qd_sigma, n, "a standard deviation in rad/s"),
                       q_step=_per_joint("q_step", self.q_step, n, "an encoder step in rad; 0 for none"))

    def rows(self, s: slice) -> "Measurement":
        """The model of the elements ``s`` (a slice of the batch): their keys."""
        return replace(self, keys=self.keys[s].clone())

    def sigma_table(self) -> np.ndarray:
        """``(3, n)`` float64: rows ``σ_q``, ``σ_q̇``, ``Δ`` (of a :meth:`resolved` model)."""
        return np.ascontiguousarray(torch.stack([self.q_sigma, self.qd_sigma, self.q_step]).numpy())

    def initial_delay_line(self, q0: torch.Tensor, qd0: torch.Tensor, step0: int) -> torch.Tensor:
        """The delay line of a fresh run starting at step ``step0``: the measurements of the
        initial state taken at steps ``step0 − delay … step0 − 1``.

        Shape: ``q0, qd0: (B, n)`` → ``(B, max(delay, 1), 2, n)`` in their dtype (CPU)."""
        B, n = q0.shape
        q, qd = q0.detach().cpu().contiguous().numpy(), qd0.detach().cpu().contiguous().numpy()
        lines = np.zeros((B, max(self.delay, 1), 2, n), q.dtype)
        out = np.empty((B, 2, n), q.dtype)
        sig, keys = self.sigma_table(), self.keys.numpy()
        for j in range(step0 - self.delay, step0):
            load("noise").measure_rows(q, qd, keys, j, sig, self.delay, lines, out)
        return torch.from_numpy(lines)
