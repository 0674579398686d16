"""Plain-NumPy plant of eq. (1) for ONE robot, written independently of ``robots.py``.

- ``two_link_terms``: paper notes §1 closed-form ``M, c, g`` (``"paper"`` and ``"physical"``).
- ``planar_terms``: n-link point-mass chain from the point masses' Jacobians:
  ``M = Σ_k m_k J_kᵀ J_k + diag(J)``, ``c = Σ_k m_k J_kᵀ (J̇_k q̇)``,
  ``g = Σ_k m_k g0 J_kᵀ ŷ``.
- ``paper_disturbance``, ``paper_reference`` (Sec. 6), ``STEPS`` (Euler, semi-implicit,
  RK4 with the torque held) and ``simulate_numpy`` (same timing as ``simulate``).

Shape: ``q, qd, u: (n,)``, ``M: (n, n)``; no batch.
"""
from __future__ import annotations

import math
from typing import Callable

import numpy as np


def two_link_terms(q, qd, p: dict, preset: str = "paper", g0: float = 9.81):
    """``(M, c, g)`` of the Sec. 6 arm; ``p`` has keys ``m1 m2 l1 l2 r1 r2 J1 J2``."""
    m1, m2, l1, l2, r1, r2, J1, J2 = (p[k] for k in ("m1", "m2", "l1", "l2", "r1", "r2", "J1", "J2"))
    q1, q2 = q
    qd1, qd2 = qd
    M = np.array([
        [(m1 + m2) * r1**2 + m2 * r2**2 + 2 * m2 * r1 * r2 * math.cos(q2) + J1,
         m2 * r2**2 + m2 * r1 * r2 * math.cos(q2)],
        [m2 * r2**2 + m2 * r1 * r2 * math.cos(q2), m2 * r2**2 + J2],
    ])
    c = np.array([-m2 * r1 * r2 * math.sin(q2) * (2 * qd1 * qd2 + qd2**2),
                  m2 * r1 * r2 * math.sin(q2) * qd1**2])
    if preset == "paper":
        g = np.array([(m1 + m2) * l1 * math.cos(q2) + m2 * l2 * math.cos(q1 + q2),
                      m2 * l2 * math.cos(q1 + q2)])
    elif preset == "physical":
        g = g0 * np.array([(m1 + m2) * r1 * math.cos(q1) + m2 * r2 * math.cos(q1 + q2),
                           m2 * r2 * math.cos(q1 + q2)])
    else:
        raise ValueError(f"unknown preset {preset!r}; choose 'paper' or 'physical'")
    return M, c, g


def planar_terms(q, qd, masses, lengths, armature, g0: float = 9.81):
    """``(M, c, g)`` of the planar point-mass chain via point-mass Jacobians."""
    q, qd = np.asarray(q, float), np.asarray(qd, float)
    n = len(q)
    M = np.diag(np.asarray(armature, float)).copy()
    c = np.zeros(n)
    g = np.zeros(n)
    for k in range(n):
        Jk = np.zeros((2, n))
        bias = np.zeros(2)  # J̇_k q̇
        for a in range(k + 1):
            phi = q[: a + 1].sum()
            phid = qd[: a + 1].sum()
            col = lengths[a] * np.array([-math.sin(phi), math.cos(phi)])
            Jk[:, : a + 1] += col[:, None]
            bias -= lengths[a] * phid**2 * np.array([math.cos(phi), math.sin(phi)])
        M += masses[k] * Jk.T @ Jk
        c += masses[k] * Jk.T @ bias
        g += masses[k] * g0 * Jk.T @ np.array([0.0, 1.0])
    return M, c, g


def paper_disturbance(q, qd, t):
    """Sec. 6: ``d1 = 2.0 sin q̇1 + 2.5 sin q̇2 + 0.5 sin t``, ``d2 = 5.0 sin q̇1 + 4.0 sin q̇2 + 0.4 sin t``."""
    return np.array([2.0 * math.sin(qd[0]) + 2.5 * math.sin(qd[1]) + 0.5 * math.sin(t),
                     5.0 * math.sin(qd[0]) + 4.0 * math.sin(qd[1]) + 0.4 * math.sin(t)])


def paper_reference(t):
    """Sec. 6 desired trajectory ``(q_d, q̇_d, q̈_d)`` at time ``t``."""
    a, w = math.pi / 12, 0.5 * math.pi
    b1, b2, w2 = 2.5 * math.pi / 12, 2.5 * math.pi / 24, 0.25 * math.pi
    q = np.array([a * math.sin(w * t), b1 * math.cos(w * t) + b2 * math.cos(w2 * t)])
    qd = np.array([a * w * math.cos(w * t), -b1 * w * math.sin(w * t) - b2 * w2 * math.sin(w2 * t)])
    qdd = np.array([-a * w * w * math.sin(w * t), -b1 * w * w * math.cos(w * t) - b2 * w2 * w2 * math.cos(w2 * t)])
    return q, qd, qdd


def make_dynamics(terms: Callable, disturbance: Callable | None = None):
    """``f(q, qd, u, t) = M⁻¹(u + d − c − g)`` from ``terms(q, qd) -> (M, c, g)``."""

    def dynamics(q, qd, u, t):
        M, c, g = terms(q, qd)
        d = disturbance(q, qd, t) if disturbance is not None else 0.0
        return np.linalg.solve(M, u + d - c - g)

    return dynamics


def euler_step(f, t, q, qd, u, dt):
    return q + dt * qd, qd + dt * f(q, qd, u, t)


def semi_implicit_step(f, t, q, qd, u, dt):
    qd1 = qd + dt * f(q, qd, u, t)
    return q + dt * qd1, qd1


def rk4_step(f, t, q, qd, u, dt):
    k1q, k1v = qd, f(q, qd, u, t)
    k2q, k2v = qd + dt / 2 * k1v, f(q + dt / 2 * k1q, qd + dt / 2 * k1v, u, t + dt / 2)
    k3q, k3v = qd + dt / 2 * k2v, f(q + dt / 2 * k2q, qd + dt / 2 * k2v, u, t + dt / 2)
    k4q, k4v = qd + dt * k3v, f(q + dt * k3q, qd + dt * k3v, u, t + dt)
    return (q + dt / 6 * (k1q + 2 * k2q + 2 * k3q + k4q),
            qd + dt / 6 * (k1v + 2 * k2v + 2 * k3v + k4v))


STEPS = {"euler": euler_step, "semi_implicit": semi_implicit_step, "rk4": rk4_step}


def simulate_numpy(dynamics: Callable, controller: Callable, reference: Callable, q0, qd0, *,
                   t_end: float, dt: float = 1e-3, control_period: float = 1e-3, t0: float = 0.0,
                   integrator: str = "rk4"):
    """Fixed-step loop: ``controller(t, q, qd, q_ref, qd_ref, qdd_ref) -> u`` every
    ``control_period``, held over ``control_period / dt`` plant steps.

    Returns ``(t (T,), q (T, n), qd (T, n), u (T, n), q_final, qd_final)``; row ``k`` is the
    state at the start of control step ``k``.
    """
    step = STEPS[integrator]
    n_sub = round(control_period / dt)
    n_steps = math.floor((t_end - t0) / control_period + 1e-9)
    q, qd = np.array(q0, float), np.array(qd0, float)
    ts, qs, qds, us = [], [], [], []
    t = t0
    for _ in range(n_steps):
        qr, qdr, qddr = reference(t)
        u = np.asarray(controller(t, q, qd, qr, qdr, qddr), float)
        ts.append(t), qs.append(q), qds.append(qd), us.append(u)
        q1, qd1 = q, qd
        for j in range(n_sub):
            q1, qd1 = step(dynamics, t + j * dt, q1, qd1, u, dt)
        q, qd = q1, qd1
        t += control_period
    return np.array(ts), np.array(qs), np.array(qds), np.array(us), q, qd
