"""Fixed-step integrators of the plant state ``x = (q, q̇)`` (eq. 2) under a
zero-order-hold torque ``u`` (held constant over the step).

Each integrator is ``step(dynamics, t, q, qd, u, dt) -> (q, qd)`` with
``dynamics(q, qd, u, t) -> q̈`` (e.g. ``robot.forward_dynamics``). No host syncs.

Shape: ``q, qd, u: (*, n)`` (``B`` robots, ``n`` joints); ``t`` a 0-dim tensor or
float; ``dt`` a python float.
"""
from __future__ import annotations

from typing import Callable

import torch

Dynamics = Callable[[torch.Tensor, torch.Tensor, torch.Tensor, object], torch.Tensor]


def euler(dynamics: Dynamics, t, q, qd, u, dt: float):
    """Explicit Euler: ``q⁺ = q + dt q̇``, ``q̇⁺ = q̇ + dt q̈(q, q̇)``.  First order."""
    qdd = dynamics(q, qd, u, t)
    return q + dt * qd, qd + dt * qdd


def semi_implicit(dynamics: Dynamics, t, q, qd, u, dt: float):
    """Semi-implicit (symplectic) Euler: ``q̇⁺ = q̇ + dt q̈(q, q̇)``, ``q⁺ = q + dt q̇⁺``."""
    qd_next = qd + dt * dynamics(q, qd, u, t)
    return q + dt * qd_next, qd_next


def rk4(dynamics: Dynamics, t, q, qd, u, dt: float):
    """Classical fourth-order Runge–Kutta on ``(q, q̇)`` with ``u`` held."""
    h = 0.5 * dt
    a1 = dynamics(q, qd, u, t)
    v2 = qd + h * a1
    a2 = dynamics(q + h * qd, v2, u, t + h)
    v3 = qd + h * a2
    a3 = dynamics(q + h * v2, v3, u, t + h)
    v4 = qd + dt * a3
    a4 = dynamics(q + dt * v3, v4, u, t + dt)
    q_next = q + (dt / 6) * (qd + 2 * v2 + 2 * v3 + v4)
    qd_next = qd + (dt / 6) * (a1 + 2 * a2 + 2 * a3 + a4)
    return q_next, qd_next


INTEGRATORS: dict[str, Callable] = {"euler": euler, "semi_implicit": semi_implicit, "rk4": rk4}
