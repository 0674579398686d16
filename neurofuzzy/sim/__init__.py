"""Simulation (rank 3: imports the toolkit, the controllers and the plants).

- :mod:`.simulation` — :func:`~neurofuzzy.simulate`, its checks and the controller protocol;
- :mod:`.engines` — the interchangeable loops (eager, fused torch, numba, MuJoCo) and their registry;
- :mod:`.integrators`, :mod:`.measurement`, :mod:`.saturation`, :mod:`.trajectories` — the parts of a run;
- :mod:`.period_stats`, :mod:`.metrics` — per-period statistics of every control step;
- :mod:`.control_step` — :class:`~neurofuzzy.ControlStep`, one control period per call for a real loop;
- :mod:`.sweep`, :mod:`.sweep_ray` — runs split into shards, in process or on Ray.
"""
