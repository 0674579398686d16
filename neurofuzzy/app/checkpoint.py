"""Checkpoints: what a training run learned, as data (tensors, numbers, strings), never code.

File layout (format 2). A checkpoint, like every history part of a run
(:mod:`neurofuzzy.app.history`), is a *verified data file*::

    neurofuzzy-data\\n                                          # magic line
    {"format": 2, "sha256": "<64 hex digits>", "bytes": N}\\n   # header: one JSON line
    <N bytes: torch.save of a plain dict>                       # the payload

On reading, the magic, the format and the SHA-256 digest of the payload are checked
*before* the payload is unpickled; then it is read with ``torch.load(...,
weights_only=True)``, so opening a checkpoint from someone else never runs their code.
A flipped byte anywhere, a truncated file, another format or a file that is not ours
is a :class:`CheckpointError` with a one-line message (the CLI prints it as
``error: …`` and exits with code 2). :data:`FORMAT` is bumped whenever a key changes
meaning; format 1 files (a plain ``torch.save`` without a digest) are refused.

The checkpoint payload of a training run::

    {"version": "0.1.0", "config": {...},                       # ExperimentConfig.to_dict()
     "controller": state_dict,                                  # every Parameter and buffer
     "plant": {"q": (B, n), "qd": (B, n), "t": float, "step": int, "frozen": (B,),
               "diverged_step": (B,), "diverged_reason": (B,), "robot": state_dict},
     "rng": {"torch": ByteTensor, "cuda": [ByteTensor] (where present)},
     "history": {"parts": int, "rows": int},                    # committed parts of history/
     "run": {"id": str, "last_part": str | None},               # run identity, digest of the last part
     "periods": {"open": {period: (sum of e², count)}},         # the period RMS being accumulated
     "done": bool, "labels": [str], "batch_per_variant": int}

Files are written atomically (:func:`neurofuzzy._files.atomic_write`: a temporary file,
fsync, rename), so a crash, SIGKILL or full disk during the write leaves the previous
checkpoint intact. They get the ordinary mode of a new file (0644 under the usual
umask), like everything else in a run directory: a checkpoint holds no secret.
"""
from __future__ import annotations

import hashlib
import io
import json
import pickle
import zipfile
from pathlib import Path
from typing import Any

import torch

from .._files import atomic_write
from ..errors import CheckpointError

__all__ = ["CheckpointError", "FORMAT", "MAGIC", "CHECKPOINT_NAME", "resolve_checkpoint", "save_checkpoint",
           "load_checkpoint", "write_data", "read_data", "read_data_and_header"]

#: Layout version of verified data files and of the checkpoint dict.
FORMAT = 2
#: First line of every verified data file.
MAGIC = b"neurofuzzy-data\n"
#: File name of the checkpoint inside a run directory.
CHECKPOINT_NAME = "checkpoint.pt"
_REQUIRED = ("version", "config", "controller", "plant", "rng", "history", "done", "run")
_ZIP = b"PK\x03\x04"


def resolve_checkpoint(path) -> Path:
    """``RUN_DIR`` → ``RUN_DIR/checkpoint.pt``; a file path is returned as is. Missing → ``CheckpointError``."""
    p = Path(path)
    if p.is_dir():
        p = p / CHECKPOINT_NAME
    if not p.is_file():
        raise CheckpointError(f"no checkpoint at {p}")
    return p


def write_data(path, obj: Any, meta: dict | None = None) -> str:
    """Write ``obj`` (tensors and plain data) as a verified data file, atomically; return its payload's
    SHA-256 digest (hex).

    ``meta`` (plain JSON data) is added to the header line, e.g. a history part's run identity.
    Tensors are moved to the CPU first, so a file written on a GPU loads anywhere.
    """
    buf = io.BytesIO()
    torch.save(_to_cpu(obj), buf)
    body = buf.getvalue()
    digest = hashlib.sha256(body).hexdigest()
    header = json.dumps({**(meta or {}), "format": FORMAT, "sha256": digest, "bytes": len(body)})

    def write(f):
        f.write(MAGIC)
        f.write(header.encode() + b"\n")
        f.write(body)

    atomic_write(path, write)
    return digest


def read_data(path, what: str = "file") -> Any:
    """Read a verified data file: magic, format and digest first, then ``torch.load(weights_only=True)``."""
    return read_data_and_header(path, what)[0]


def read_data_and_header(path, what: str = "file") -> tuple[Any, dict]:
    """:func:`read_data`, and the file's header (``format``, ``sha256``, ``bytes`` and any ``meta``)."""
    p = Path(path)
    try:
        with open(p, "rb") as f:
            magic = f.read(len(MAGIC))
            if magic != MAGIC:
                if magic.startswith(_ZIP):
                    raise CheckpointError(f"{what} {p} has format 1 (no digest); this version reads format "
                                          f"{FORMAT} only: start a new run")
                raise CheckpointError(f"{what} {p} is not a neurofuzzy data file (it does not start with "
                                      f"{MAGIC.strip().decode()!r})")
            line = f.readline(4096)
            body = f.read()
    except OSError as err:
        raise CheckpointError(f"cannot read {what} {p}: {err.strerror or err}") from None
    try:
        header = json.loads(line)
        fmt, digest, size = header["format"], header["sha256"], header["bytes"]
    except (ValueError, KeyError, TypeError):
        raise CheckpointError(f"cannot read {what} {p}: its header line is damaged") from None
    if fmt != FORMAT:
        raise CheckpointError(f"{what} {p} has format {fmt!r}; this version reads format {FORMAT}")
    if len(body) != size:
        raise CheckpointError(f"{what} {p} is truncated or damaged: the header says {size} bytes of payload, "
                              f"the file holds {len(body)}")
    if hashlib.sha256(body).hexdigest() != digest:
        raise CheckpointError(f"{what} {p} is corrupt: the SHA-256 digest of its payload does not match its header")
    try:
        return torch.load(io.BytesIO(body), map_location="cpu", weights_only=True), header
    except (pickle.UnpicklingError, RuntimeError, EOFError, zipfile.BadZipFile, ValueError, OSError,
            AttributeError, TypeError, KeyError, IndexError) as err:
        reason = str(err).strip().splitlines()[0] if str(err).strip() else type(err).__name__
        if "Weights only load failed" in reason:
            reason = "it holds objects other than tensors and plain data (refused by weights_only=True)"
        raise CheckpointError(f"cannot read {what} {p}: {reason}") from None


def save_checkpoint(path, payload: dict[str, Any]) -> Path:
    """Write a checkpoint ``payload`` to ``path`` (see the module docstring)."""
    write_data(path, payload)
    return Path(path)


def load_checkpoint(path) -> dict[str, Any]:
    """Read and verify a checkpoint (file or run directory) and check its layout."""
    p = resolve_checkpoint(path)
    data = read_data(p, "checkpoint")
    if not isinstance(data, dict):
        raise CheckpointError(f"checkpoint {p} is not a neurofuzzy checkpoint (a {type(data).__name__}, not a dict)")
    if "run" not in data and all(k in data for k in _REQUIRED if k != "run"):
        raise CheckpointError(f"checkpoint {p} has no run identity (it was written by an earlier version of "
                              f"neurofuzzy); this version cannot bind it to its history parts: start a new run")
    missing = [k for k in _REQUIRED if k not in data]
    if missing:
        raise CheckpointError(f"checkpoint {p} is not a neurofuzzy checkpoint (missing {missing})")
    return data


def _to_cpu(x):
    if isinstance(x, torch.Tensor):
        return x.detach().cpu()
    if isinstance(x, dict):
        return {k: _to_cpu(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return type(x)(_to_cpu(v) for v in x)
    return x
