"""Plain-NumPy reference of the adaptive fuzzy controller for ONE robot.

Written from the equations with explicit loops, independent of the torch
code path, so tests can check the batched torch controller against it
(float64, 1e-9 over 1000 steps). It covers the four paper labels, grid
rules, normalised or raw firing, eq. (12) and the law (21)–(25) with the
discrete projection of :mod:`neurofuzzy.control.controller`.
"""
from __future__ import annotations

import itertools
import math

import numpy as np

__all__ = ["NumpyFuzzyController"]


def _labels(r: float) -> list[float]:
    """NB, NS, PS, PB of Sec. 6."""
    return [
        1.0 / (1.0 + math.exp(5.0 * (r + 1.0))),
        math.exp(-((r + 0.6) ** 2)),
        math.exp(-((r - 0.6) ** 2)),
        1.0 / (1.0 + math.exp(-5.0 * (r - 1.0))),
    ]


class NumpyFuzzyController:
    """One controller: ``theta_c (n, m)``, ``alpha (n, m)``, ``omega (n, n, m)``, ``C (n, n)``."""

    def __init__(self, theta_c, alpha, omega, C, P, r_inv, gains, *, d0, radius, eps_star, symmetric, normalize=True):
        self.theta_c = np.array(theta_c, dtype=float)
        self.alpha = np.array(alpha, dtype=float)
        self.omega = np.array(omega, dtype=float)
        self.C = np.array(C, dtype=float)
        self.P = np.array(P, dtype=float)  # (n, 2, 2)
        self.r_inv = np.array(r_inv, dtype=float)  # (n, 2 + n)
        self.kp, self.kv = float(gains[0]), float(gains[1])
        self.d0, self.radius, self.eps_star = float(d0), float(radius), float(eps_star)
        self.symmetric, self.normalize = bool(symmetric), bool(normalize)
        self.n = self.C.shape[0]

    def firing(self, x) -> np.ndarray:
        """ĝ over the grid, rule j ↔ labels (l_1..l_d), l_1 most significant."""
        mu = [_labels(float(v)) for v in x]
        g = np.array([math.prod(mu[k][l] for k, l in enumerate(idx)) for idx in itertools.product(range(4), repeat=len(x))])
        return g / g.sum() if self.normalize else g

    def torque(self, q, qd, qr, qdr, qddr):
        n = self.n
        g = self.firing(np.concatenate([q, qd]))
        ft = np.sqrt(np.clip(g * (1.0 - g), 0.0, None))
        e = np.stack([q - qr, qd - qdr], axis=-1)  # (n, 2)
        h = qddr - self.kp * e[:, 0] - self.kv * e[:, 1]
        F = np.array([self.theta_c[i] @ g - self.alpha[i] @ ft for i in range(n)])
        D = np.array([[self.omega[i, k] @ g + self.C[i, k] for k in range(n)] for i in range(n)])
        return np.linalg.solve(D, F + h), g, ft, e

    def adapt(self, q, qd, qr, qdr, qddr, u, dt):
        n = self.n
        _, g, ft, e = self.torque(q, qd, qr, qdr, qddr)
        s = np.array([self.P[i, 1] @ e[i] for i in range(n)])
        w = np.stack([-g, ft] + [g * u[k] for k in range(n)])  # (K, m)
        theta = np.concatenate([self.theta_c[:, None], self.alpha[:, None], self.omega], axis=1)  # (n, K, m)
        td = np.zeros_like(theta)
        if float(s @ s) > self.d0**2:
            for i in range(n):
                td[i] = self.r_inv[i][:, None] * w * s[i]
                norm = np.linalg.norm(theta[i])
                inner = float(np.sum(theta[i] * td[i]))
                if inner > 0 and norm > self.radius:
                    d_m = min(1.0, (norm - self.radius) / self.eps_star)
                    td[i] = td[i] - d_m * theta[i] * inner / norm**2
            if self.symmetric:
                om = td[:, 2:].copy()
                for i in range(n):
                    for k in range(n):
                        td[i, 2 + k] = 0.5 * (om[i, k] + om[k, i])
        new = theta + dt * td
        scales = []
        for i in range(n):
            cap = max(np.linalg.norm(theta[i]), self.radius + self.eps_star)
            nn_ = np.linalg.norm(new[i])
            scales.append(cap / nn_ if nn_ > cap else 1.0)
        for i in range(n):
            new[i, :2] *= scales[i]
            new[i, 2:] *= min(scales) if self.symmetric else scales[i]
        self.theta_c, self.alpha, self.omega = new[:, 0].copy(), new[:, 1].copy(), new[:, 2:].copy()
