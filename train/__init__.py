"""``python -m train``: a thin command line over :func:`neurofuzzy.app.cli.train_main` (all logic is in the package)."""
