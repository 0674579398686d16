"""neurofuzzy: neuro-fuzzy layers and the adaptive fuzzy computed-torque controller.

Public API is re-exported here; see README for the shape symbols (B, n, d, L, m).
"""
from .errors import ConfigError, NonFiniteError, ShapeError, SingularGainError

__version__ = "0.1.0"

__all__ = [
    "ConfigError",
    "NonFiniteError",
    "ShapeError",
    "SingularGainError",
    "__version__",
]
