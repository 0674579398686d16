"""The reusable neuro-fuzzy toolkit (rank 1: imports only the foundation).

- :mod:`.functional` — the math of every layer as pure functions (eqs. 5–12);
- :mod:`.membership` — membership families and label sets;
- :mod:`.layers` — the four layers of the paper's Fig. 3 as ``nn.Module`` s;
- :mod:`.tsk` — general TSK / ANFIS models, their training, interpretation and I/O.
"""
