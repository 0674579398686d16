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

**Run identity.** Every part's header line carries ``{"run": <run id>, "index": i, "prev":
<SHA-256 of part i-1's payload, null for part 0>}``, and the checkpoint holds the run id and the
digest of the last committed part (``ckpt["run"]``). :func:`verify_parts` walks that chain, so a
part of another run (even of the same config), two parts swapped or renamed, or another run's
checkpoint next to these parts is refused by name instead of mixing runs.
"""
from __future__ import annotations

from pathlib import Path
from typing import Iterator

import torch

from .._files import remove_stale_temporaries
from .checkpoint import CheckpointError, load_checkpoint, read_data_and_header, write_data

__all__ = ["HISTORY_DIR", "part_path", "write_part", "read_part", "iter_parts", "read_history", "verify_parts",
           "discard_uncommitted"]

#: Folder of the history parts inside a run directory.
HISTORY_DIR = "history"


def part_path(run_dir, index: int) -> Path:
    return Path(run_dir) / HISTORY_DIR / f"part-{index:06d}.pt"


def write_part(run_dir, index: int, rows: dict[str, torch.Tensor], *, run_id: str, prev: str | None) -> str:
    """Write part ``index`` of run ``run_id`` after the part whose digest is ``prev`` (atomically; see
    :mod:`neurofuzzy._files`); return its digest."""
    path = part_path(run_dir, index)
    path.parent.mkdir(exist_ok=True)
    return write_data(path, rows, meta={"run": run_id, "index": index, "prev": prev})


def _read_part(run_dir, index: int) -> tuple[dict[str, torch.Tensor], dict]:
    path = part_path(run_dir, index)
    if not path.is_file():
        raise CheckpointError(f"history part {path} is missing (the checkpoint counts it)")
    part, header = read_data_and_header(path, "history part")
    if not isinstance(part, dict) or not isinstance(part.get("t"), torch.Tensor):
        raise CheckpointError(f"history part {path} is not a history part")
    if header.get("index") != index:
        raise CheckpointError(f"history part {path} says it is part {header.get('index')!r} of its run, not part "
                              f"{index}: parts were swapped or renamed")
    return part, header


def read_part(run_dir, index: int) -> dict[str, torch.Tensor]:
    """Part ``index``, verified (:func:`neurofuzzy.app.checkpoint.read_data`; its header names this index)."""
    return _read_part(run_dir, index)[0]


def iter_parts(run_dir, count: int, run: dict | None = None) -> Iterator[dict[str, torch.Tensor]]:
    """Parts ``0..count-1``, each verified when it is read; one part in memory at a time.

    ``run`` (the checkpoint's ``{"id", "last_part"}``): also check that every part belongs to that
    run and follows the part before it (see the module docstring).
    """
    prev = None
    for index in range(count):
        part, header = _read_part(run_dir, index)
        if run is not None:
            path = part_path(run_dir, index)
            if header.get("run") != run["id"]:
                raise CheckpointError(f"history part {path} belongs to another run (run id {header.get('run')!r}; "
                                      f"the checkpoint's run is {run['id']!r})")
            if header.get("prev") != prev:
                raise CheckpointError(f"history part {path} does not follow part {index - 1} of this run (its "
                                      f"previous-part digest differs): the history mixes parts of different runs")
            prev = header["sha256"]
        yield part
    if run is not None and prev != run.get("last_part"):
        raise CheckpointError(f"the last history part in {Path(run_dir) / HISTORY_DIR} is not the one the "
                              f"checkpoint counts (its digest differs): the checkpoint belongs to another run or "
                              f"another point of this one")


def verify_parts(run_dir, count: int, rows: int, run: dict | None = None) -> None:
    """Read and verify every committed part; their rows must add up to ``rows``; with ``run`` (the
    checkpoint's identity) every part must be that run's, in order (see :func:`iter_parts`)."""
    total = sum(int(part["t"].shape[0]) for part in iter_parts(run_dir, count, run))
    if total != rows:
        raise CheckpointError(f"history in {Path(run_dir) / HISTORY_DIR} holds {total} rows; the checkpoint "
                              f"counts {rows}")


def read_history(run_dir, count: int | None = None) -> dict[str, torch.Tensor]:
    """The whole run's rows, concatenated (memory ``O(T)``: for analysis, not for the run itself).

    ``count`` defaults to the parts the run's checkpoint counts (then the parts' run identity is checked).
    """
    run = None
    if count is None:
        ckpt = load_checkpoint(run_dir)
        count, run = int(ckpt["history"]["parts"]), ckpt["run"]
    parts: dict[str, list[torch.Tensor]] = {}
    for part in iter_parts(run_dir, count, run):
        for key, v in part.items():
            parts.setdefault(key, []).append(v)
    return {key: torch.cat(v, 0) for key, v in parts.items()}


def discard_uncommitted(run_dir, count: int) -> None:
    """Delete parts ``≥ count`` and temporary files that a killed run left behind (with the run's lock held)."""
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
    remove_stale_temporaries(folder, "*")
