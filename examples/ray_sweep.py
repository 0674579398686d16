"""
A sweep on a local Ray cluster
==============================

:class:`neurofuzzy.sim.sweep.Sweep` cuts a batch of simulations into shards of elements and
runs each shard as a ``simulate`` call of its own; with
:class:`neurofuzzy.sim.sweep_ray.RayBackend` each shard is a Ray task. A sharded run gives the
same bits as the unsharded one (for jobs on the numba engine), which this page checks.

Quick settings here: **a local Ray of 2 workers, 8 uncertain robots for one period**. Much of
this page's run time is Ray starting (``ray.init``, then the workers importing torch and loading
the kernel during the first sharded run): the output below gives both times.
Ray pays off for runs of a minute or more (``benchmarks/ray_sweep.py`` measures the overhead).
Run it on its own with ``python examples/ray_sweep.py`` (``pip install -e ".[distributed]"``).
"""
import copy
import time

import torch

from neurofuzzy import AdaptiveFuzzyController, PaperTrajectory, TwoLinkArm, simulate
from neurofuzzy.sim.sweep import Job, Sweep
from neurofuzzy.sim.sweep_ray import RayBackend

B, dt = 8, torch.float64
traj = PaperTrajectory(dtype=dt)
robots = TwoLinkArm.paper_true("physical", dtype=dt).sample_uncertain(B, generator=torch.Generator().manual_seed(0))


ctrl = AdaptiveFuzzyController(2, batch_shape=(B,), rho=0.5, dtype=dt)
ctrl.initialize_least_squares_(TwoLinkArm.paper_nominal("physical", dtype=dt), traj, period=traj.period)


def controller():
    """A fresh copy of the same B controllers (each run adapts its own copy in place)."""
    return copy.deepcopy(ctrl)


q0 = torch.tensor([-1.5, -1.2], dtype=dt).expand(B, 2).contiguous()
options = dict(t_end=traj.period, record_every=100)

# %%
# In this process, as one batch:
one = simulate(robots, controller(), traj, q0, torch.zeros_like(q0), **options)

# %%
# On Ray, in 4 shards of 2 robots:
t0 = time.perf_counter()
with RayBackend("local:2") as backend:
    started = time.perf_counter()
    sharded, = Sweep(backend, shards=4).run([Job(robots, controller(), traj, q0, torch.zeros_like(q0), options)])
    ran = time.perf_counter()
print(f"Ray start-up {started - t0:.1f} s; the sharded run {ran - started:.1f} s")
print("sharded run bit-identical to the single batch:", torch.equal(sharded.e, one.e), torch.equal(sharded.u, one.u))
