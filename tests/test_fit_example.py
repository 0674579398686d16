"""examples/fit_function.py: gradient descent through the layers fits sin(x)cos(y)."""
import importlib.util
from pathlib import Path

_PATH = Path(__file__).resolve().parents[1] / "examples" / "fit_function.py"


def _load():
    spec = importlib.util.spec_from_file_location("fit_function", _PATH)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_fit_drops_mse_by_a_large_factor():
    # A zero predictor has MSE E[sin²x cos²y] = 1/4 over the square.
    final = _load().fit(steps=100, seed=0)
    assert final < 0.25 / 100
