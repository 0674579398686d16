"""Plants (rank 2: imports only the foundation).

- :mod:`.arms` — the planar arms of eq. (1): the paper's two-link arm and n-link chains;
- :mod:`.disturbances` — the disturbance ``d(q, q̇, t)`` of eq. (1);
- :mod:`.mujoco` — an arm as a MuJoCo model (the independent plant).
"""
