"""neurofuzzy.datasets: the Mackey-Glass series (both delay schemes), Jang's prediction task and sinc."""
import math

import numpy as np
import pytest

import neurofuzzy
from neurofuzzy.datasets import DELAY_SCHEMES, mackey_glass, mackey_glass_benchmark, sinc


@pytest.mark.parametrize("delay", DELAY_SCHEMES)
def test_before_the_delay_acts_the_series_is_the_linear_decay(delay):
    """With x(t < 0) = 0 the delayed term is 0 until t = tau - dt: x(t) = x0 exp(-0.1 t) there, to RK4's error."""
    s = mackey_glass(40, delay=delay)
    t = np.arange(17)
    assert s.shape == (41,) and s.dtype == np.float64
    assert np.max(np.abs(s[:17] - 1.2 * np.exp(-0.1 * t))) < 1e-9


def test_the_two_delay_schemes_are_different_series_of_one_bounded_equation():
    """Held (Jang's generator) and interpolated agree before the delay acts, then separate; both stay in the
    attractor's range (0, 1.5) and are deterministic."""
    held, interp = mackey_glass(1200), mackey_glass(1200, delay="interpolated")
    assert np.array_equal(held, mackey_glass(1200, delay="held"))
    assert np.array_equal(held[:17], interp[:17]) and np.max(np.abs(held[500:] - interp[500:])) > 0.1
    for s in (held, interp):
        assert 0.0 < s.min() and s.max() < 1.5


def test_jangs_task_is_the_series_at_his_lags():
    """Inputs x(t-18), x(t-12), x(t-6), x(t) and target x(t+6) for t = 118..1117, 500 training then 500 checking
    pairs: each target is the last input six rows later."""
    s = mackey_glass(1200)
    xtr, ytr, xck, yck = mackey_glass_benchmark()
    assert xtr.shape == xck.shape == (500, 4) and ytr.shape == yck.shape == (500,)
    assert np.array_equal(xtr[0], s[[100, 106, 112, 118]]) and ytr[0] == s[124] and yck[-1] == s[1123]
    assert np.array_equal(ytr[:-6], xtr[6:, 3])


def test_sinc_is_jangs_training_grid():
    """121 points on {-10, -8, ..., 10}², z = sin x sin y / (x y) with the limit 1 at 0."""
    X, z = sinc()
    assert X.shape == (121, 2) and set(X[:, 0]) == set(range(-10, 11, 2))
    i = int(np.flatnonzero((X == 0).all(1))[0])
    assert z[i] == 1.0
    j = int(np.flatnonzero((X == [2.0, -4.0]).all(1))[0])
    assert z[j] == pytest.approx(math.sin(2) * math.sin(-4) / (2 * -4), abs=1e-15)


def test_bad_settings_are_refused_with_what_is_allowed():
    """An unknown delay scheme, a step that does not divide 1 or tau, a negative length, an empty grid."""
    for kw in ({"delay": "linear"}, {"dt": 0.3}, {"tau": 17.05}, {"t_end": -1}):
        with pytest.raises(neurofuzzy.ConfigError, match="delay must be one of|dt must divide|t_end must be"):
            mackey_glass(**{"t_end": 10, **kw})
    with pytest.raises(neurofuzzy.ConfigError):
        sinc(0)
    assert neurofuzzy.datasets.sinc is sinc
