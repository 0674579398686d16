"""Entry points of the console scripts and of ``python -m train|eval|tune``.

The command lines import torch, which takes seconds: a Ctrl-C during those seconds must print
one line (``interrupted``) and exit with 130 like a Ctrl-C later on, not a traceback. This
module, like ``import neurofuzzy`` and ``neurofuzzy.app``, imports nothing heavy; each entry
point imports its command line inside the guard.
"""
from __future__ import annotations

import importlib
import sys

__all__ = ["train", "eval", "tune", "EXIT_SIGINT"]

EXIT_SIGINT = 130  # 128 + SIGINT, as neurofuzzy.app.cli.EXIT_SIGINT


def _run(module: str, function: str) -> int:
    try:
        main = getattr(importlib.import_module(module, __package__), function)
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return EXIT_SIGINT
    return main()


def train() -> int:
    """``neurofuzzy-train`` / ``python -m train``."""
    return _run(".cli", "train_main")


def eval() -> int:  # noqa: A001 - the command's name
    """``neurofuzzy-eval`` / ``python -m eval``."""
    return _run(".cli", "eval_main")


def tune() -> int:
    """``neurofuzzy-tune`` / ``python -m tune``."""
    return _run(".tune", "tune_main")
