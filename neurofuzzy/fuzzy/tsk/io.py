"""Save and load a whole TSK model: its :class:`TSKConfig` and ``state_dict`` in one file.

The file is a plain dict of tensors, numbers and strings written atomically by the
package's one writer (``neurofuzzy._files.atomic_write``: temporary file, fsync,
``os.replace``; a crash or full disk leaves any previous file intact; the ordinary mode
of a new file, ``0o666`` less the umask) and read back with ``torch.load(..., weights_only=True)``, so
loading a model never runs code from the file.
"""
from __future__ import annotations

from pathlib import Path

import torch

from ..._files import atomic_write
from ...errors import ConfigError
from .model import TSK, TSKConfig, build_tsk

__all__ = ["save_model", "load_model", "MODEL_FORMAT"]

MODEL_FORMAT = 1


def save_model(model: TSK, path) -> Path:
    """Write ``model`` (built by :func:`~neurofuzzy.fuzzy.tsk.build_tsk` or ``tsk_from_data``) to ``path``."""
    if model.config is None:
        raise ConfigError("save_model needs a TSK built from a TSKConfig (build_tsk or tsk_from_data)")
    payload = {"format": MODEL_FORMAT, "config": model.config.to_dict(),
               "state_dict": {k: v.detach().cpu() for k, v in model.state_dict().items()}}
    return atomic_write(path, lambda f: torch.save(payload, f))


def load_model(path, map_location="cpu") -> TSK:
    """Read a model written by :func:`save_model` (``weights_only=True``)."""
    try:
        payload = torch.load(path, map_location=map_location, weights_only=True)
    except FileNotFoundError:
        raise ConfigError(f"no model file at {path}") from None
    except Exception as exc:
        raise ConfigError(f"cannot read a TSK model from {path}: {exc}") from None
    if not isinstance(payload, dict) or payload.get("format") != MODEL_FORMAT:
        raise ConfigError(f"{path} is not a neurofuzzy TSK model file (format {MODEL_FORMAT})")
    cfg = dict(payload["config"])
    cfg["batch_shape"] = tuple(cfg["batch_shape"])
    model = build_tsk(TSKConfig.from_dict(cfg), device=map_location)
    model.load_state_dict(payload["state_dict"])
    return model
