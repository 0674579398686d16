"""Checkpoints: atomic writes, a digest verified before unpickling, a format version, data-only loads."""
import json
import os

import pytest
import torch

from neurofuzzy.app.checkpoint import (CHECKPOINT_NAME, FORMAT, MAGIC, CheckpointError, load_checkpoint, read_data,
                                   save_checkpoint, write_data)
from neurofuzzy.errors import ConfigError


def payload(**extra):
    data = {"version": "0.1.0", "config": {"seed": 0, "radius": float("inf")},
            "controller": {"w": torch.arange(6.0, dtype=torch.float64).reshape(2, 3)},
            "plant": {"q": torch.zeros(2, 2), "t": 0.25, "step": 250, "frozen": torch.zeros(2, dtype=torch.bool)},
            "rng": {"torch": torch.get_rng_state()}, "history": {"parts": 1, "rows": 3}, "done": False,
            "run": {"id": "0" * 32, "last_part": None}}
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
    # The header is one JSON line after the magic; the rest is torch's own safe format.
    raw = (tmp_path / CHECKPOINT_NAME).read_bytes()
    assert raw.startswith(MAGIC)
    header_line, body = raw[len(MAGIC):].split(b"\n", 1)
    header = json.loads(header_line)
    assert header["format"] == FORMAT and header["bytes"] == len(body) and len(header["sha256"]) == 64


def test_flipped_bytes_in_the_middle_are_refused_before_unpickling(tmp_path, monkeypatch):
    """64 flipped bytes mid-file fail the SHA-256 check in one line, before torch.load sees anything."""
    path = tmp_path / CHECKPOINT_NAME
    save_checkpoint(path, payload(controller={"w": torch.arange(4096.0)}))
    raw = bytearray(path.read_bytes())
    mid = len(raw) // 2
    raw[mid:mid + 64] = bytes(b ^ 0xFF for b in raw[mid:mid + 64])
    path.write_bytes(bytes(raw))
    loads = []
    monkeypatch.setattr(torch, "load", lambda *a, **k: loads.append(1))
    with pytest.raises(CheckpointError, match="corrupt: the SHA-256 digest") as info:
        load_checkpoint(path)
    assert loads == [] and "\n" not in str(info.value)  # nothing was unpickled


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


def test_checkpoint_has_the_mode_of_every_other_file(tmp_path):
    """checkpoint.pt, written through a temporary file, gets the mode of every other file of the run (not
    mkstemp's 0600)."""
    save_checkpoint(tmp_path / CHECKPOINT_NAME, payload())
    (tmp_path / "config.json").write_text("{}")
    mode = lambda p: (tmp_path / p).stat().st_mode & 0o777  # noqa: E731
    assert mode(CHECKPOINT_NAME) == mode("config.json")


def test_code_in_a_checkpoint_is_refused(tmp_path):
    path = tmp_path / CHECKPOINT_NAME
    write_data(path, payload(config=NotData()))
    with pytest.raises(CheckpointError, match="weights_only"):
        load_checkpoint(path)


def _with_header(path, **changes):
    raw = path.read_bytes()
    header_line, body = raw[len(MAGIC):].split(b"\n", 1)
    header = {**json.loads(header_line), **changes}
    path.write_bytes(MAGIC + json.dumps(header).encode() + b"\n" + body)


@pytest.mark.parametrize("content, match", [
    (None, "no checkpoint"),
    (b"not a zip file at all", "not a neurofuzzy data file"),
    ("truncated", "truncated"),
    ("format-1", "format 1"),
    ("other-format", f"has format {FORMAT + 1}; this version reads format {FORMAT}"),
    ("bad-header", "header line is damaged"),
    ({"format": FORMAT}, "missing"),
    ([1, 2, 3], "not a neurofuzzy checkpoint"),
])
def test_bad_checkpoints_are_one_line_checkpoint_errors(tmp_path, content, match):
    path = tmp_path / CHECKPOINT_NAME
    if isinstance(content, bytes):
        path.write_bytes(content)
    elif content == "truncated":
        save_checkpoint(path, payload())
        path.write_bytes(path.read_bytes()[: path.stat().st_size // 2])
    elif content == "format-1":  # format 1: a plain torch.save without the data-file header
        torch.save(payload(format=1), path)
    elif content == "other-format":
        save_checkpoint(path, payload())
        _with_header(path, format=FORMAT + 1)
    elif content == "bad-header":
        path.write_bytes(MAGIC + b"{not json\n" + b"body")
    elif content is not None:
        write_data(path, content)
    with pytest.raises(CheckpointError, match=match) as info:
        load_checkpoint(tmp_path)
    assert "\n" not in str(info.value)
    assert isinstance(info.value, ConfigError) and isinstance(info.value, ValueError)


def test_read_data_names_what_it_reads(tmp_path):
    path = tmp_path / "part-000000.pt"
    path.write_bytes(b"junk")
    with pytest.raises(CheckpointError, match="history part"):
        read_data(path, "history part")
