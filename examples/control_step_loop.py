"""
``ControlStep`` in a fixed-rate loop
====================================

On a real robot the controller is called once per control period with the measured state and
must answer within the period. :class:`neurofuzzy.ControlStep` is that call: the torque of the
adaptive controller and one step of its adaptation law, in one call of the numba kernel, on
tensors the caller owns. Here the "robot" is the paper's true arm integrated by RK4 in this
process, and a loop paced by the wall clock runs it at **250 Hz for 2 s** (quick settings; a
real loop would run as long as the robot does). The page shows how long each call took and
whether any control period was missed. The paper's rate is 1 kHz; the call itself takes
microseconds (``benchmarks/throughput.py`` times it), but this page's loop also integrates
the plant with torch operations in Python, which on the 2-core build machine takes about a
millisecond per period, so the loop here runs at a quarter of that rate.

The first call compiles the kernel once per machine (numba caches it on disk); the loop below
warms it up before the clock starts.
"""
import time

import matplotlib.pyplot as plt
import torch

from neurofuzzy import INTEGRATORS, AdaptiveFuzzyController, ControlStep, PaperTrajectory, TwoLinkArm

RATE, SECONDS = 250, 2.0
period = 1.0 / RATE
dt = torch.float64
traj = PaperTrajectory(dtype=dt)
robot = TwoLinkArm.paper_true("physical", dtype=dt)
ctrl = AdaptiveFuzzyController(2, batch_shape=(1,), rho=0.5, dtype=dt)
ctrl.initialize_least_squares_(TwoLinkArm.paper_nominal("physical", dtype=dt), traj, period=traj.period)
step = ControlStep(ctrl, control_period=period)

q = torch.tensor([[-1.5, -1.2]], dtype=dt)  # (B, n), B = 1: the measured state
qd = torch.zeros_like(q)
ref = traj(torch.tensor(0.0, dtype=dt))
step(q, qd, ref.q, ref.qd, ref.qdd)            # compile or load the kernel before the clock starts
ctrl.initialize_least_squares_(TwoLinkArm.paper_nominal("physical", dtype=dt), traj, period=traj.period)

# %%
# The loop: read the state, call the controller, apply the torque for one period, sleep until
# the next tick. ``step`` adapts θ in place (``ctrl.state_dict()`` sees it).
rk4 = INTEGRATORS["rk4"]
n_steps = int(SECONDS * RATE)
call_us, late, errors = [], 0, []
start = time.perf_counter()
for k in range(n_steps):
    t = torch.tensor(k * period, dtype=dt)
    ref = traj(t)
    t0 = time.perf_counter()
    u = step(q, qd, ref.q, ref.qd, ref.qdd)    # (B, n) torque, computed in well under a period
    call_us.append((time.perf_counter() - t0) * 1e6)
    errors.append((q - ref.q)[0].clone())
    q, qd = rk4(robot.forward_dynamics, t, q, qd, u, period)   # the plant moves for one period
    deadline = start + (k + 1) * period
    now = time.perf_counter()
    if now > deadline:
        late += 1
    else:
        time.sleep(deadline - now)
wall = time.perf_counter() - start

calls = torch.tensor(call_us)
print(f"{n_steps} control periods at {RATE} Hz in {wall:.2f} s of wall time; {late} finished after their tick")
print(f"ControlStep call: median {calls.median():.1f} µs, 99th percentile {calls.quantile(0.99):.1f} µs, "
      f"max {calls.max():.1f} µs")
print("last diagnostics:", {k: v.tolist() for k, v in step.diagnostics.items()})

# %%
# The tracking error of the loop and the time each call took.
e = torch.stack(errors)
fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(10, 3.5))
ax1.plot(torch.arange(n_steps) * period, e)
ax1.set_xlabel("t (s)")
ax1.set_ylabel("e (rad)")
ax1.legend(["joint 1", "joint 2"])
ax2.hist(calls.clamp(max=float(calls.quantile(0.999))), bins=60)
ax2.set_xlabel("ControlStep call (µs)")
ax2.set_ylabel("calls")
fig.tight_layout()
plt.show()
