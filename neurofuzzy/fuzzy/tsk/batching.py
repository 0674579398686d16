"""Single TSK models stacked into one batch, and one model taken out of a batch.

:func:`stack_models` puts ``B`` models of one structure (the same
:class:`~neurofuzzy.fuzzy.tsk.TSKConfig` but for ``batch_shape``, and the same
input and output scaling) into one model of ``batch_shape = (B,)``, model ``k``
holding model ``k``'s parameters exactly; :func:`unstack_model` copies model
``k`` of a batch out as a model of its own. Training the stacked model
(:func:`~neurofuzzy.fuzzy.tsk.fit_hybrid`, full-batch
:func:`~neurofuzzy.fuzzy.tsk.fit_adam`) trains each model as it would be
trained alone: every model has its own parameters, its own least squares and
its own Adam moments.

Shape symbols: ``B`` models; a parameter of shape ``S`` in one model is
``(B, *S)`` in the stack; the scaling buffers ``(d,)``, ``(o,)`` are shared.
"""
from __future__ import annotations

import dataclasses
from typing import Sequence

import torch

from ...errors import ConfigError
from .model import TSK, build_tsk

__all__ = ["stack_models", "unstack_model"]


def _structure(model: TSK):
    if model.config is None:
        raise ConfigError("stacking needs models built from a TSKConfig (tsk_from_data, build_tsk, load_model)")
    return dataclasses.replace(model.config, batch_shape=())


@torch.no_grad()
def stack_models(models: Sequence[TSK]) -> TSK:
    """One model of ``batch_shape = (B,)`` holding the ``B`` unbatched ``models``.

    The models must share their structure and their scaling buffers (the same
    training inputs give the same standardisation).

    Shape: ``B`` models with a parameter ``S`` -> one model with that parameter ``(B, *S)``.
    """
    if not models:
        raise ConfigError("stack_models needs at least one model")
    first = models[0]
    config = _structure(first)
    for k, m in enumerate(models):
        if tuple(m.batch_shape) != ():
            raise ConfigError(f"stack_models takes unbatched models; model {k} has batch_shape {tuple(m.batch_shape)}")
        if _structure(m) != config:
            raise ConfigError(f"model {k}'s structure differs from model 0's: {_structure(m)} vs {config}")
    states = [m.state_dict() for m in models]
    out = build_tsk(dataclasses.replace(config, batch_shape=(len(models),)), device=first.x_offset.device)
    state = {}
    for key, target in out.state_dict().items():
        values = [s[key] for s in states]
        if target.shape == values[0].shape:  # shared: scaling buffers and other unbatched state
            if any(not torch.equal(v, values[0]) for v in values[1:]):
                raise ConfigError(f"stack_models: {key} differs between the models and cannot be shared")
            state[key] = values[0]
        else:
            state[key] = torch.stack(values)
    out.load_state_dict(state)
    return out


@torch.no_grad()
def unstack_model(model: TSK, k: int) -> TSK:
    """Model ``k`` of a model of ``batch_shape = (B,)``, as an unbatched model (a copy).

    Shape: a parameter ``(B, *S)`` -> ``S``.
    """
    if len(model.batch_shape) != 1:
        raise ConfigError(f"unstack_model takes a model of batch_shape (B,), got {tuple(model.batch_shape)}")
    B = int(model.batch_shape[0])
    if not -B <= int(k) < B:
        raise ConfigError(f"model index must be in range(-{B}, {B}), got {k}")
    out = build_tsk(_structure(model), device=model.x_offset.device)
    batched = model.state_dict()
    state = {key: (batched[key] if target.shape == batched[key].shape else batched[key][int(k)]).clone()
             for key, target in out.state_dict().items()}
    out.load_state_dict(state)
    return out
