"""``python -m eval``: a thin command line over :func:`neurofuzzy.app.cli.eval_main` (all logic is in the package)."""
