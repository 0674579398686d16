import math

import torch

from neurofuzzy.metrics import last_period_rms, max_abs_after, periods_to_band, rms, rms_per_period


def test_rms_of_a_sine_over_whole_periods_is_amplitude_over_sqrt2():
    t = torch.arange(0, 16, 1e-3, dtype=torch.float64)
    x = (0.3 * torch.sin(2 * math.pi * t / 8))[:, None, None].expand(-1, 2, 2)
    per = rms_per_period(x, t, 8.0)
    assert per.shape == (2, 2, 2)
    assert torch.allclose(per, torch.full_like(per, 0.3 / math.sqrt(2)), rtol=1e-6)
    assert torch.allclose(last_period_rms(x, t, 8.0), per[-1], rtol=1e-6)
    assert torch.allclose(rms(x), per[-1], rtol=1e-6)


def test_max_abs_after_ignores_the_transient():
    t = torch.arange(0, 10, 0.5, dtype=torch.float64)
    e = torch.zeros(len(t), 1, 1, dtype=torch.float64)
    e[0] = -5.0
    e[-1] = 0.2
    assert max_abs_after(e, t, 1.0).item() == 0.2


def test_periods_to_band():
    t = torch.arange(0, 40, 0.1, dtype=torch.float64)
    e = torch.zeros(len(t), 3, 2, dtype=torch.float64)
    e[t < 12.0, 0, 0] = 1.0  # leaves the band for good at t = 12 → inside from period 2 on
    e[:, 1, 1] = 1.0  # never inside
    k = periods_to_band(e, t, 8.0, 0.05)
    assert k[0] == 2 and math.isnan(k[1]) and k[2] == 0
