"""What each stage of a robot-step costs, measured on the reference kernel
(``benchmarks/reference_kernel.py``, the paper benchmark: n = 2, 256 rules).

Method: the kernel with one stage compiled out (its compile-time switches), against the whole
kernel, on one thread, alternating round after round (best of ``--rounds``, each run sized to
about ``--seconds``): a stage's cost is ``t(whole) − t(without it)`` per robot-step; the
statistics' cost is ``t(with them) − t(whole)``. The runs use the dead-zone set to zero, so that
every step runs the law whichever stage is off (a stage switched off changes the trajectory,
and with it how many steps would fall inside the dead-zone); the whole kernel with the
benchmark's dead-zone is timed too, with the share of its steps that ran the law. A stage
switched off leaves its outputs as they were, so the stages after it still run on sensible
values; what is left ("the rest": the error, the divergence check, the loop) is the whole minus the sum of the stages. The stages overlap in the CPU's
pipeline, so the differences need not add up exactly, and a difference of the order of the
run-to-run spread (printed: the largest spread of the whole kernel's rounds) is not a cost.

Usage::

    python benchmarks/stage_cost.py                      # float32, B = 256, 5 rounds
    python benchmarks/stage_cost.py --dtype float64 --robots 16
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import time

sys.path.insert(0, os.path.join(os.path.dirname(__file__), ".."))
sys.path.insert(0, os.path.dirname(__file__))

import torch  # noqa: E402

import reference_kernel as ref  # noqa: E402
from throughput import _positive_float, _positive_int, build, cpu_model  # noqa: E402

from neurofuzzy.sim.engines import vector_width  # noqa: E402

#: ``(row label, stages compiled out, statistics on)``; the first is the whole kernel.
VARIANTS = (("whole", (), False), ("reference trajectory (sines of t)", ("TRAJECTORY",), False),
            ("memberships + firing", ("FIRING",), False), ("θ pass", ("THETA_PASS",), False),
            ("law (dead-zone, projection, symmetric step, rescale)", ("LAW",), False),
            ("gain solve (2×2)", ("GAIN_SOLVE",), False), ("RK4 plant", ("PLANT",), False),
            ("recording (q, e)", ("RECORD",), False), ("statistics", (), True))


def _timer(B, dtype, off, stats, d0_off):
    """``run(steps) -> seconds`` of one variant on its own copy of the benchmark's problem."""
    robot, ctrl, traj, q0, qd0 = build(B, 2, dtype, "cpu")
    p = ref.problem_from(robot, ctrl, traj, q0, qd0)
    if d0_off:
        p.cst[ref.C_D0SQ] = -1.0  # Σ s² ≤ −1 never holds: the law runs every step
    clock = {"t": 0.0}

    def run(steps):
        t = time.perf_counter()
        ref.run(p, steps, t0=clock["t"], off=off, stats=stats)
        sec = time.perf_counter() - t
        assert (p.ran == steps).all(), "a robot diverged during the stage-cost run"
        clock["t"] += steps * 1e-3
        return sec
    return run, p


def measure(B, dtype, rounds, seconds):
    """ns per robot-step of every variant (best of ``rounds``; the whole kernel with the benchmark's
    dead-zone too), the share of that run's steps that ran the law, and the spread (max − min, ns)
    of the whole kernel's rounds."""
    timers = {label: _timer(B, dtype, off, stats, True) for label, off, stats in VARIANTS}
    timers["whole, benchmark dead-zone"] = _timer(B, dtype, (), True, False)
    steps = {}
    for label, (run, _) in timers.items():
        run(2)  # compiles (or loads)
        per = max(run(20) / 20, 1e-9)
        steps[label] = max(5, int(seconds / per))
    times = {label: [] for label in timers}
    for _ in range(rounds):
        for label, (run, _) in timers.items():
            times[label].append(run(steps[label]) / (steps[label] * B) * 1e9)
    st = timers["whole, benchmark dead-zone"][1].stats
    spread = max(times["whole"]) - min(times["whole"])
    return {label: min(t) for label, t in times.items()}, float(st[:, 10].sum() / st[:, 11].sum()), spread


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--dtype", default="float32", choices=("float32", "float64"))
    ap.add_argument("--robots", type=_positive_int, default=256, help="B (default 256)")
    ap.add_argument("--rounds", type=_positive_int, default=5, help="alternating rounds, best kept (default 5)")
    ap.add_argument("--seconds", type=_positive_float, default=0.25, help="length of each timed run (default 0.25)")
    ap.add_argument("--json", action="store_true", help="print a JSON line last")
    args = ap.parse_args(argv)
    torch.set_grad_enabled(False)
    dtype = {"float32": torch.float32, "float64": torch.float64}[args.dtype]
    load0 = os.getloadavg()[0]
    best, law_share, spread = measure(args.robots, dtype, args.rounds, args.seconds)
    whole = best["whole"]
    print(f"CPU: {cpu_model()}; numba vectors: {vector_width.describe()}; one thread; dtype={args.dtype}; "
          f"B={args.robots}; load average {load0:.2f} before, {os.getloadavg()[0]:.2f} after  ")
    print(f"whole kernel with the benchmark's dead-zone: {best['whole, benchmark dead-zone']:.1f} ns per robot-step "
          f"(statistics on), the law ran in {100 * law_share:.0f} % of its steps; spread of the whole kernel's "
          f"{args.rounds} rounds: {spread:.1f} ns\n")
    print("| stage | ns per robot-step | share of the whole |")
    print("|---|---:|---:|")
    print(f"| whole step (law every step) | {whole:.1f} | 1.00 |")
    rows, total = {}, 0.0
    for label, off, stats in VARIANTS[1:]:
        cost = best[label] - whole if stats else whole - best[label]
        rows[label] = cost
        total += 0.0 if stats else cost
        print(f"| {label} | {cost:.1f} | {cost / whole:.2f} |")
    print(f"| the rest (whole − the stages above but statistics) | {whole - total:.1f} | {(whole - total) / whole:.2f} |")
    if args.json:
        print(json.dumps({"ns_per_robot_step": best, "stage_ns": rows, "law_share": law_share, "spread_ns": spread, "dtype": args.dtype,
                          "B": args.robots}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
