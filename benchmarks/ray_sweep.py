"""Robot-steps/s of the Monte Carlo scenario in process against sharded on a local Ray, and Ray's per-task cost.

What is timed is the scenario's fuzzy run (``neurofuzzy.experiments.scenarios.run`` of the Monte Carlo
preset: the adaptive controller and the no-learning ablation, ``2 × batch`` sampled robots,
numba engine): once as a plain call in this process (torch's threads, 2 here) and once
inside ``sweep.using(Sweep(RayBackend("local:N")))`` (N single-threaded workers, one shard
each), alternating, best of ``--repeats``. The sharded time includes everything the sweep
adds: splitting the batch, shipping each shard to its worker, merging the records and
writing the adapted parameters back. Ray's start and the workers' first import are timed
separately (a warm-up run), not in the rates.

Per-task overhead: a short run of the same scenario is cut into more and more shards
(``--overhead-shards``); the least-squares slope of wall time against shard count, times
the workers, is the worker time one more task costs. A shard keeps that overhead under 1 %
of its own compute when it holds at least ``100 × overhead × (robot-steps/s per worker)``
robot-steps; the script prints that size.

    python benchmarks/ray_sweep.py                 # 1000 robots × 10 periods (about a minute a run here)
    python benchmarks/ray_sweep.py --quick         # a smoke run, under a minute in all
    python benchmarks/ray_sweep.py --json          # ... and one JSON line at the end
"""
from __future__ import annotations

import argparse
import copy
import json
import os
import platform
import sys
import time

import torch

from neurofuzzy.experiments import scenarios as ex
from neurofuzzy.sim.sweep import InProcess, Sweep, using
from neurofuzzy.sim.sweep_ray import RayBackend


def _setup(batch: int, periods: float, dtype: str):
    cfg = ex.scenario_config("montecarlo", {"batch": batch, "periods": periods, "dtype": dtype})
    setup = ex.build_setup(cfg)
    controller = ex.build_fuzzy(setup, ex.paper_variants(cfg, ablation=True))
    return setup, controller, 2 * cfg.batch


def _timed(setup, controller, B, sweep) -> tuple[float, int]:
    c = copy.deepcopy(controller)  # every run starts from the same parameters
    with using(sweep):
        t0 = time.perf_counter()
        res = ex.run(setup, c, B=B)
        wall = time.perf_counter() - t0
    return wall, res.n_steps


class _Sizes(InProcess):
    """Runs shards here, as a remote backend would (compact records), and weighs what it would send."""

    remote = True

    def run(self, fn, tasks, report=None):
        import ray.cloudpickle as cloudpickle

        out = super().run(fn, tasks, report)
        self.sizes = [(task.B, len(cloudpickle.dumps(task)), len(cloudpickle.dumps(o)))
                      for task, o in zip(tasks, out)]
        return out


def _slope(xs, ys) -> float:
    mx, my = sum(xs) / len(xs), sum(ys) / len(ys)
    return sum((x - mx) * (y - my) for x, y in zip(xs, ys)) / sum((x - mx) ** 2 for x in xs)


def _empty_task_s(ray, workers: int) -> float:
    """Worker seconds of one empty Ray task (200 of them after 20 to warm up)."""
    empty = ray.remote(lambda: None)
    ray.get([empty.remote() for _ in range(20)])
    t0 = time.perf_counter()
    ray.get([empty.remote() for _ in range(200)])
    return (time.perf_counter() - t0) / 200 * workers


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--workers", type=int, default=2, help="Ray workers (local:N); default 2")
    p.add_argument("--batch", type=int, default=500, help="robots per variant (2 variants); default 500")
    p.add_argument("--periods", type=float, default=10.0, help="periods of 8 s; default 10")
    p.add_argument("--dtype", default="float64", choices=("float64", "float32"), help="default float64 (the preset's)")
    p.add_argument("--repeats", type=int, default=2, help="alternating pairs of runs; the best of each is kept")
    p.add_argument("--overhead-shards", type=int, nargs="+", default=[2, 8, 32, 64],
                   help="shard counts of the per-task overhead runs")
    p.add_argument("--overhead-batch", type=int, default=64, help="robots per variant in the overhead runs")
    p.add_argument("--overhead-periods", type=float, default=0.5, help="periods of the overhead runs")
    p.add_argument("--quick", action="store_true", help="small runs (a smoke test)")
    p.add_argument("--json", action="store_true", help="end with one JSON line")
    return p


def main(argv=None) -> int:
    args = _parser().parse_args(argv)
    if args.quick:
        args.batch, args.periods, args.repeats = 100, 1.0, 1
        args.overhead_shards, args.overhead_periods = [2, 8, 16], 0.25

    import ray

    print(f"machine: {platform.machine()}, {os.cpu_count()} cores, torch {torch.__version__}, ray {ray.__version__}, "
          f"threads in process={torch.get_num_threads()}, workers={args.workers} (1 thread each), dtype={args.dtype}")
    t0 = time.perf_counter()
    backend = RayBackend(f"local:{args.workers}")
    t_init = time.perf_counter() - t0
    with backend:
        sweep = Sweep(backend)
        setup, controller, B = _setup(args.batch, args.periods, args.dtype)
        warm_setup, warm_controller, warm_B = _setup(4, 0.05, args.dtype)
        t0 = time.perf_counter()
        _timed(warm_setup, warm_controller, warm_B, sweep)  # workers import torch and neurofuzzy, load the kernel
        t_warm = time.perf_counter() - t0
        print(f"ray.init (local:{args.workers}): {t_init:.2f} s; first sharded run (workers start, import, load "
              f"the kernel): {t_warm:.2f} s")
        rows = {"in process": [], f"ray local:{args.workers}": []}
        n_steps = 0
        for _ in range(args.repeats):
            for name, sw in zip(rows, (None, sweep)):
                wall, n_steps = _timed(setup, controller, B, sw)
                rows[name].append(wall)
        work = B * n_steps
        print(f"\nMonte Carlo scenario, fuzzy run: B = {B} robots (2 variants × {args.batch}), {args.periods:g} periods "
              f"= {n_steps} control steps, {work:.3g} robot-steps; best of {args.repeats}\n")
        print("| run | wall s | robot-steps/s | vs in process |")
        print("|---|---:|---:|---:|")
        best = {name: min(w) for name, w in rows.items()}
        base = work / best["in process"]
        for name, wall in best.items():
            rate = work / wall
            print(f"| {name} | {wall:.1f} | {rate:.3g} | {rate / base - 1:+.1%} |")
        ray_rate = work / best[f"ray local:{args.workers}"]

        o_setup, o_controller, o_B = _setup(args.overhead_batch, args.overhead_periods, args.dtype)
        walls = []
        for k in args.overhead_shards:
            sw = Sweep(backend, shards=k)
            walls.append(min(_timed(o_setup, o_controller, o_B, sw)[0] for _ in range(3)))
        per_task = _slope(args.overhead_shards, walls) * args.workers
        t_empty = _empty_task_s(ray, args.workers)
        sizes = _Sizes()
        _timed(o_setup, o_controller, o_B, Sweep(sizes, shards=args.workers))
        robots = sum(b for b, _, _ in sizes.sizes)
        out_kib = sum(o for _, o, _ in sizes.sizes) / robots / 1024
        back_kib = sum(r for _, _, r in sizes.sizes) / robots / 1024
        cfg = o_setup.cfg
        per_worker = ray_rate / args.workers
        min_steps = 100 * per_task * per_worker
        print(f"\nPer-task overhead: B = {o_B} robots, {args.overhead_periods:g} periods, cut into "
              f"{', '.join(map(str, args.overhead_shards))} shards (best of 3 each)\n")
        print("| shards | wall s |")
        print("|---:|---:|")
        for k, w in zip(args.overhead_shards, walls):
            print(f"| {k} | {w:.3f} |")
        print(f"\nslope × workers: {per_task * 1e3:.1f} ms of worker time per task (an empty Ray task: "
              f"{t_empty * 1e3:.2f} ms); at {per_worker:.3g} robot-steps/s per worker a shard needs at least "
              f"{min_steps:.3g} robot-steps (e.g. {min_steps / n_steps:.0f} robots over "
              f"{args.periods:g} periods) to keep it under 1 %")
        print(f"transfer per robot ({args.dtype}): {out_kib:.1f} KiB to its worker (controller, robot, state); "
              f"{back_kib:.1f} KiB back for {o_setup.t_end:g} s simulated at record_every = {cfg.record_every} "
              f"(records, adapted parameters)")
    if args.json:
        print(json.dumps({"workers": args.workers, "B": B, "n_steps": n_steps, "dtype": args.dtype,
                          "ray_init_s": t_init, "warmup_s": t_warm, "walls": rows,
                          "rate_in_process": base, "rate_ray": ray_rate, "overhead_fraction": 1 - ray_rate / base,
                          "overhead_shards": args.overhead_shards, "overhead_walls": walls,
                          "per_task_s": per_task, "empty_task_s": t_empty, "min_shard_robot_steps": min_steps,
                          "kib_per_robot_out": out_kib, "kib_per_robot_back": back_kib,
                          "back_simulated_s": o_setup.t_end}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
