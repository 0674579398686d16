"""MATLAB .fis interchange: our models read back exactly, agree with fuzzylite's reader, and load its files.

The independent reader is fuzzylite: its C++ command line (Debian/Ubuntu package ``fuzzylite``) imports
and exports the .fis format, and pyfuzzylite (the ``fis`` extra) evaluates what it converts; pyfuzzylite
itself reads and writes only its own FLL format. Those tests skip where either is missing.
"""
import re
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest
import torch

from neurofuzzy import ConfigError
from neurofuzzy.fuzzy.membership import Sigmoid
from neurofuzzy.fuzzy.tsk import TSKConfig, build_tsk, fit_adam, fit_hybrid, load_model, rmse, save_model, tsk_from_data
from neurofuzzy.fuzzy.tsk.fis import load_fis, save_fis

D64 = torch.float64
CASES = [{"membership": "gaussian"}, {"membership": "generalized_bell", "tnorm": "min"},
         {"membership": "triangular", "num_labels": 3}, {"membership": "trapezoidal", "order": 0},
         {"membership": "gaussian", "rules": "cluster", "num_rules": 5},
         {"membership": "generalized_bell", "rules": "list", "num_labels": 3, "rule_table": [[0, 1, 2], [2, -1, 0]]},
         {"membership": "sigmoid"}]


def _data(seed, n=120, d=3):
    g = torch.Generator().manual_seed(seed)
    x = 3.0 * torch.rand(n, d, generator=g, dtype=D64) + 1.0  # offsets and scales away from 0 and 1
    return x, torch.stack([torch.sin(x).sum(1), x[:, 0] * x[:, 1]], 1)


def _sigmoid_model(x, y):
    """A grid of two sigmoid labels per input (one opening left, one right) on standardised inputs: built from
    a config as placeholders and given its labels by hand (no data initialisation makes sigmoids)."""
    m = build_tsk(TSKConfig(d=x.shape[1], o=y.shape[1], num_labels=2, membership="sigmoid"),
                  x_offset=x.mean(0), x_scale=x.std(0), y_offset=y.mean(0), y_scale=y.std(0))
    labels = Sigmoid(x.shape[1], centres=[-0.5, 0.5], slopes=[-3.0, 4.0], dtype=D64)
    m.antecedent.membership.load_state_dict(labels.state_dict())
    return m


def _fitted(kw, seed):
    x, y = _data(seed)
    m = _sigmoid_model(x, y) if kw.get("membership") == "sigmoid" else tsk_from_data(x, y, **kw)
    fit_hybrid(m, x, y, epochs=3)
    return m, x


def assert_close_where_fired(a, b, model, x, tol):
    """``a`` and ``b`` agree to ``tol`` on the samples of ``x`` where some rule of ``model`` fires (most of them)."""
    fired = ~model.fire(x).no_rule
    assert int(fired.sum()) > len(x) // 2
    np.testing.assert_allclose(np.asarray(a)[fired.numpy()], np.asarray(b)[fired.numpy()], rtol=tol, atol=tol)


@pytest.mark.parametrize("seed", [0, 1])
@pytest.mark.parametrize("kw", CASES, ids=lambda kw: "-".join(str(v) for v in kw.values()))
def test_a_saved_model_reads_back_with_the_same_outputs(tmp_path, kw, seed):
    """save_fis then load_fis: every family, t-norm, order and rule base gives the model's outputs to 1e-12
    wherever a rule fires (the standardisation folded into labels and consequents)."""
    m, x = _fitted(kw, seed)
    back = load_fis(save_fis(m, tmp_path / "m.fis"))
    assert back.num_rules == m.num_rules and back.config.rules == "list"
    with torch.no_grad():
        assert_close_where_fired(back(x), m(x), m, x, 1e-12)


def _fuzzylite():
    fl = pytest.importorskip("fuzzylite", reason="pyfuzzylite (the 'fis' extra) is not installed")
    exe = shutil.which("fuzzylite")
    if exe is None:
        pytest.skip("the fuzzylite command line (the FIS reader and writer) is not installed")
    return fl, exe


def _convert(exe, src: Path, dst: Path, fmt_in: str, fmt_out: str) -> Path:
    subprocess.run([exe, "-i", str(src), "-if", fmt_in, "-o", str(dst), "-of", fmt_out, "-decimals", "17"],
                   check=True, capture_output=True, timeout=600)
    return dst


def _evaluate(engine, x: np.ndarray) -> np.ndarray:
    engine.input_values = x
    engine.process()
    return np.asarray(engine.output_values, dtype=np.float64).reshape(len(x), -1)


@pytest.mark.parametrize("kw", CASES, ids=lambda kw: "-".join(str(v) for v in kw.values()))
def test_fuzzylite_reads_our_files_to_the_same_outputs(tmp_path, kw):
    """Our .fis, imported by fuzzylite's FIS reader and evaluated by pyfuzzylite, agrees with the model to
    1e-9 on random inputs (where a rule fires: fuzzylite answers NaN elsewhere)."""
    fl, exe = _fuzzylite()
    m, x = _fitted(kw, 3)
    fll = _convert(exe, save_fis(m, tmp_path / "m.fis"), tmp_path / "m.fll", "fis", "fll")
    xr = (3.0 * torch.rand(300, 3, generator=torch.Generator().manual_seed(4), dtype=D64) + 1.0)
    theirs = _evaluate(fl.FllImporter().from_file(fll), xr.numpy())
    with torch.no_grad():
        assert_close_where_fired(theirs, m(xr).numpy(), m, xr, 1e-9)


# Not juggler: its nine output functions share one name, so its rules are ambiguous (fuzzylite's FIS
# writer and pyfuzzylite resolve the name to different functions).
EXAMPLES = ["fpeaks", "invkine1", "invkine2", "membrn1", "membrn2", "slbb", "slcp", "slcp1", "sugeno1", "tanksg"]


@pytest.mark.parametrize("name", EXAMPLES)
def test_fis_files_fuzzylite_writes_load_and_agree_with_it(tmp_path, name):
    """fuzzylite's Sugeno examples (MATLAB's demos, bell and Gaussian labels, linear and constant outputs),
    written as .fis by fuzzylite, load with load_fis and agree with pyfuzzylite's evaluation to 1e-9."""
    fl, exe = _fuzzylite()
    src = Path(fl.__file__).parent / "examples" / "takagi_sugeno" / "matlab" / f"{name}.fll"
    engine = fl.FllImporter().from_file(src)
    model = load_fis(_convert(exe, src, tmp_path / f"{name}.fis", "fll", "fis"))
    lo = np.array([v.minimum for v in engine.input_variables])
    hi = np.array([v.maximum for v in engine.input_variables])
    x = lo + (hi - lo) * np.random.default_rng(0).random((200, len(lo)))
    theirs = _evaluate(engine, x)
    with torch.no_grad():
        assert_close_where_fired(theirs, model.predict(x), model, torch.from_numpy(x), 1e-9)


def test_a_loaded_model_trains_saves_and_loads_like_any_other(tmp_path):
    """A model read from a .fis trains by hybrid learning and by Adam (the error falls) and round-trips
    through save_model / load_model."""
    m, x = _fitted({"membership": "generalized_bell"}, 5)
    x, y = _data(6)
    back = load_fis(save_fis(m, tmp_path / "m.fis"))
    with torch.no_grad():
        back.consequent.theta.zero_()
    before = rmse(back, x, y)
    fit_hybrid(back, x, y, epochs=5)
    after = rmse(back, x, y)
    assert bool((after < 0.5 * before).all())
    fit_adam(back, x, y, epochs=5, lr=0.01)
    again = load_model(save_model(back, tmp_path / "m.pt"))
    assert torch.equal(again(x), back(x))


def test_what_the_format_cannot_hold_is_refused_by_name(tmp_path):
    """The HTSK t-norm, the spread term, a batch of models and labels without a FIS type are refused on save;
    Mamdani systems, OR rules, rule weights, NOT, unknown or mixed types and degenerate shoulders on load."""
    x, y = _data(0)
    for kw, what in (({"tnorm": "geometric"}, "AND methods"), ({"spread": True}, "spread"),
                     ({"batch_shape": (2,)}, "batch_shape"), ({"membership": "pi"}, "labels")):
        with pytest.raises(ConfigError, match=what):
            save_fis(tsk_from_data(x, y, **kw), tmp_path / "x.fis")
    good = save_fis(tsk_from_data(x[:, :2], y[:, 0], num_labels=2), tmp_path / "g.fis").read_text()
    bad = {"Type='sugeno'": ("Type='mamdani'", "only Sugeno"), "1 1, 1 (1) : 1": ("1 1, 1 (1) : 2", "AND"),
           "1 2, 2 (1) : 1": ("1 2, 2 (0.5) : 1", "weight 1"), "2 1, 3 (1) : 1": ("-2 1, 3 (1) : 1", "NOT"),
           "'gaussmf'": ("'gauss2mf'", "membership type"), "MF1='L1':'gaussmf'": ("MF1='L1':'gbellmf'", "one "),
           "AndMethod='prod'": ("AndMethod='luka'", "AndMethod")}
    for old, (new, what) in bad.items():
        assert old in good, old
        (tmp_path / "b.fis").write_text(good.replace(old, new, 1))
        with pytest.raises(ConfigError, match=what):
            load_fis(tmp_path / "b.fis")
    tri = good.replace("'gaussmf'", "'trimf'")
    lines = [ln if not ln.startswith("MF") or "trimf" not in ln else ln.split(",[")[0] + ",[0 0 1]"
             for ln in tri.splitlines()]
    (tmp_path / "t.fis").write_text("\n".join(lines))
    with pytest.raises(ConfigError, match="degenerate"):
        load_fis(tmp_path / "t.fis")
    (tmp_path / "r.fis").write_text(good.replace("2 2, 4 (1) : 1", "3 2, 4 (1) : 1"))
    with pytest.raises(ConfigError, match="beyond an input's NumMFs"):
        load_fis(tmp_path / "r.fis")
    with pytest.raises(ConfigError, match="cannot read"):
        load_fis(tmp_path / "absent.fis")
    sig = save_fis(_sigmoid_model(x, y), tmp_path / "s.fis").read_text()
    (tmp_path / "z.fis").write_text(re.sub(r"'sigmf',\[\S+ ", "'sigmf',[0.0 ", sig, count=1))
    with pytest.raises(ConfigError, match="non-zero"):
        load_fis(tmp_path / "z.fis")
    with pytest.raises(ConfigError, match="membership for a data-initialised model"):
        tsk_from_data(x, y, membership="sigmoid")
