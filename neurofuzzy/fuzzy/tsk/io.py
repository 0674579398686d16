"""Save and load a whole TSK model: its :class:`TSKConfig` and ``state_dict`` in one file.

The file is a plain dict of tensors, numbers and strings written atomically by the
package's one writer (``neurofuzzy._files.atomic_write``: temporary file, fsync,
``os.replace``; a crash or full disk leaves any previous file intact; the ordinary mode
of a new file, ``0o666`` less the umask) and read back with ``torch.load(..., weights_only=True)``, so
loading a model never runs code from the file.

Integrity: the file holds the SHA-256 digest of the configuration and of every
stored tensor (its dtype, shape and bytes), checked on load; a changed bit is
refused with a :class:`~neurofuzzy.errors.CheckpointError` naming the tensor (or
the configuration). A file that is not a model of this format (another torch
file, missing or extra keys) is refused the same way, naming what is wrong.
Files of format 1 (written before the digests) still load, without the check.
"""
from __future__ import annotations

import hashlib
import json
from pathlib import Path

import torch

from ..._files import atomic_write
from ...errors import CheckpointError, ConfigError
from .model import TSK, TSKConfig, build_tsk

__all__ = ["save_model", "load_model", "MODEL_FORMAT", "tensor_digest"]

MODEL_FORMAT = 2
_KEYS = {1: {"format", "config", "state_dict"}, 2: {"format", "config", "state_dict", "digests"}}
_CONFIG = "<config>"


def tensor_digest(t: torch.Tensor) -> str:
    """SHA-256 of a tensor's dtype, shape and bytes (contiguous, on the CPU)."""
    t = t.detach().cpu().contiguous()
    h = hashlib.sha256(f"{t.dtype}{tuple(t.shape)}".encode())
    h.update(t.reshape(-1).view(torch.uint8).numpy().tobytes() if t.numel() else b"")
    return h.hexdigest()


def _config_digest(config: dict) -> str:
    return hashlib.sha256(json.dumps(config, sort_keys=True).encode()).hexdigest()


def save_model(model: TSK, path) -> Path:
    """Write ``model`` (built by :func:`~neurofuzzy.fuzzy.tsk.build_tsk` or ``tsk_from_data``) to ``path``.

    Examples:
        >>> import pathlib, tempfile
        >>> x = torch.linspace(-1, 1, 20, dtype=torch.float64).unsqueeze(-1)
        >>> model = neurofuzzy.tsk_from_data(x, x.squeeze(-1) ** 2, num_labels=3)
        >>> with tempfile.TemporaryDirectory() as tmp:
        ...     path = neurofuzzy.save_model(model, pathlib.Path(tmp) / "model.pt")
        ...     again = neurofuzzy.load_model(path)
        >>> path.name, torch.equal(again(x), model(x))
        ('model.pt', True)
    """
    if model.config is None:
        raise ConfigError("save_model needs a TSK built from a TSKConfig (build_tsk or tsk_from_data)")
    config = model.config.to_dict()
    state = {k: v.detach().cpu().clone() for k, v in model.state_dict().items()}
    digests = {k: tensor_digest(v) for k, v in state.items()}
    digests[_CONFIG] = _config_digest(config)
    payload = {"format": MODEL_FORMAT, "config": config, "state_dict": state, "digests": digests}
    return atomic_write(path, lambda f: torch.save(payload, f))


def _checked_payload(payload, path) -> tuple[dict, dict]:
    """The config and state dict of a loaded file, after its structure and digests are checked."""
    fmt = payload.get("format") if isinstance(payload, dict) else None
    if fmt not in _KEYS or set(payload) != _KEYS[fmt]:
        keys = sorted(payload) if isinstance(payload, dict) else type(payload).__name__
        raise CheckpointError(f"{path} is not a neurofuzzy TSK model file (format {MODEL_FORMAT}: keys "
                              f"{sorted(_KEYS[MODEL_FORMAT])}); it holds {keys}")
    config, state = payload["config"], payload["state_dict"]
    if not isinstance(config, dict) or not isinstance(state, dict) or \
            not all(isinstance(k, str) and isinstance(v, torch.Tensor) for k, v in state.items()):
        raise CheckpointError(f"{path}: 'config' must be a dict and 'state_dict' a dict of named tensors")
    if fmt == 1:
        return config, state
    digests = payload["digests"]
    if not isinstance(digests, dict) or set(digests) != set(state) | {_CONFIG}:
        raise CheckpointError(f"{path}: the digests do not list exactly the stored tensors and the configuration")
    if digests[_CONFIG] != _config_digest(config):
        raise CheckpointError(f"{path}: the configuration does not match its digest (the file was changed)")
    for name, t in state.items():
        if digests[name] != tensor_digest(t):
            raise CheckpointError(f"{path}: tensor {name!r} does not match its digest (the file was changed)")
    return config, state


def load_model(path, map_location="cpu") -> TSK:
    """Read a model written by :func:`save_model` (``weights_only=True``), its digests checked.

    Raises :class:`~neurofuzzy.errors.CheckpointError` (a ``ConfigError``) for a missing,
    unreadable, foreign or changed file.

    Examples:
        >>> import pathlib, tempfile
        >>> x = torch.linspace(-1, 1, 20, dtype=torch.float64).unsqueeze(-1)
        >>> model = neurofuzzy.tsk_from_data(x, x.squeeze(-1) ** 2, num_labels=3)
        >>> with tempfile.TemporaryDirectory() as tmp:
        ...     again = neurofuzzy.load_model(neurofuzzy.save_model(model, pathlib.Path(tmp) / "model.pt"))
        >>> again.config == model.config, torch.equal(again(x), model(x))
        (True, True)
    """
    try:
        payload = torch.load(path, map_location="cpu", weights_only=True)
    except FileNotFoundError:
        raise CheckpointError(f"no model file at {path}") from None
    except Exception as exc:
        raise CheckpointError(f"cannot read a TSK model from {path}: {exc}") from None
    config, state = _checked_payload(payload, path)
    try:
        cfg = dict(config)
        cfg["batch_shape"] = tuple(cfg["batch_shape"])
        model = build_tsk(TSKConfig.from_dict(cfg), device=map_location)
        model.load_state_dict(state)
    except (KeyError, TypeError, ValueError, RuntimeError) as exc:
        raise CheckpointError(f"{path}: the stored configuration and tensors do not make a TSK model: "
                              f"{type(exc).__name__}: {exc}") from None
    return model
