"""Checkpoints: what a training run learned, as data (tensors, numbers, strings), never code.

A checkpoint is one ``torch.save`` file holding a plain dict::

    {"format": 1, "version": "0.1.0", "config": {...},         # ExperimentConfig.to_dict()
     "controller": state_dict,                                  # every Parameter and buffer
     "plant": {"q": (B, n), "qd": (B, n), "t": float, "step": int, "frozen": (B,), "robot": state_dict},
     "rng": {"torch": ByteTensor, "cuda": [ByteTensor] (where present)},
     "history": {"t": (T,), "e", "ed", "u": (T, B, n), "diag/<name>": (T, B)},
     "done": bool}

It is written atomically (a temporary file in the same folder, flushed and fsync'd,
then ``os.replace``), so a crash or Ctrl-C during the write leaves the previous
checkpoint intact. It is read with ``torch.load(..., weights_only=True)``: opening a
checkpoint from someone else never runs their code. Every problem opening one is a
:class:`CheckpointError` with a one-line message.
"""
from __future__ import annotations

import os
import pickle
import tempfile
import zipfile
from pathlib import Path
from typing import Any

import torch

from .errors import ConfigError

__all__ = ["CheckpointError", "FORMAT", "CHECKPOINT_NAME", "resolve_checkpoint", "save_checkpoint",
           "load_checkpoint"]

#: Layout version of the checkpoint dict; bumped when a key changes meaning.
FORMAT = 1
#: File name of the checkpoint inside a run directory.
CHECKPOINT_NAME = "checkpoint.pt"
_REQUIRED = ("format", "version", "config", "controller", "plant", "rng", "history", "done")


class CheckpointError(ConfigError):
    """A checkpoint is missing, unreadable, corrupt or from an incompatible layout."""


def resolve_checkpoint(path) -> Path:
    """``RUN_DIR`` → ``RUN_DIR/checkpoint.pt``; a file path is returned as is. Missing → ``CheckpointError``."""
    p = Path(path)
    if p.is_dir():
        p = p / CHECKPOINT_NAME
    if not p.is_file():
        raise CheckpointError(f"no checkpoint at {p}")
    return p


def save_checkpoint(path, payload: dict[str, Any]) -> Path:
    """Write ``payload`` to ``path`` atomically (temporary file + ``os.replace``).

    Tensors are moved to the CPU first, so a checkpoint written on a GPU loads anywhere.
    """
    path = Path(path)
    data = _to_cpu(payload)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as f:
            torch.save(data, f)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        raise
    return path


def load_checkpoint(path, map_location="cpu") -> dict[str, Any]:
    """Read a checkpoint (file or run directory) with ``weights_only=True`` and check its layout."""
    p = resolve_checkpoint(path)
    try:
        data = torch.load(p, map_location=map_location, weights_only=True)
    except (pickle.UnpicklingError, RuntimeError, EOFError, zipfile.BadZipFile, ValueError, OSError,
            AttributeError, TypeError, KeyError, IndexError) as err:
        reason = str(err).strip().splitlines()[0] if str(err).strip() else type(err).__name__
        if "Weights only load failed" in reason:
            reason = "it holds objects other than tensors and plain data (refused by weights_only=True)"
        raise CheckpointError(f"cannot read checkpoint {p}: {reason}") from None
    if not isinstance(data, dict):
        raise CheckpointError(f"checkpoint {p} is not a neurofuzzy checkpoint (a {type(data).__name__}, not a dict)")
    missing = [k for k in _REQUIRED if k not in data]
    if missing:
        raise CheckpointError(f"checkpoint {p} is not a neurofuzzy checkpoint (missing {missing})")
    if data["format"] != FORMAT:
        raise CheckpointError(f"checkpoint {p} has format {data['format']!r}; this version reads format {FORMAT}")
    return data


def _to_cpu(x):
    if isinstance(x, torch.Tensor):
        return x.detach().cpu()
    if isinstance(x, dict):
        return {k: _to_cpu(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return type(x)(_to_cpu(v) for v in x)
    return x
