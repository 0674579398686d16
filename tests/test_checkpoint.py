"""Checkpoints: atomic writes, data-only loads (weights_only), one-line errors."""
import os

import pytest
import torch

from neurofuzzy.checkpoint import CHECKPOINT_NAME, FORMAT, CheckpointError, load_checkpoint, save_checkpoint
from neurofuzzy.errors import ConfigError


def payload(**extra):
    data = {"format": FORMAT, "version": "0.1.0", "config": {"seed": 0, "radius": float("inf")},
            "controller": {"w": torch.arange(6.0, dtype=torch.float64).reshape(2, 3)},
            "plant": {"q": torch.zeros(2, 2), "t": 0.25, "step": 250, "frozen": torch.zeros(2, dtype=torch.bool)},
            "rng": {"torch": torch.get_rng_state()}, "history": {"e": torch.ones(3, 2, 2)}, "done": False}
    data.update(extra)
    return data


class NotData:
    """Any class: pickling it would run code on load."""

    def __reduce__(self):
        return (os.getcwd, ())


def test_round_trip_from_file_and_run_dir(tmp_path):
    save_checkpoint(tmp_path / CHECKPOINT_NAME, payload())
    for where in (tmp_path, tmp_path / CHECKPOINT_NAME):
        data = load_checkpoint(where)
        assert torch.equal(data["controller"]["w"], payload()["controller"]["w"])
        assert data["plant"]["t"] == 0.25 and data["config"]["radius"] == float("inf")
    # It is data: torch's own safe loader reads it.
    assert torch.load(tmp_path / CHECKPOINT_NAME, weights_only=True)["plant"]["step"] == 250


def test_atomic_write_leaves_previous_checkpoint_when_the_write_fails(tmp_path, monkeypatch):
    path = tmp_path / CHECKPOINT_NAME
    save_checkpoint(path, payload(done=True))

    def broken_save(obj, f):
        f.write(b"partial")
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(torch, "save", broken_save)
    with pytest.raises(OSError):
        save_checkpoint(path, payload())
    monkeypatch.undo()
    assert load_checkpoint(path)["done"] is True
    assert sorted(p.name for p in tmp_path.iterdir()) == [CHECKPOINT_NAME]  # no temporary file left


def test_code_in_a_checkpoint_is_refused(tmp_path):
    path = tmp_path / CHECKPOINT_NAME
    torch.save(payload(config=NotData()), path)
    with pytest.raises(CheckpointError, match="weights_only"):
        load_checkpoint(path)


@pytest.mark.parametrize("content, match", [
    (None, "no checkpoint"),
    (b"not a zip file at all", "cannot read"),
    ("truncated", "cannot read"),
    ({"format": FORMAT}, "missing"),
    ("wrong-format", "format"),
    ([1, 2, 3], "not a neurofuzzy checkpoint"),
])
def test_bad_checkpoints_are_one_line_checkpoint_errors(tmp_path, content, match):
    path = tmp_path / CHECKPOINT_NAME
    if isinstance(content, bytes):
        path.write_bytes(content)
    elif content == "truncated":
        save_checkpoint(path, payload())
        path.write_bytes(path.read_bytes()[: path.stat().st_size // 2])
    elif content == "wrong-format":
        save_checkpoint(path, payload(format=FORMAT + 1))
    elif content is not None:
        torch.save(content, path)
    with pytest.raises(CheckpointError, match=match) as info:
        load_checkpoint(tmp_path)
    assert "\n" not in str(info.value)
    assert isinstance(info.value, ConfigError) and isinstance(info.value, ValueError)
