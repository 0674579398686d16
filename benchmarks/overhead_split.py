"""Where a ``simulate(..., engine="numba")`` call spends its time: kernel against Python.

For each B it times, alternating round after round (best of ``--rounds``), the engine on the
paper benchmark (``throughput.build``, float32, one thread, ``record=("q", "e")``) and the
same-math reference kernel (``benchmarks/reference_kernel.py``) over the same number of control
steps, and splits each engine call into

- the kernel: the time inside ``KernelCall.run`` (the compiled segment drivers),
- the tables: ``NumbaEngine._tables`` (reference and sines of the stage times per segment),
- the rest of the segment loop (step times, argument packing, the Python loop itself),
- the set-up: a one-step ``simulate`` call (problem checks, the kernel arguments, the result),

as ns per robot-step (the set-up in µs per call). Each run resumes where the last one stopped.
``--control-step`` splits a ``ControlStep`` call instead (:func:`control_step_split`);
``--control-step-between`` times the call with different work between the calls
(:func:`control_step_between`).

Usage::

    python benchmarks/overhead_split.py --batches 1 16 256 --robot-steps 320000 --rounds 5
    python benchmarks/overhead_split.py --control-step
    python benchmarks/overhead_split.py --control-step-between
"""
from __future__ import annotations

import argparse
import os
import sys
import time

import torch

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

import reference_kernel as ref  # noqa: E402
import throughput  # noqa: E402

from neurofuzzy import simulate  # noqa: E402
from neurofuzzy.sim.engines import numba_engine  # noqa: E402


class Clock:
    """Seconds spent inside the wrapped callables, by name."""

    def __init__(self):
        self.spent = {}

    def wrap(self, owner, name):
        inner = getattr(owner, name)

        def timed(*args, **kwargs):
            t = time.perf_counter()
            try:
                return inner(*args, **kwargs)
            finally:
                self.spent[name] = self.spent.get(name, 0.0) + time.perf_counter() - t
        setattr(owner, name, staticmethod(timed) if isinstance(owner.__dict__[name], staticmethod) else timed)


def engine_run(B: int, clock: Clock):
    robot, ctrl, traj, q0, qd0 = throughput.build(B, 2, torch.float32, "cpu")
    state = {"kw": dict(q0=q0, qd0=qd0, t0=0.0)}

    def run(n):
        kw = state["kw"]
        clock.spent.clear()
        t = time.perf_counter()
        res = simulate(robot, ctrl, traj, t_end=kw["t0"] + n * 1e-3, engine="numba", record=("q", "e"), **kw)
        total = time.perf_counter() - t
        state["kw"] = res.resume_kwargs()
        return total, dict(clock.spent)
    return run


def reference_run(B: int):
    robot, ctrl, traj, q0, qd0 = throughput.build(B, 2, torch.float32, "cpu")
    p, clock = ref.problem_from(robot, ctrl, traj, q0, qd0), {"t": 0.0}

    def run(n):
        t = time.perf_counter()
        ref.run(p, n, t0=clock["t"])
        clock["t"] += n * 1e-3
        return time.perf_counter() - t
    return run


def split(B: int, steps: int, rounds: int, clock: Clock) -> dict:
    eng, rk = engine_run(B, clock), reference_run(B)
    eng(2), rk(2)  # compiles (or loads) the kernels
    best = {}
    for _ in range(rounds):
        setup = eng(1)[0]
        total, parts = eng(steps)
        r = rk(steps)
        row = {"setup_us": setup * 1e6, "total": total, "kernel": parts.get("run", 0.0),
               "tables": parts.get("_tables", 0.0), "reference": r}
        row["rest"] = total - row["kernel"] - row["tables"] - setup
        for k, v in row.items():
            best[k] = min(best.get(k, v), v)
    return best


def _paper_step():
    """A ``ControlStep`` of the paper controller (B = 1, float32) and its call's arguments, off the
    reference so that the law runs; its kernel compiled (or loaded) by one call."""
    from neurofuzzy.sim.control_step import ControlStep

    _, ctrl, _, _, _ = throughput.build(1, 2, torch.float32, "cpu")
    step = ControlStep(ctrl)
    q, r = torch.full((1, 2), 0.3), torch.zeros(2)
    args = (q, q.clone(), r, r.clone(), r.clone())
    step(*args)
    return step, args


def control_step_split(calls: int) -> dict:
    """Median µs of a ``ControlStep`` call (B = 1, float32, the paper controller) and of its parts
    timed alone: the compiled kernel with its arguments ready, the check of the controller's
    version counters, the copy of the torque out and the version bump of the adapted tensors; and
    a read of ``step.diagnostics``, which a loop may do after a call."""
    step, args = _paper_step()
    ptrs = [x.data_ptr() for x in args]
    parts = {"whole call": lambda: step(*args), "kernel": lambda: step._kernel(*step._args, *ptrs),
             "version check": step._signature, "torque copy": lambda: torch.from_numpy(step._u.copy()),
             "version bump": lambda: torch.autograd.graph.increment_version(step._written),
             "reading step.diagnostics (not part of the call)": lambda: step.diagnostics}
    times = {k: [] for k in parts}
    for _ in range(calls):  # the parts alternate call by call
        for k, f in parts.items():
            t = time.perf_counter()
            f()
            times[k].append(time.perf_counter() - t)
    return {k: 1e6 * sorted(v)[len(v) // 2] for k, v in times.items()}


def control_step_between(calls: int) -> dict:
    """Median µs of a ``ControlStep`` call and of its kernel (B = 1, float32, the paper
    controller, off the reference so that the law runs) with different work done between the
    timed calls, the variants alternating in rounds of 1000 calls: ``{variant: (call, kernel)}``."""
    step, args = _paper_step()
    kernel, inside = step._kernel, []

    def timed_kernel(*a):
        t = time.perf_counter()
        out = kernel(*a)
        inside.append(time.perf_counter() - t)
        return out

    step._kernel = timed_kernel
    big = torch.randn(256, 256)
    between = {"nothing": lambda: None, "a Python loop (about 20 µs)": lambda: sum(range(300)),
               "reading step.diagnostics": lambda: step.diagnostics, "a 256×256 matmul": lambda: big @ big}
    times = {k: ([], []) for k in between}
    for _ in range(calls // 1000):
        for k, work in between.items():
            inside.clear()
            for _ in range(1000):
                t = time.perf_counter()
                step(*args)
                times[k][0].append(time.perf_counter() - t)
                work()
            times[k][1].extend(inside)
    return {k: tuple(1e6 * sorted(v)[len(v) // 2] for v in tv) for k, tv in times.items()}


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--batches", nargs="+", type=throughput._positive_int, default=[1, 16, 256])
    p.add_argument("--robot-steps", type=throughput._positive_int, default=320000,
                   help="robot-steps per timed run (control steps: this over B, at least 100; default 320000)")
    p.add_argument("--rounds", type=throughput._positive_int, default=5)
    p.add_argument("--control-step", action="store_true",
                   help="instead: the median µs of a ControlStep call and of its parts (20000 calls)")
    p.add_argument("--control-step-between", action="store_true",
                   help="instead: the median µs of a ControlStep call and its kernel with different work between "
                        "the calls (20000 calls each)")
    args = p.parse_args(argv)
    torch.set_num_threads(1)
    torch.set_grad_enabled(False)
    if args.control_step_between:
        print(f"CPU: {throughput.cpu_model()}; one thread; float32; B = 1; load average before "
              f"{os.getloadavg()[0]:.2f}  ")
        rows = control_step_between(20000)
        print(f"load average after {os.getloadavg()[0]:.2f}\n\n| between the calls | call median µs | kernel median µs |"
              "\n|---|---:|---:|")
        for k, (call, kern) in rows.items():
            print(f"| {k} | {call:.2f} | {kern:.2f} |")
        return
    if args.control_step:
        print(f"CPU: {throughput.cpu_model()}; one thread; float32; B = 1; load average before "
              f"{os.getloadavg()[0]:.2f}  ")
        split_us = control_step_split(20000)
        print(f"load average after {os.getloadavg()[0]:.2f}\n\n| part | median µs |\n|---|---:|")
        for k, v in split_us.items():
            print(f"| {k} | {v:.2f} |")
        return
    clock = Clock()
    clock.wrap(numba_engine.KernelCall, "run")
    clock.wrap(numba_engine.NumbaEngine, "_tables")
    print(f"CPU: {throughput.cpu_model()}; one thread; float32; record=(q, e); {args.robot_steps} robot-steps per run, best of "
          f"{args.rounds} alternating rounds; load average before {os.getloadavg()[0]:.2f}  ")
    steps = {B: max(100, args.robot_steps // B) for B in args.batches}
    rows = {B: split(B, steps[B], args.rounds, clock) for B in args.batches}
    print(f"load average after {os.getloadavg()[0]:.2f}\n")
    print("| B | engine ns / robot-step | kernel | tables | rest of the loop | set-up µs / call "
          "| reference ns / robot-step | kernel / reference |")
    print("|---:|---:|---:|---:|---:|---:|---:|---:|")
    for B, r in rows.items():
        ns = {k: 1e9 * r[k] / (B * steps[B]) for k in ("total", "kernel", "tables", "rest", "reference")}
        print(f"| {B} | {ns['total']:.0f} | {ns['kernel']:.0f} | {ns['tables']:.0f} | {ns['rest']:.0f} "
              f"| {r['setup_us']:.0f} | {ns['reference']:.0f} | {ns['kernel'] / ns['reference']:.2f} |")


if __name__ == "__main__":
    main()
