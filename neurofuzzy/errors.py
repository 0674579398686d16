"""Exceptions raised by neurofuzzy.

Every error is a ``ValueError`` subclass, so callers that only care about
"bad input" can catch ``ValueError``; callers that care about the reason can
catch the specific class.
"""


class ShapeError(ValueError):
    """A tensor has the wrong shape; the message names the expected shape."""


class NonFiniteError(ValueError):
    """A tensor holds NaN or infinite values where finite ones are required."""


class SingularGainError(ValueError):
    """The gain matrix ``D`` of eq. (12) is singular or badly conditioned."""


class ConfigError(ValueError):
    """An unknown configuration key or a value outside what is allowed."""
