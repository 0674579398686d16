"""Interchangeable implementations of the ``simulate`` loop, behind one registry.

=========  ==================================================================
name       what it runs
=========  ==================================================================
eager      the generic reference loop (:mod:`.eager`): any controller and robot
fused      one fused torch pass per control period for the adaptive controller
           (:mod:`.torch_fused`): any device
compile    the fused step under ``torch.compile``: the fast engine on a GPU
numba      robot-major numba kernels (:mod:`.numba_engine`, :mod:`.kernels`):
           every controller and plant of the package on the CPU
=========  ==================================================================

``engine="auto"`` takes the first of ``AUTO`` that supports the problem. ``"native"`` is an
alias of ``"numba"`` (``ALIASES``): configs, checkpoints and scripts that name the compiled
CPU engine ``"native"`` run the numba engine.
The MuJoCo plant (:func:`.mujoco.simulate_mujoco`) is not in the registry; its module
docstring says why.
Each engine's ``unsupported_reason`` names the exact obstacle; :func:`select` raises it as a
``ConfigError`` when the engine was asked for by name. ``simulate`` depends on this
package, never the reverse.
"""
from __future__ import annotations

from ...errors import ConfigError
from .base import Divergence, Engine, EngineFallbackWarning, Problem, SimulationResult
from .eager import EagerEngine
from .numba_engine import NumbaEngine
from .torch_fused import CompiledEngine, FusedEngine

__all__ = ["ENGINES", "ENGINE_NAMES", "AUTO", "ALIASES", "select", "Divergence", "Engine", "EngineFallbackWarning",
           "Problem", "SimulationResult"]

ENGINES: dict[str, Engine] = {e.name: e for e in (EagerEngine(), FusedEngine(), CompiledEngine(), NumbaEngine())}
AUTO = ("numba", "fused", "eager")
ALIASES: dict[str, str] = {"native": "numba"}
#: Every name ``simulate(engine=...)`` and the configs accept.
ENGINE_NAMES = ("auto", *ENGINES, *ALIASES)


def select(name: str, problem: Problem) -> Engine:
    """The engine that runs ``problem``: ``name`` itself (``ConfigError`` naming why it cannot),
    or for ``"auto"`` the first of ``AUTO`` that can."""
    if name not in ENGINE_NAMES:
        raise ConfigError(f"unknown engine {name!r}; choose one of {list(ENGINE_NAMES)}")
    if name == "auto":
        return next(ENGINES[e] for e in AUTO if ENGINES[e].unsupported_reason(problem) is None)
    engine = ENGINES[ALIASES.get(name, name)]
    why = engine.unsupported_reason(problem)
    if why is not None:
        raise ConfigError(f"engine={name!r} does not support this setup: {why}")
    return engine
