"""``save_model`` writes through the package's atomic writer: the ordinary file mode, no temporary left."""
import os
import stat

import torch

from neurofuzzy import load_model, save_model, tsk_from_data


def _model():
    x = torch.linspace(-1.0, 1.0, 40, dtype=torch.float64)[:, None]
    return tsk_from_data(x, x[:, 0] ** 2, num_labels=3)


def test_a_saved_model_gets_the_mode_of_any_new_file(tmp_path):
    old = os.umask(0o022)
    try:
        path = save_model(_model(), tmp_path / "m.pt")
    finally:
        os.umask(old)
    assert stat.S_IMODE(path.stat().st_mode) == 0o644


def test_saving_over_a_model_replaces_it_whole_and_leaves_no_temporary(tmp_path):
    first, second = _model(), _model()
    with torch.no_grad():
        for p in second.parameters():
            p.add_(1.0)
    save_model(first, tmp_path / "m.pt")
    save_model(second, tmp_path / "m.pt")
    x = torch.linspace(-1.0, 1.0, 7, dtype=torch.float64)[:, None]
    assert torch.equal(load_model(tmp_path / "m.pt")(x), second(x))
    assert sorted(p.name for p in tmp_path.iterdir()) == ["m.pt"]
