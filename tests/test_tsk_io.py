"""TSK model files: written through the atomic writer, every stored tensor and the configuration checked on load."""
import os
import stat

import pytest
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


def _fitted(tmp_path):
    from neurofuzzy.fuzzy.tsk import fit_hybrid
    x = torch.linspace(0.3, 2.1, 40, dtype=torch.float64)[:, None]  # offset and scale away from 0 and 1
    m = tsk_from_data(x, x[:, 0] ** 2, num_labels=3, spread=True)
    fit_hybrid(m, x, x[:, 0] ** 2, epochs=2)
    return m, save_model(m, tmp_path / "m.pt")


def test_a_flipped_bit_in_any_stored_tensor_is_refused_by_name(tmp_path):
    """Every tensor of the state dict is covered by the file's digests: one flipped bit in its bytes
    makes load_model raise CheckpointError naming that tensor, instead of loading other predictions."""
    from neurofuzzy import CheckpointError
    m, path = _fitted(tmp_path)
    clean = path.read_bytes()
    for name, t in m.state_dict().items():
        raw = t.detach().contiguous().numpy().tobytes()
        at = clean.find(raw)
        assert at > 0 and clean.find(raw, at + 1) < 0, name
        for bit in (0, 8 * len(raw) - 1):
            bad = bytearray(clean)
            bad[at + bit // 8] ^= 1 << (bit % 8)
            (tmp_path / "bad.pt").write_bytes(bytes(bad))
            with pytest.raises(CheckpointError, match=f"tensor '{name}' does not match its digest"):
                load_model(tmp_path / "bad.pt")


def test_foreign_torch_files_are_refused_with_what_they_hold(tmp_path):
    """Another torch file (any format number, missing or extra keys, wrong types, a config that is not a
    TSKConfig) gives a CheckpointError that says so, never a KeyError or TypeError."""
    from neurofuzzy import CheckpointError
    cases = [{"format": 1, "batch": torch.zeros(2)}, [torch.zeros(1)], {"format": 2, "config": {}},
             {"format": 1, "config": {}, "state_dict": {}}, {"format": 1, "config": [], "state_dict": {}},
             {"format": 1, "config": {"d": 1}, "state_dict": {"x": 1}},
             {"format": 1, "config": {"d": 1, "batch_shape": [], "colour": 3}, "state_dict": {}}]
    for i, payload in enumerate(cases):
        torch.save(payload, tmp_path / f"f{i}.pt")
        with pytest.raises(CheckpointError, match="not a neurofuzzy TSK model|must be a dict|do not make a TSK"):
            load_model(tmp_path / f"f{i}.pt")
    with pytest.raises(CheckpointError, match="no model file"):
        load_model(tmp_path / "absent.pt")


def test_a_changed_configuration_is_refused(tmp_path):
    """The configuration is in the digest too: a file rewritten with another config is refused."""
    from neurofuzzy import CheckpointError
    m, path = _fitted(tmp_path)
    payload = torch.load(path, weights_only=True)
    payload["config"]["order"] = 0
    torch.save(payload, tmp_path / "c.pt")
    with pytest.raises(CheckpointError, match="configuration does not match its digest"):
        load_model(tmp_path / "c.pt")


def test_a_format_1_file_without_digests_still_loads(tmp_path):
    """Files written before the digests existed (format 1) load and predict as saved."""
    m, path = _fitted(tmp_path)
    payload = torch.load(path, weights_only=True)
    del payload["digests"]
    payload["format"] = 1
    torch.save(payload, tmp_path / "old.pt")
    x = torch.linspace(-1.0, 1.0, 9, dtype=torch.float64)[:, None]
    assert torch.equal(load_model(tmp_path / "old.pt")(x), m(x))
