"""The recorded history of a training run, streamed to disk in parts (bounded memory).

A run keeps in memory only the rows recorded since its last checkpoint. At every
checkpoint those rows are written as the next *part*,
``<run_dir>/history/part-<index:06d>.pt`` (a verified data file, see
:mod:`neurofuzzy.app.checkpoint`), *before* the checkpoint that counts it is written. So the
checkpoint names how many parts are committed; a part with a higher index is what a
killed run wrote after its last checkpoint, and a resume deletes it (it is recomputed,
bit for bit). Memory and the checkpoint's size therefore stay flat however long the run,
and the disk holds every recorded row.

A part is ``{"t": (T_p,), "e", "ed", "u": (T_p, B, n), "diag/<name>": (T_p, B)}``;
concatenated in index order they are the whole run's rows (:func:`read_history`).
"""
from __future__ import annotations

from pathlib import Path
from typing import Iterator

import torch

from .._files import remove_stale_temporaries
from .checkpoint import CheckpointError, load_checkpoint, read_data, write_data

__all__ = ["HISTORY_DIR", "part_path", "write_part", "read_part", "iter_parts", "read_history", "verify_parts",
           "discard_uncommitted"]

#: Folder of the history parts inside a run directory.
HISTORY_DIR = "history"


def part_path(run_dir, index: int) -> Path:
    return Path(run_dir) / HISTORY_DIR / f"part-{index:06d}.pt"


def write_part(run_dir, index: int, rows: dict[str, torch.Tensor]) -> Path:
    """Write part ``index`` (atomically; see :mod:`neurofuzzy._files`)."""
    path = part_path(run_dir, index)
    path.parent.mkdir(exist_ok=True)
    return write_data(path, rows)


def read_part(run_dir, index: int) -> dict[str, torch.Tensor]:
    """Part ``index``, verified (:func:`neurofuzzy.app.checkpoint.read_data`)."""
    path = part_path(run_dir, index)
    if not path.is_file():
        raise CheckpointError(f"history part {path} is missing (the checkpoint counts it)")
    part = read_data(path, "history part")
    if not isinstance(part, dict) or not isinstance(part.get("t"), torch.Tensor):
        raise CheckpointError(f"history part {path} is not a history part")
    return part


def iter_parts(run_dir, count: int) -> Iterator[dict[str, torch.Tensor]]:
    """Parts ``0..count-1``, each verified when it is read; one part in memory at a time."""
    for index in range(count):
        yield read_part(run_dir, index)


def verify_parts(run_dir, count: int, rows: int) -> None:
    """Read and verify every committed part; their rows must add up to ``rows``."""
    total = sum(int(part["t"].shape[0]) for part in iter_parts(run_dir, count))
    if total != rows:
        raise CheckpointError(f"history in {Path(run_dir) / HISTORY_DIR} holds {total} rows; the checkpoint "
                              f"counts {rows}")


def read_history(run_dir, count: int | None = None) -> dict[str, torch.Tensor]:
    """The whole run's rows, concatenated (memory ``O(T)``: for analysis, not for the run itself).

    ``count`` defaults to the parts the run's checkpoint counts.
    """
    if count is None:
        count = int(load_checkpoint(run_dir)["history"]["parts"])
    parts: dict[str, list[torch.Tensor]] = {}
    for part in iter_parts(run_dir, count):
        for key, v in part.items():
            parts.setdefault(key, []).append(v)
    return {key: torch.cat(v, 0) for key, v in parts.items()}


def discard_uncommitted(run_dir, count: int) -> None:
    """Delete parts ``≥ count`` and temporary files that a killed run left behind."""
    folder = Path(run_dir) / HISTORY_DIR
    if not folder.is_dir():
        return
    for p in folder.glob("part-*.pt"):
        try:
            index = int(p.stem.split("-", 1)[1])
        except ValueError:
            continue
        if index >= count:
            p.unlink()
    remove_stale_temporaries(folder, "part-*.pt")
