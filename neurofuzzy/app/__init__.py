"""The run layer (rank 5): command lines, run directories, checkpoints, history, TensorBoard.

- :mod:`.entry` — the console scripts and ``python -m train|eval|tune`` (imports nothing heavy);
- :mod:`.cli` — ``train`` and ``eval`` command lines; :mod:`.tune` — the tuner's;
- :mod:`.train` — the training run; :mod:`.evaluate` — the evaluation run and its files;
- :mod:`.checkpoint`, :mod:`.history`, :mod:`.tb` — what a run writes.
"""
