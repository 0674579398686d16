"""Controllers (rank 2: imports the toolkit and the foundation, not plants or simulation).

- :mod:`.controller` — the adaptive fuzzy computed-torque controller (eqs. 12–25);
- :mod:`.adaptation` — the Lyapunov adaptation law as pure functions (eqs. 21–25);
- :mod:`.riccati` — the attenuation Riccati equation (18);
- :mod:`.lsq_init` — the least-squares initialisation of eq. (28);
- :mod:`.baselines` — PD, PID, computed torque, Slotine–Li and the controller bank;
- :mod:`.diagnostics` — the names of the law's diagnostics that ``adapt_`` returns.
"""
