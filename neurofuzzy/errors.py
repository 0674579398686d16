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
    """The base of every error raised by neurofuzzy.

    Examples:
        Every error of the package is caught by this class:

        >>> try:
        ...     neurofuzzy.make_robot("no_such_robot")
        ... except neurofuzzy.NeurofuzzyError as err:
        ...     print(type(err).__name__)
        ConfigError
    """


class NeurofuzzyWarning(UserWarning):
    """The base of every warning issued by neurofuzzy.

    Examples:
        >>> import warnings
        >>> with warnings.catch_warnings():
        ...     warnings.simplefilter("ignore", neurofuzzy.NeurofuzzyWarning)  # silence all of the package's warnings
        >>> issubclass(neurofuzzy.ZeroFiringWarning, neurofuzzy.NeurofuzzyWarning)
        True
    """


class ShapeError(NeurofuzzyError, ValueError):
    """A tensor has the wrong shape; the message names the expected shape.

    Examples:
        >>> labels = neurofuzzy.Gaussian(2, centres=[-1.0, 1.0])
        >>> try:
        ...     labels(torch.zeros(5, 3))  # three inputs where the labels expect d = 2
        ... except neurofuzzy.ShapeError as err:
        ...     print(err)
        x must have shape (*, d) = (*, 2), got (5, 3)
    """


class NonFiniteError(NeurofuzzyError, ValueError):
    """A tensor holds NaN or infinite values where finite ones are required.

    Examples:
        >>> labels = neurofuzzy.Gaussian(2, centres=[-1.0, 1.0])
        >>> try:
        ...     labels(torch.tensor([0.0, float("nan")]))
        ... except neurofuzzy.NonFiniteError as err:
        ...     print(isinstance(err, ValueError), "index (1,)" in str(err))
        True True
    """


class SingularGainError(NeurofuzzyError, ValueError):
    """The gain matrix ``D`` of eq. (12) is singular or badly conditioned.

    Examples:
        With ``ω = δ`` and ``C = -1`` the gain ``D = ĝ - 1`` of one joint vanishes where one rule fires fully:

        >>> layer = neurofuzzy.DefuzzificationLayer(1, 1, bias=-1.0)
        >>> try:
        ...     layer(torch.ones(1), torch.ones(1), torch.zeros(1))
        ... except neurofuzzy.SingularGainError as err:
        ...     print(str(err).startswith("gain matrix D (eq. 12) is singular"))
        True
    """


class ConfigError(NeurofuzzyError, ValueError):
    """An unknown configuration key or a value outside what is allowed.

    Examples:
        >>> try:
        ...     neurofuzzy.Sigmoid(1, centres=[0.0], slopes=[0.0])
        ... except neurofuzzy.ConfigError as err:
        ...     print(err)
        Sigmoid slopes must be non-zero (their sign fixes the label's side)
        >>> issubclass(neurofuzzy.ConfigError, ValueError)
        True
    """


class CheckpointError(ConfigError):
    """A checkpoint (or history part) is missing, unreadable, corrupt or from an incompatible format.

    Examples:
        >>> import tempfile, pathlib
        >>> with tempfile.TemporaryDirectory() as tmp:
        ...     try:
        ...         neurofuzzy.load_model(pathlib.Path(tmp) / "missing.pt")
        ...     except neurofuzzy.CheckpointError as err:
        ...         print(type(err).__name__, isinstance(err, neurofuzzy.ConfigError))
        CheckpointError True
    """


class RuleBaseTooLargeError(ConfigError):
    """A rule base whose tensors would exceed the memory limit (raised before allocating).

    Examples:
        The check runs before anything is allocated:

        >>> try:
        ...     neurofuzzy.ImplicationLayer(2, 4 ** 4, max_bytes=1000)
        ... except neurofuzzy.RuleBaseTooLargeError as err:
        ...     print(isinstance(err, neurofuzzy.ConfigError))
        True
    """


class InfeasibleAttenuationError(NeurofuzzyError, ValueError):
    """``ρ`` is at or below the smallest attenuation ``γ*`` that eq. (18) admits.

    Attributes:
        rho: the requested attenuation level.
        gamma_min: ``γ*``; any ``ρ > γ*`` is feasible.

    Examples:
        >>> from neurofuzzy.control.riccati import tracking_error_matrices
        >>> A, b = tracking_error_matrices(100.0, 65.0)  # the paper's gains
        >>> try:
        ...     neurofuzzy.solve_attenuation_riccati(A, b, 10 * torch.eye(2, dtype=torch.float64), 0.01)
        ... except neurofuzzy.InfeasibleAttenuationError as err:
        ...     print(err.rho, round(err.gamma_min, 4))
        0.01 0.0489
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

    Examples:
        >>> err = neurofuzzy.SweepError(["shard 1 [4, 8): killed"], done={0: "output of shard 0"}, total=2)
        >>> print(err)
        1 of 2 shards failed: shard 1 [4, 8): killed; the other 1 shards' results are kept (SweepError.done)
        >>> sorted(err.done)
        [0]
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
    error, so that no engine is ever tested as another.

    Examples:
        Turn the fallback into an error, as the test suite does:

        >>> import warnings
        >>> with warnings.catch_warnings():
        ...     warnings.simplefilter("error", neurofuzzy.EngineFallbackWarning)
        >>> issubclass(neurofuzzy.EngineFallbackWarning, UserWarning)
        True
    """


class ZeroFiringWarning(NeurofuzzyWarning):
    """Some samples fire no rule: their normalised output and gradient are 0.

    Examples:
        Triangular labels on ``[-1, 1]`` fire no rule at ``x = 50``; training says so:

        >>> import warnings
        >>> x = torch.linspace(-1, 1, 50, dtype=torch.float64).unsqueeze(-1)
        >>> model = neurofuzzy.tsk_from_data(x, x.squeeze(-1) ** 2, num_labels=3, membership="triangular")
        >>> x_far = torch.cat([x, torch.tensor([[50.0]], dtype=torch.float64)])
        >>> with warnings.catch_warnings(record=True) as caught:
        ...     warnings.simplefilter("always")
        ...     history = neurofuzzy.fit_hybrid(model, x_far, x_far.squeeze(-1) ** 2, epochs=0)
        >>> [w.category.__name__ for w in caught], history.no_rule_samples
        (['ZeroFiringWarning'], [1])
    """


class OverparameterizedWarning(NeurofuzzyWarning):
    """A model has more free parameters than training samples: it can interpolate them.

    Examples:
        >>> import warnings
        >>> x = torch.linspace(-1, 1, 4, dtype=torch.float64).unsqueeze(-1)
        >>> with warnings.catch_warnings(record=True) as caught:
        ...     warnings.simplefilter("always")
        ...     model = neurofuzzy.tsk_from_data(x, x.squeeze(-1), num_labels=3, order=1)  # 6 parameters
        ...     history = neurofuzzy.fit_hybrid(model, x, x.squeeze(-1), epochs=0)  # 4 samples
        >>> any(w.category is neurofuzzy.OverparameterizedWarning for w in caught)
        True
    """
