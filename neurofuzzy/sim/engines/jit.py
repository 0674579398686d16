"""Where the package's numba code is first defined: its numba modules, loaded on first use.

The package's ``@njit`` functions live in two modules, :mod:`.noise` (the measurement model's
generator) and :mod:`.kernels` (the numba engine). Nothing imports them at import time: they are
loaded by :func:`load` (or through a :class:`LazyModule`) the first time a simulation needs them,
and :func:`load` makes the vector-width choice of :mod:`.vector_width` just before the first of
them is defined, because numba fixes its CPU features when it makes its code generator. So
``import neurofuzzy`` and the import of any of its modules leave numba's settings as they are;
the first simulation that runs numba code sets them (on AVX-512 processors, unless
``NUMBA_CPU_FEATURES`` is set; see :mod:`.vector_width`).
"""
from __future__ import annotations

import importlib
from functools import cache
from types import ModuleType

from ...errors import ConfigError
from .vector_width import prefer_512_bit_vectors

__all__ = ["NUMBA_MODULES", "load", "LazyModule"]

#: The numba modules of :mod:`neurofuzzy.sim.engines`.
NUMBA_MODULES = ("noise", "kernels")


@cache
def load(name: str) -> ModuleType:
    """The numba module ``neurofuzzy.sim.engines.<name>`` (one of :data:`NUMBA_MODULES`), imported
    after the vector-width choice the first time it is asked for."""
    if name not in NUMBA_MODULES:
        raise ConfigError(f"unknown numba module {name!r}; one of {NUMBA_MODULES}")
    prefer_512_bit_vectors()
    return importlib.import_module(f"{__package__}.{name}")


class LazyModule:
    """A stand-in for a numba module that loads it (:func:`load`) at its first attribute access."""

    def __init__(self, name: str):
        self._name = name

    def __getattr__(self, attr: str):
        return getattr(load(self._name), attr)
