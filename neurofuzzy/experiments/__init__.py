"""The paper's experiments (rank 4: the library never imports this package).

- :mod:`.config` and ``configs/`` — the experiment configuration and its presets;
- :mod:`.scenarios` — building the setups, the evaluation scenarios and their outcomes;
- :mod:`.results`, :mod:`.intervals` — rows of the results tables, medians and intervals;
- :mod:`.tuning`, :mod:`.tuned` — the tuner and the tuned presets;
- :mod:`.report` — what turns results into tables, comparisons and figures.
"""
