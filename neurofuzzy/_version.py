"""The package's version: the one definition, read by ``pyproject.toml`` and ``neurofuzzy.__version__``."""
__version__ = "0.1.0"
