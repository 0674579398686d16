"""Benchmark data sets of the neuro-fuzzy literature, generated (nothing is downloaded).

- :func:`mackey_glass`: the Mackey–Glass delay differential equation
  ``dx/dt = 0.2 x(t-τ) / (1 + x(t-τ)^10) - 0.1 x(t)`` integrated by RK4, with the two
  treatments of the delayed value used in the literature (``delay=``);
- :func:`mackey_glass_benchmark`: Jang's (1993) ANFIS prediction task on that series;
- :func:`sinc`: Jang's (1993) two-input ``sinc(x, y) = sin(x) sin(y) / (x y)`` example.

Arrays are NumPy ``float64``, so they feed :class:`neurofuzzy.TSKRegressor` and
:class:`neurofuzzy.fuzzy.tsk.TSK` alike.

References: J.-S. R. Jang, "ANFIS: adaptive-network-based fuzzy inference system",
IEEE Trans. SMC 23(3), 1993 (Example 1: sinc; Example 4: Mackey–Glass).

Shape symbols: ``N`` samples, ``d`` inputs, ``T`` time steps.
"""
from __future__ import annotations

import numpy as np

from .errors import ConfigError

__all__ = ["DELAY_SCHEMES", "mackey_glass", "mackey_glass_benchmark", "sinc"]

#: The two treatments of ``x(t - τ)`` inside an RK4 step (:func:`mackey_glass`).
DELAY_SCHEMES = ("held", "interpolated")


def _delayed(x: list, i: int, lag: int, delay: str) -> tuple[float, float, float]:
    """``x(t-τ)`` at the start, middle and end of step ``i`` (0 before the series starts)."""
    if delay == "held":
        v = x[i - lag + 1] if i >= lag else 0.0
        return v, v, v
    a = x[i - lag] if i >= lag else 0.0
    c = x[i - lag + 1] if i - lag + 1 >= 0 else 0.0
    return a, 0.5 * (a + c), c


def mackey_glass(t_end: int = 1200, *, tau: float = 17.0, dt: float = 0.1, x0: float = 1.2,
                 delay: str = "held") -> np.ndarray:
    """``x(t)`` at ``t = 0, 1, ..., t_end`` of the Mackey–Glass equation, ``x(t < 0) = 0``, RK4 of step ``dt``.

    ``delay`` names how ``x(t - τ)`` enters the four RK4 stages:

    - ``"held"`` (default): the scheme of Jang's own generator of the ANFIS benchmark
      series (his C program of 1992, ``dt = 0.1``): the delayed value comes from a ring
      of the last ``τ/dt`` computed values and is held over all four stages of a step;
      the ring holds ``x`` after each step, so the value read at step ``i`` is
      ``x_{i - τ/dt + 1}`` (0 while ``i < τ/dt``), an effective delay of ``τ - dt``.
      This is the series of Jang (1993) and of the many papers that reuse his data.
    - ``"interpolated"``: ``x(t - τ)`` at each stage's own time, linearly interpolated at
      the half step: a more accurate solution of the same equation, and a different
      chaotic series (the same model predicts it about half as well).

    Jang's benchmark setting is ``tau=17, dt=0.1, x0=1.2, delay="held"`` (the defaults).

    Shape:
        returns ``(t_end + 1,)`` float64.
    """
    if delay not in DELAY_SCHEMES:
        raise ConfigError(f"delay must be one of {DELAY_SCHEMES}, got {delay!r}")
    if not (dt > 0 and tau > 0) or abs(1 / dt - round(1 / dt)) > 1e-9 or abs(tau / dt - round(tau / dt)) > 1e-9:
        raise ConfigError(f"dt must divide 1 and tau (tau = k dt > 0), got tau={tau!r}, dt={dt!r}")
    if int(t_end) < 0:
        raise ConfigError(f"t_end must be >= 0, got {t_end!r}")
    lag, sub = int(round(tau / dt)), int(round(1 / dt))
    x = [float(x0)]

    def f(xt, xl):
        return 0.2 * xl / (1.0 + xl ** 10) - 0.1 * xt

    for i in range(int(t_end) * sub):
        a, b, c = _delayed(x, i, lag, delay)
        xt = x[i]
        k1 = f(xt, a)
        k2 = f(xt + 0.5 * dt * k1, b)
        k3 = f(xt + 0.5 * dt * k2, b)
        k4 = f(xt + dt * k3, c)
        x.append(xt + dt / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4))
    return np.asarray(x[::sub], dtype=np.float64)


def mackey_glass_benchmark(delay: str = "held") -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Jang's (1993) prediction task: ``x(t-18), x(t-12), x(t-6), x(t) → x(t+6)`` for ``t = 118 .. 1117``.

    The series is :func:`mackey_glass` (``t_end = 1200``, the given ``delay``); the first
    500 pairs train, the last 500 check. Returns ``(x_train, y_train, x_check, y_check)``.

    Shape:
        x: ``(500, 4)``; y: ``(500,)``.
    """
    s = mackey_glass(1200, delay=delay)
    t = np.arange(118, 1118)
    X = np.stack([s[t - 18], s[t - 12], s[t - 6], s[t]], 1)
    Y = s[t + 6]
    return X[:500], Y[:500], X[500:], Y[500:]


def sinc(n_per_axis: int = 11, *, low: float = -10.0, high: float = 10.0) -> tuple[np.ndarray, np.ndarray]:
    """Jang's (1993) Example 1: ``z = sin(x) sin(y) / (x y)`` (1 at 0) on an evenly spaced grid.

    The defaults are his training set: 121 pairs, ``x, y ∈ {-10, -8, ..., 10}``.
    Rows run over ``y`` fastest.

    Shape:
        returns X ``(n², 2)``, z ``(n²,)`` float64.
    """
    if int(n_per_axis) < 1 or not low < high:
        raise ConfigError(f"need n_per_axis >= 1 and low < high, got {n_per_axis!r}, {low!r}, {high!r}")
    g = np.linspace(low, high, int(n_per_axis))
    X = np.stack(np.meshgrid(g, g, indexing="ij"), -1).reshape(-1, 2)
    return X, np.sinc(X[:, 0] / np.pi) * np.sinc(X[:, 1] / np.pi)
