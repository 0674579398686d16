"""What a module declares to a compiled fast path: :class:`FastPathSpec`.

A controller or a membership family that can run in compiled code (the numba engine,
:mod:`neurofuzzy.sim.engines.numba_engine`) says so with one method, ``numba_spec()``, which
returns a :class:`FastPathSpec`: a kind (a name the engine maps to its kernel code), the
tensors and settings that kind needs, read through public attributes, or a reason why it
cannot run there. The toolkit never imports the engine: a kind is only a name, and the engine
documents the kinds it knows and what each needs (see the engine module's docstring, "How to
add a controller / a family to the fast path").
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Mapping

__all__ = ["FastPathSpec"]


@dataclass(frozen=True)
class FastPathSpec:
    """A module's declaration to a compiled fast path.

    Attributes:
        kind: the kernel kind's name (``None``: it cannot run there, see ``reason``).
        arrays: the tensors the kind needs, by name (the module's own storage: no copies).
        options: the kind's other settings (numbers, flags, names, sub-modules), by name.
        state: the names among ``arrays`` that the kernel updates in place (the module's
            adapted state: estimates, integrals, θ).
        reason: why the module cannot run there (when ``kind`` is ``None``).
    """

    kind: str | None
    arrays: Mapping[str, Any] = field(default_factory=dict)
    options: Mapping[str, Any] = field(default_factory=dict)
    state: tuple[str, ...] = ()
    reason: str | None = None

    @classmethod
    def refuse(cls, reason: str) -> "FastPathSpec":
        """The declaration of a module that cannot run on the fast path, with the reason."""
        return cls(None, reason=reason)
