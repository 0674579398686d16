"""Every exception and warning the package raises, in one place.

Each error subclasses :class:`NeurofuzzyError` and the built-in it refines (all of them
``ValueError``), so a caller that only cares about "bad input" catches ``ValueError``, one that
cares about this package catches ``NeurofuzzyError``, and one that cares about the reason catches
the specific class. The package's warnings subclass :class:`NeurofuzzyWarning`.
"""
from __future__ import annotations

__all__ = ["NeurofuzzyError", "NeurofuzzyWarning", "ShapeError", "NonFiniteError", "SingularGainError", "ConfigError",
           "CheckpointError", "RuleBaseTooLargeError", "InfeasibleAttenuationError", "SweepError",
           "EngineFallbackWarning", "OverparameterizedWarning", "ZeroFiringWarning"]


class NeurofuzzyError(Exception):
    """The base of every error raised by neurofuzzy."""


class NeurofuzzyWarning(UserWarning):
    """The base of every warning issued by neurofuzzy."""


class ShapeError(NeurofuzzyError, ValueError):
    """A tensor has the wrong shape; the message names the expected shape."""


class NonFiniteError(NeurofuzzyError, ValueError):
    """A tensor holds NaN or infinite values where finite ones are required."""


class SingularGainError(NeurofuzzyError, ValueError):
    """The gain matrix ``D`` of eq. (12) is singular or badly conditioned."""


class ConfigError(NeurofuzzyError, ValueError):
    """An unknown configuration key or a value outside what is allowed."""


class CheckpointError(ConfigError):
    """A checkpoint (or history part) is missing, unreadable, corrupt or from an incompatible format."""


class RuleBaseTooLargeError(ConfigError):
    """A rule base whose tensors would exceed the memory limit (raised before allocating)."""


class InfeasibleAttenuationError(NeurofuzzyError, ValueError):
    """``ρ`` is at or below the smallest attenuation ``γ*`` that eq. (18) admits.

    Attributes:
        rho: the requested attenuation level.
        gamma_min: ``γ*``; any ``ρ > γ*`` is feasible.
    """

    def __init__(self, rho: float, gamma_min: float):
        self.rho = float(rho)
        self.gamma_min = float(gamma_min)
        super().__init__(
            f"attenuation level rho={self.rho:g} is infeasible for the Riccati equation (18): "
            f"a positive-definite stabilising P exists only for rho > gamma* = {self.gamma_min:.6g} "
            f"(gamma* = sup_w |Q^1/2 (jwI - A)^-1 b|); choose rho > {self.gamma_min:.6g}")


class SweepError(NeurofuzzyError, ValueError):
    """Some shards of a sweep failed; ``failures`` name them (``neurofuzzy.sim.sweep.ShardFailure``),
    ``done`` holds the outputs of those that finished.

    ``Sweep.run(jobs, done=err.done)`` runs only the failed (and never started) shards.
    """

    def __init__(self, failures: list, done: dict, total: int):
        self.failures = failures
        self.done = done
        first = "; ".join(str(f) for f in failures[:3]) + ("; …" if len(failures) > 3 else "")
        super().__init__(f"{len(failures)} of {total} shards failed: {first}; the other {len(done)} shards' "
                         f"results are kept (SweepError.done)")


class EngineFallbackWarning(NeurofuzzyWarning):
    """An engine could not run as asked and another ran instead (``"compile"`` without a
    working compiler runs the uncompiled fused step). The test suite turns it into an
    error, so that no engine is ever tested as another."""


class ZeroFiringWarning(NeurofuzzyWarning):
    """Some samples fire no rule: their normalised output and gradient are 0."""


class OverparameterizedWarning(NeurofuzzyWarning):
    """A model has more free parameters than training samples: it can interpolate them."""
