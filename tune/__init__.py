"""``python -m tune``: a thin command line over :func:`neurofuzzy.app.tune.tune_main` (all logic is in the package)."""
