"""Desired trajectories ``q_d(t)`` with analytic ``q̇_d, q̈_d`` (Sec. 2, Sec. 6).

The controller's consequent part needs ``q̈_d`` (eq. 11) and the error state
``e_i = (q_i − q_id, q̇_i − q̇_id)``, so every trajectory returns a ``Reference``.

Trajectories are ``nn.Module``s; their parameters are buffers with optional leading
batch dims (one trajectory per robot). ``t`` may be a python float, a 0-dim tensor or
a tensor of shape ``(*,)`` that broadcasts against the batch dims; it is converted
to the trajectory's dtype.

Shape symbols: ``B`` batch of independent robots, ``n`` joints, ``K`` sinusoid
components per joint. A call returns ``q, qd, qdd: (*, n)`` with ``*`` the broadcast
of the batch dims and ``t.shape``.
"""
from __future__ import annotations

import math
from typing import NamedTuple

import torch
from torch import nn

from .._checks import check_floating, check_trailing
from ..errors import ConfigError, ShapeError


class Reference(NamedTuple):
    """Desired joint position, velocity and acceleration, each ``(*, n)``.

    Examples:
        >>> ref = neurofuzzy.Reference(q=torch.zeros(2), qd=torch.ones(2), qdd=torch.zeros(2))
        >>> ref._fields, ref.qd.tolist()
        (('q', 'qd', 'qdd'), [1.0, 1.0])
    """

    q: torch.Tensor
    qd: torch.Tensor
    qdd: torch.Tensor


def _param(name, value, factory) -> torch.Tensor:
    v = torch.as_tensor(value, **factory)
    check_floating(name, v)
    if not bool(torch.isfinite(v).all()):
        raise ConfigError(f"{name} must be finite")
    return v.clone()


def _time(t, like: torch.Tensor) -> torch.Tensor:
    """``t`` as a tensor of ``like``'s dtype/device (no copy when it already is)."""
    return torch.as_tensor(t, dtype=like.dtype, device=like.device)


def _term_sum(x: torch.Tensor, dim: int) -> torch.Tensor:
    """``Σ_k`` of ``x`` over its K terms along ``dim``, added in the order of k: one rounding per
    term, so the same bits for a vector of times as for each time alone, in either layout of
    :func:`_sinusoid`. For K = 2 (the paper's and every trajectory of the experiments) these are
    the bits of torch's ``sum`` over the terms (``tests/test_trajectories.py``), which costs more
    on a segment's times: :class:`SinusoidTrajectory` at 4096 times with K = 2 took 213 µs this way
    against 360 µs (float32), 289 against 949 µs (float64) on the 2-core AVX2 AMD EPYC."""
    acc = x.select(dim, 0)
    for k in range(1, x.shape[dim]):
        acc = acc + x.select(dim, k)
    return acc


def _sinusoid(amplitude, omega, phase, offset, t, dim: int) -> Reference:
    """``q_d = offset + Σ_k A_k sin(ω_k t + φ_k)``, ``q̇_d = Σ_k A_k ω_k cos(·)``,
    ``q̈_d = −Σ_k A_k ω_k² sin(·)`` of :class:`SinusoidTrajectory`, the K terms along ``dim`` of
    the broadcast of ``amplitude, omega, phase`` and ``t`` (``offset`` broadcasts against the
    sums). Every operation is elementwise but the sums over k, so any layout gives the same bits."""
    arg = omega * t + phase
    s, c = torch.sin(arg), torch.cos(arg)
    aw = amplitude * omega
    return Reference(offset + _term_sum(amplitude * s, dim), _term_sum(aw * c, dim), -_term_sum(aw * omega * s, dim))


class SinusoidTrajectory(nn.Module):
    """Sum of sinusoids per joint: ``q_d = offset + Σ_k A_k sin(ω_k t + φ_k)``,
    ``q̇_d = Σ_k A_k ω_k cos(·)``, ``q̈_d = −Σ_k A_k ω_k² sin(·)``.

    Args:
        amplitude, omega: ``(*, n, K)``.
        phase: broadcastable to ``(*, n, K)``, default 0.
        offset: broadcastable to ``(*, n)``, default 0.

    Shape: ``t: ()`` or ``(*,)`` -> ``Reference`` of ``(*, n)``.

    Examples:
        One joint, ``q_d = sin(π t)``:

        >>> traj = neurofuzzy.SinusoidTrajectory(torch.ones(1, 1), torch.full((1, 1), torch.pi), dtype=torch.float64)
        >>> ref = traj(torch.tensor(0.5, dtype=torch.float64))
        >>> round(ref.q.item(), 6), abs(ref.qd.item()) < 1e-6, round(ref.qdd.item(), 4)  # q̈_d = -π²
        (1.0, True, -9.8696)
    """

    def __init__(self, amplitude, omega, phase=0.0, offset=0.0, *, device=None, dtype=None):
        super().__init__()
        factory = dict(device=device, dtype=dtype if dtype is not None else torch.get_default_dtype())
        amplitude = _param("amplitude", amplitude, factory)
        if amplitude.dim() < 2:
            raise ShapeError(f"amplitude must have shape (*, n, K), got {tuple(amplitude.shape)}")
        omega, phase = _param("omega", omega, factory), _param("phase", phase, factory)
        offset = _param("offset", offset, factory)
        try:
            shape = torch.broadcast_shapes(amplitude.shape, omega.shape, phase.shape)
            torch.broadcast_shapes(shape[:-1], offset.shape)
        except RuntimeError as exc:
            raise ShapeError(
                f"amplitude/omega/phase must broadcast to (*, n, K) and offset to (*, n); got "
                f"{tuple(amplitude.shape)}, {tuple(omega.shape)}, {tuple(phase.shape)}, {tuple(offset.shape)}"
            ) from exc
        self.n = shape[-2]
        self.register_buffer("amplitude", amplitude.expand(shape).clone())  # (*, n, K)
        self.register_buffer("omega", omega.expand(shape).clone())  # (*, n, K)
        self.register_buffer("phase", phase.expand(shape).clone())  # (*, n, K)
        self.register_buffer("offset", offset.expand(shape[:-1]).clone())  # (*, n)

    def forward(self, t) -> Reference:
        t = _time(t, self.amplitude)[..., None, None]  # (*, 1, 1)
        return _sinusoid(self.amplitude, self.omega, self.phase, self.offset, t, -1)  # terms along (*, n, K)

    def tabulate(self, t) -> torch.Tensor:
        """``q_d, q̇_d, q̈_d`` at each of the times ``t: (S,)`` as one C-contiguous table
        ``(S, 3, n)`` (rows ``q_d, q̇_d, q̈_d``), for a trajectory without batch dims: the bits
        of ``torch.stack(self(t), 1)``. It computes with the times along the last dim,
        ``(n, K, S)``, where torch's elementwise loops run over the times (in ``forward``'s
        ``(S, n, K)`` the innermost loop of every broadcast product runs over the K terms). The
        numba engine's per-segment reference table (its cost: ``benchmarks/overhead_split.py``)."""
        if self.amplitude.dim() != 2:
            raise ShapeError(f"tabulate needs a trajectory without batch dims, got batch_shape "
                             f"{tuple(self.amplitude.shape[:-2])}")
        t = _time(t, self.amplitude)
        if t.dim() != 1:
            raise ShapeError(f"t must have shape (S,), got {tuple(t.shape)}")
        ref = _sinusoid(self.amplitude[..., None], self.omega[..., None], self.phase[..., None], self.offset[:, None],
                        t, 1)  # (n, S) each
        return torch.stack(ref).permute(2, 0, 1).contiguous()

    def extra_repr(self) -> str:
        return f"n={self.n}, K={self.amplitude.shape[-1]}, batch_shape={tuple(self.amplitude.shape[:-2])}"


class PaperTrajectory(SinusoidTrajectory):
    """Desired trajectory of Sec. 6 (period 8 s):

    ``q1d = (π/12) sin(0.5πt)``, ``q2d = (2.5π/12) cos(0.5πt) + (2.5π/24) cos(0.25πt)``
    (the second line is printed garbled as ``I_i(t)``; paper notes §1). Written as sinusoids
    with phase ``π/2`` for the cosines.

    Shape: ``t: ()`` or ``(*,)`` -> ``Reference`` of ``(*, 2)``.

    Examples:
        >>> traj = neurofuzzy.PaperTrajectory(dtype=torch.float64)
        >>> ref = traj(torch.tensor([0.0, traj.period], dtype=torch.float64))  # two times: (2, n)
        >>> ref.q.shape, traj.period, torch.allclose(ref.q[0], ref.q[1])
        (torch.Size([2, 2]), 8.0, True)
        >>> round(ref.q[0, 1].item(), 4)  # 2.5π/12 + 2.5π/24
        0.9817
    """

    period = 8.0

    def __init__(self, *, device=None, dtype=None):
        pi = math.pi
        super().__init__(
            amplitude=[[pi / 12, 0.0], [2.5 * pi / 12, 2.5 * pi / 24]],
            omega=[[0.5 * pi, 0.25 * pi], [0.5 * pi, 0.25 * pi]],
            phase=[[0.0, 0.0], [pi / 2, pi / 2]],
            device=device, dtype=dtype,
        )


class QuinticTrajectory(nn.Module):
    """Rest-to-rest quintic from ``q_start`` to ``q_end`` over ``[t_start, t_start + duration]``,
    held constant before and after:
    ``q_d = q_0 + Δ (10 s³ − 15 s⁴ + 6 s⁵)``, ``s = clamp((t − t_start)/T, 0, 1)``,
    with zero velocity and acceleration at both ends.

    Args:
        q_start, q_end: ``(*, n)``.
        t_start, duration: python floats or tensors broadcastable to the batch dims ``(*,)``;
            ``duration > 0``.

    Shape: ``t: ()`` or ``(*,)`` -> ``Reference`` of ``(*, n)``.

    Examples:
        >>> traj = neurofuzzy.QuinticTrajectory(torch.zeros(2), torch.ones(2), duration=2.0, dtype=torch.float64)
        >>> mid, after = traj(torch.tensor(1.0)), traj(torch.tensor(3.0))
        >>> mid.q.tolist(), mid.qd.tolist()  # half way, at the peak velocity 15/8 Δ/T
        ([0.5, 0.5], [0.9375, 0.9375])
        >>> after.q.tolist(), after.qd.tolist()
        ([1.0, 1.0], [0.0, 0.0])
    """

    def __init__(self, q_start, q_end, t_start=0.0, duration=1.0, *, device=None, dtype=None):
        super().__init__()
        factory = dict(device=device, dtype=dtype if dtype is not None else torch.get_default_dtype())
        q_start, q_end = _param("q_start", q_start, factory), _param("q_end", q_end, factory)
        if q_start.dim() < 1:
            raise ShapeError(f"q_start must have shape (*, n), got {tuple(q_start.shape)}")
        check_trailing("q_end", q_end, (q_start.shape[-1],), "(*, n)")
        t_start, duration = _param("t_start", t_start, factory), _param("duration", duration, factory)
        if not bool((duration > 0).all()):
            raise ConfigError(f"duration must be positive, got {duration.tolist()}")
        shape = torch.broadcast_shapes(q_start.shape, q_end.shape)
        self.n = shape[-1]
        self.register_buffer("q_start", q_start.expand(shape).clone())  # (*, n)
        self.register_buffer("delta", (q_end - q_start).expand(shape).clone())  # (*, n)
        self.register_buffer("t_start", t_start)  # (*,)
        self.register_buffer("duration", duration)  # (*,)

    def forward(self, t) -> Reference:
        t = _time(t, self.q_start)
        T = self.duration[..., None]  # (*, 1)
        s = ((t - self.t_start)[..., None] / T).clamp(0.0, 1.0)  # (*, 1)
        s2 = s * s
        pos = s2 * s * (10 - 15 * s + 6 * s2)
        vel = s2 * (30 - 60 * s + 30 * s2) / T
        acc = s * (60 - 180 * s + 120 * s2) / (T * T)
        return Reference(self.q_start + self.delta * pos, self.delta * vel, self.delta * acc)

    def extra_repr(self) -> str:
        return f"n={self.n}, batch_shape={tuple(self.q_start.shape[:-1])}"


TRAJECTORIES: dict[str, type[nn.Module]] = {
    "paper": PaperTrajectory,
    "sinusoid": SinusoidTrajectory,
    "quintic": QuinticTrajectory,
}
