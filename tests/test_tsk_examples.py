"""examples/tsk_quickstart.py and examples/controller_rules.py run and say what they should."""
import importlib.util
from pathlib import Path

import pytest

_EX = Path(__file__).resolve().parents[1] / "examples"


def _load(name):
    spec = importlib.util.spec_from_file_location(name, _EX / f"{name}.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_quickstart_fits_and_writes(tmp_path):
    pytest.importorskip("sklearn")
    r2 = _load("tsk_quickstart").run(tmp_path, epochs=10, verbose=False)
    assert r2 > 0.9
    assert {p.name for p in tmp_path.iterdir()} == {"memberships.png", "surface.png", "tsk.pt"}


def test_controller_rules_lists_the_most_learned_first():
    lines = _load("controller_rules").learned_rules(periods=0.05, top=4)
    assert len(lines) == 4 and all(line.startswith("R") and " THEN F1 = " in line for line in lines)
    learned = [float(line.rsplit("= ", 1)[1].rstrip(")")) for line in lines]
    assert learned == sorted(learned, reverse=True) and learned[0] > 0
