"""Throughput of the full paper controller (and of the baselines) on B uncertain robots.

The setup is the paper's (Sec. 6): 256 rules (n = 2), adaptation on with dead-zone,
projection and the symmetric law, RK4 plant under zero-order hold, 1 ms control
period; every robot has its own ±20 % masses and inertias. Each configuration runs
``simulate(..., engine=...)`` and is compared with the plain-NumPy reference loop of
ONE robot (``neurofuzzy.testing``) measured in the same process.

Usage::

    python benchmarks/throughput.py                       # full table, float32: numba, fused, compile
    python benchmarks/throughput.py --quick --json        # < 60 s, JSON line last
    python benchmarks/throughput.py --dtype float64 --engines numba fused
    python benchmarks/throughput.py --n 3 --engines numba --batches 1 16 256   # 4096 rules (PlanarArm)
    python benchmarks/throughput.py --scaling             # markdown cost-growth tables (n = 2, 3, 4)
    python benchmarks/throughput.py --baselines           # PD, PID, computed torque, Slotine-Li against the fuzzy controller
    python benchmarks/throughput.py --roofline            # fraction of the machine's float32 matmul rate reached
    python benchmarks/throughput.py --law-cost --engines numba --batches 256 --threads 1   # share of a step that is the law
    python benchmarks/throughput.py --reference --threads 1   # against benchmarks/reference_kernel.py, with the targets
    python benchmarks/throughput.py --latency             # ControlStep µs per call, float32 and float64, with the targets
    python benchmarks/throughput.py --device cuda --batches 1 4096 65536 1000000   # fused + compile

Engines are names of ``neurofuzzy.sim.engines.ENGINES``.

Timings are of whole ``simulate`` calls (controller, adaptation, the RK4 plant and the
recording of every step) divided by their control steps; each run is sized to about
0.25 s and the best of two is kept (``--rounds N``: the engines alternate N times at each B,
and each keeps its best round). ``--record-cost`` compares recording every step with
recording only the first: the median ratio over seven back-to-back pairs of runs;
``--stats-cost`` compares the same way a run with the per-period step statistics
(``stats_period``, one period of the trajectory) with one without; ``--law-cost`` a run
without the adaptation law (``adapt=False``: torque and plant only) with one with it.

``--reference`` times, alternating round after round at each B (best of ``--rounds``, each run
sized to about ``--seconds``, the best of two kept), the reference kernel
(``benchmarks/reference_kernel.py``: same math, fast-math, records q and e; one thread per robot
slice, ``min(threads, B)`` threads), the engine with ``record=("q", "e")`` and the engine with its
full record, on the same problem, and prints their robot-steps/s, the ratios and whether each
meets its target (``REFERENCE_TARGETS``). ``--latency`` prints ``ControlStep``'s median and 99th
percentile µs per call in float32 and float64 against ``LATENCY_TARGETS``. Both headers name the
CPU model (``/proc/cpuinfo``), whether it has AVX-512, numba's vector width, the threads and the
load average.

``--json`` prints one line as the last output:
``{"numpy_loop_steps_per_s": …, "batched": {"<B>": {"robot_steps_per_s": …, "us_per_step": …}},
"dtype": …, "compile": …, "threads": …}`` (for the fastest engine of each B, or the one engine given).
"""
from __future__ import annotations

import argparse
import copy
import json
import os
import platform
import statistics
import sys
import time

sys.path.insert(0, os.path.join(os.path.dirname(__file__), ".."))

import torch  # noqa: E402

from neurofuzzy import (AdaptiveFuzzyController, ComputedTorqueController, Gaussian, PaperTrajectory, PDController,  # noqa: E402
                        PIDController, PlanarArm, SinusoidTrajectory, SlotineLiController, TwoLinkArm, make_robot,
                        simulate)
from neurofuzzy.sim.engines import vector_width  # noqa: E402
from neurofuzzy.sim.engines import ENGINES  # noqa: E402
from neurofuzzy.testing import numpy_plant  # noqa: E402
from neurofuzzy.testing.numpy_controller import NumpyFuzzyController  # noqa: E402

Q0 = {2: (-1.5, -1.2), 3: (-1.5, -1.2, 0.3), 4: (-1.5, -1.2, 0.3, 0.2)}
#: Multiplications and additions of one robot-step of the algorithm, counted by hand (n = 2,
#: m = 256): 14 930 in the controller (memberships, firing, 14 dot products, the law's update) and
#: 224 in the RK4 plant.
FLOPS_PER_ROBOT_STEP = 15_154
BASELINES = ("pd", "pid", "ct", "ct_integral", "slotine_li")


def build(B: int, n: int, dtype, device, seed: int = 0, controller: str = "fuzzy"):
    """Robots, controller, trajectory and initial state for one configuration."""
    g = torch.Generator().manual_seed(seed)
    if controller == "one_rule" and n != 2:
        raise ValueError(f"the one-rule controller is the n = 2 benchmark's, got n = {n}")
    if controller not in ("fuzzy", "one_rule"):
        robot = TwoLinkArm.paper_true("paper", dtype=dtype).sample_uncertain(B, generator=g)
        nominal = TwoLinkArm.paper_nominal("paper", dtype=dtype)
        ctrl = {"pd": lambda: PDController(2, batch_shape=(B,), dtype=dtype),
                "pid": lambda: PIDController(2, ki=2000.0, batch_shape=(B,), dtype=dtype),
                "ct": lambda: ComputedTorqueController(nominal, batch_shape=(B,)),
                "ct_integral": lambda: ComputedTorqueController(nominal, ki=100.0, batch_shape=(B,)),
                "slotine_li": lambda: SlotineLiController(nominal, batch_shape=(B,))}[controller]()
        traj = PaperTrajectory(dtype=dtype)
        q0 = torch.tensor([Q0[2]] * B, dtype=dtype, device=device)
        return robot.to(device), ctrl.to(device), traj.to(device), q0, torch.zeros_like(q0)
    if n == 2:
        robot = TwoLinkArm.paper_true("paper", dtype=dtype).sample_uncertain(B, generator=g)
        # "one_rule": one Gaussian label per input (m = 1), the per-robot work outside the rule loops
        labels = (Gaussian(4, centres=[0.0], widths=1.0, dtype=dtype)
                  if controller == "one_rule" else None)
        ctrl = AdaptiveFuzzyController(2, batch_shape=(B,), dtype=dtype, d0=0.05, radius=470.0, validate=False,
                                       membership=labels)
        nominal = TwoLinkArm.paper_nominal("paper", dtype=dtype)
        traj = PaperTrajectory(dtype=dtype)
        ctrl.initialize_least_squares_(nominal, traj, period=8.0, generator=torch.Generator().manual_seed(seed))
    else:
        robot = (make_robot("planar3", dtype=dtype) if n == 3 else
                 PlanarArm(n, masses=[1.0, 6.0, 1.0, 0.5], lengths=[1.0, 0.8, 0.4, 0.3], armature=[5.0, 5.0, 1.0, 0.5],
                           dtype=dtype)).sample_uncertain(B, generator=g)
        inf = float("inf")
        w = [[0.005 if i == 0 else 0.0025, inf] + [3000.0 if k == i else 2000.0 for k in range(n)] for i in range(n)]
        ctrl = AdaptiveFuzzyController(n, batch_shape=(B,), dtype=dtype, d0=0.05, radius=470.0, validate=False,
                                       adaptation_weights=w)
        traj = SinusoidTrajectory([[0.3]] * (n - 1) + [[0.2]], [[1.5]] * n, dtype=dtype)
    ctrl.randomize_consequents_(generator=torch.Generator().manual_seed(seed + 1))
    robot, ctrl, traj = robot.to(device), ctrl.to(device), traj.to(device)
    q0 = torch.tensor([Q0[n]] * B, dtype=dtype, device=device)
    return robot, ctrl, traj, q0, torch.zeros_like(q0)


def _sync(device):
    if str(device).startswith("cuda"):
        torch.cuda.synchronize()


def time_config(B, n, dtype, device, engine, steps, record_every=(1,), target_s=0.25, reps=2, controller="fuzzy",
                variants=None):
    """Seconds per control step of ``simulate`` for each ``record_every`` (steady state;
    compile time reported apart); or, with ``variants`` (``{label: simulate keyword
    arguments}``), for each variant, recording every step, by label.

    After the warm-up, two short runs (5 and 25 control periods) give the cost of one
    more period, without ``simulate``'s per-call set-up; the timed runs are sized from it
    to about ``target_s`` each (at least 5 and at most ``steps`` periods), so the set-up
    is a small share of what is timed. The settings in ``record_every``
    alternate ``reps`` times on the same robots and controller. Returns every run's
    seconds per step, by setting (the caller keeps the best, or pairs them up)."""
    robot, ctrl, traj, q0, qd0 = build(B, n, dtype, device, controller=controller)
    cp = 1e-3
    t = time.perf_counter()
    res = simulate(robot, ctrl, traj, q0, qd0, t_end=2 * cp, engine=engine)  # warm-up (compiles)
    _sync(device)
    warm = time.perf_counter() - t
    kw = res.resume_kwargs()
    probe = {}
    for n_probe in (5, 25):
        t = time.perf_counter()
        res = simulate(robot, ctrl, traj, t_end=kw["t0"] + n_probe * cp, engine=engine, **kw)
        _sync(device)
        probe[n_probe] = time.perf_counter() - t
        kw = res.resume_kwargs()
    per_step = max((probe[25] - probe[5]) / 20, probe[25] / 25 / 100)  # guard against noise below zero
    steps = max(5, min(steps, int(target_s / per_step)))
    if variants is None:
        variants = {r: {"record_every": r} for r in record_every}
    for options in variants.values():  # warm-up of each variant (its compiled kernels)
        simulate(copy.deepcopy(robot), copy.deepcopy(ctrl), traj, t_end=kw["t0"] + 2 * cp, engine=engine,
                 **options, **kw)
    runs = {r: [] for r in variants}
    for _ in range(reps):
        for r, options in variants.items():
            t = time.perf_counter()
            res = simulate(robot, ctrl, traj, t_end=kw["t0"] + steps * cp, engine=engine, **options, **kw)
            _sync(device)
            runs[r].append((time.perf_counter() - t) / steps)
            kw = res.resume_kwargs()
    assert not bool(res.diverged.any()), "benchmark run diverged"
    return runs, warm, ctrl, robot


def state_bytes_per_robot(robot, ctrl, B, engine):
    """Bytes per robot of the per-robot tensors a step uses: the controller's parameters and
    buffers (θ including α, P, R⁻¹, ...), the robot's buffers, and the fused/compiled
    engines' ω work buffer of the symmetric law (the numba kernels need none)."""
    total = 0
    for mod in (ctrl, robot):
        for x in list(mod.parameters()) + list(mod.buffers()):
            if x.dim() and x.shape[0] == B:
                total += x.numel() * x.element_size()
    if engine in ("fused", "compile") and getattr(ctrl, "symmetric", False):
        om = ctrl.defuzzification.omega
        total += om.numel() * om.element_size()
    return total / B


def numpy_loop_steps_per_s(seconds: float = 3.0) -> float:
    """Control steps/s of the plain-NumPy reference (one robot, same controller and RK4 plant)."""
    c = AdaptiveFuzzyController(2, batch_shape=(1,), dtype=torch.float64, d0=0.05, radius=470.0, validate=False)
    c.randomize_consequents_(generator=torch.Generator().manual_seed(1))
    th = c.theta[0]
    ref = NumpyFuzzyController(th[:, 0].numpy(), th[:, 1].numpy(), th[:, 2:].numpy(), c.defuzzification.bias[0].numpy(),
                               c.P.reshape(-1, 2, 2, 2)[0].numpy(), c.r_inv.reshape(-1, 2, 4)[0].numpy(), (100.0, 65.0), d0=c.d0, radius=c.radius,
                               eps_star=c.eps_star, symmetric=True)
    dyn = numpy_plant.make_dynamics(
        lambda q, qd: numpy_plant.two_link_terms(q, qd, TwoLinkArm.true_parameters(), "paper"),
        numpy_plant.paper_disturbance)

    def control(t, q, qd, qr, qdr, qddr):
        u = ref.torque(q, qd, qr, qdr, qddr)[0]
        ref.adapt(q, qd, qr, qdr, qddr, u, 1e-3)
        return u

    steps, t0 = 0, time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        numpy_plant.simulate_numpy(dyn, control, numpy_plant.paper_reference, [-1.5, -1.2], [0.0, 0.0],
                                   t_end=0.02, t0=0.0)
        steps += 20
    return steps / (time.perf_counter() - t0)


def control_step_latency(dtype, calls: int = 20000) -> dict:
    """µs per ``ControlStep`` call (B = 1: torque and one adaptation step, no plant): median,
    99th percentile and maximum over ``calls`` calls. The state wanders ±1 rad around the
    reference, so that the law runs outside the dead-zone; the shares of calls outside it and
    projecting are returned too."""
    from neurofuzzy.sim.control_step import ControlStep

    _, ctrl, traj, _, _ = build(1, 2, dtype, "cpu")
    step = ControlStep(ctrl)
    t = torch.arange(calls, dtype=torch.float64) * 1e-3
    ref = traj(t.to(dtype))  # (calls, 2) each
    off = torch.sin(torch.stack((3 * t, 5 * t), -1)).to(dtype)
    q, qd = (ref.q + off).unsqueeze(1), (ref.qd + off).unsqueeze(1)  # (calls, 1, 2)
    step(q[0], qd[0], ref.q[0], ref.qd[0], ref.qdd[0])  # the first call compiles (or loads) the kernel: not timed
    times, outside, projecting = [], 0, 0
    for k in range(calls):
        a, b, r0, r1, r2 = q[k], qd[k], ref.q[k], ref.qd[k], ref.qdd[k]
        t0 = time.perf_counter()
        step(a, b, r0, r1, r2)
        times.append(time.perf_counter() - t0)
        d = step.diagnostics
        outside += not bool(d["in_dead_zone"][0])
        projecting += bool(d["projecting"][0])
    times.sort()
    return {"median_us": times[calls // 2] * 1e6, "p99_us": times[int(0.99 * calls)] * 1e6, "max_us": times[-1] * 1e6,
            "calls": calls, "outside_dead_zone": outside / calls, "projecting": projecting / calls}


def run_table(args):
    device = torch.device(args.device)
    dtype = {"float32": torch.float32, "float64": torch.float64}[args.dtype]
    np_sps = numpy_loop_steps_per_s(1.0 if args.quick else 3.0)
    rows, best = {}, {}
    # the engines alternate, round after round, at each B: a drift of the machine hits them alike
    for B, _, engine in ((B, rnd, e) for B in args.batches for rnd in range(args.rounds) for e in args.engines):
        if engine == "numba" and device.type != "cpu":
            print(f"B={B:>7} {engine:>8}: skipped (the {engine} kernel runs on the CPU)")
            continue
        if str(device).startswith("cuda"):
            torch.cuda.reset_peak_memory_stats()
            base = torch.cuda.memory_allocated()
        recs = (1, 10**9) if args.record_cost and engine != "eager" else (1,)
        variants = None
        if args.stats_cost and engine in ("eager", "numba"):
            variants = {1: {}, "stats": {"stats_period": PaperTrajectory.period}}
        elif args.law_cost:
            variants = {1: {}, "no law": {"adapt": False}}
        pairs = len(recs) > 1 or variants is not None
        runs, warm, ctrl, robot = time_config(B, args.n, dtype, device, engine, args.steps, record_every=recs,
                                              target_s=args.seconds / (2 if pairs else 1),
                                              reps=7 if pairs else 2, variants=variants)
        sec = min(runs[1])
        # Peak memory per robot only where the allocator counts it (CUDA); a CPU process's
        # peak RSS says little about one configuration.
        peak = (torch.cuda.max_memory_allocated() - base) / B if str(device).startswith("cuda") else None
        # record cost: median over back-to-back pairs (robust to the machine's drifts)
        rec = f"{100 * (statistics.median(a / b for a, b in zip(runs[1], runs[10**9])) - 1):+.1f}%" \
            if len(recs) > 1 else ""
        if variants is not None:  # the statistics' or the law's cost: median over back-to-back pairs, as the record's
            other = next(k for k in variants if k != 1)
            rec = f"{other} {100 * (statistics.median(a / b for a, b in zip(runs[other], runs[1])) - 1):+.1f}%"
        sb = state_bytes_per_robot(robot, ctrl, B, engine)
        r = {"B": B, "engine": engine, "us_per_step": sec * 1e6, "robot_steps_per_s": B / sec,
             "x_numpy": B / sec / np_sps, "warmup_s": warm, "state_bytes_per_robot": sb,
             "peak_bytes_per_robot": peak, "record_cost": rec}
        if (B, engine) not in rows or r["robot_steps_per_s"] > rows[B, engine]["robot_steps_per_s"]:
            rows[B, engine] = r  # the best round
        if B not in best or r["robot_steps_per_s"] > best[B]["robot_steps_per_s"]:
            best[B] = r
        print(f"B={B:>7} {engine:>8}: {r['us_per_step']:10.1f} us/step {r['robot_steps_per_s']:12.0f} "
              f"robot-steps/s  {r['x_numpy']:8.1f}x numpy  warm-up {warm:5.1f} s  "
              f"state {sb / 1024:.1f} KiB/robot"
              + (f"  peak {peak / 1024:.1f} KiB/robot" if peak is not None else "") + f" {rec}", flush=True)
        del ctrl, robot
    print()
    print(f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores, torch "
          f"{torch.__version__}, threads={torch.get_num_threads()}, device={device}, dtype={args.dtype}, n={args.n}, "
          f"numba vectors: {vector_width.describe()}")
    print(f"NumPy reference loop (1 robot): {np_sps:.0f} steps/s")
    latency = None
    if device.type == "cpu" and args.n == 2 and not args.no_control_step:
        latency = control_step_latency(dtype)
        print(f"ControlStep, B = 1 (neurofuzzy.sim.control_step: torque + one adaptation step per call, no plant), "
              f"{latency['calls']} calls: median {latency['median_us']:.1f} µs, 99th percentile "
              f"{latency['p99_us']:.1f} µs, max {latency['max_us']:.1f} µs; the law ran outside the dead-zone in "
              f"{100 * latency['outside_dead_zone']:.0f} % of the calls and projected in "
              f"{100 * latency['projecting']:.0f} %  ")
    print("| B | engine | µs / step | robot-steps/s | × NumPy loop | state KiB/robot | record cost |")
    print("|---:|---|---:|---:|---:|---:|---:|")
    for r in rows.values():
        print(f"| {r['B']} | {r['engine']} | {r['us_per_step']:.1f} | {r['robot_steps_per_s']:.3g} | "
              f"{r['x_numpy']:.3g} | {r['state_bytes_per_robot'] / 1024:.1f} | {r['record_cost'] or '–'} |")
    if args.json:
        out = {"numpy_loop_steps_per_s": np_sps, "numba_512_bit_vectors": vector_width.in_use(),
               "batched": {str(B): {"robot_steps_per_s": r["robot_steps_per_s"], "us_per_step": r["us_per_step"],
                                    "engine": r["engine"], "state_bytes_per_robot": r["state_bytes_per_robot"],
                                    "peak_bytes_per_robot": r["peak_bytes_per_robot"]} for B, r in best.items()},
               "dtype": args.dtype, "compile": "compile" in args.engines, "threads": torch.get_num_threads(),
               "device": str(device), "n": args.n, "control_step": latency}
        print(json.dumps(out))


def run_scaling(args):
    """Markdown tables: µs per step against B (through cache sizes) and against the rule count."""
    device = torch.device(args.device)
    dtype = {"float32": torch.float32, "float64": torch.float64}[args.dtype]
    eng = args.engines[-1]
    print(f"Time per control step, {args.dtype}, threads={torch.get_num_threads()}, "
          f"{os.cpu_count()} cores\n")
    print("| n | rules m | engine | B | θ MiB (all robots) | µs / step | ns / robot-step | ns / (robot·rule) |")
    print("|---:|---:|---|---:|---:|---:|---:|---:|")
    n3_max = 4096 if eng == "numba" else 256  # θ of 4096 rules is 192 KiB a robot (float32)
    sizes = [(2, args.batches), (3, [b for b in args.batches if b <= n3_max])]
    if eng == "numba":
        sizes.append((4, [1]))  # 65536 rules, 5 MiB of θ a robot (float32): the real-time question at 1 kHz
    for n, batches in sizes:
        m = 4 ** (2 * n)
        for B in batches:
            runs, _, ctrl, _ = time_config(B, n, dtype, device, eng, args.steps, target_s=args.seconds)
            sec = min(runs[1])
            theta_mib = B * n * (1 + n) * m * torch.finfo(dtype).bits / 8 / 2**20
            print(f"| {n} | {m} | {eng} | {B} | {theta_mib:.2f} | {sec * 1e6:.1f} | {sec * 1e9 / B:.0f} | "
                  f"{sec * 1e9 / B / m:.2f} |", flush=True)


def matmul_gflops(size: int = 2048, seconds: float = 2.0) -> float:
    """The machine's float32 matmul rate (GFLOP/s, 2 size³ per product), best of repeated products,
    with torch's threads as set."""
    a = torch.randn(size, size)
    b = torch.randn(size, size)
    a @ b
    best = 0.0
    t_end = time.perf_counter() + seconds
    while time.perf_counter() < t_end:
        t = time.perf_counter()
        a @ b
        best = max(best, 2 * size ** 3 / (time.perf_counter() - t) / 1e9)
    return best


def run_baselines(args):
    """Robot-steps/s of every baseline against the adaptive controller, same robots and engine."""
    dtype = {"float32": torch.float32, "float64": torch.float64}[args.dtype]
    eng = args.engines[0]
    print(f"Baselines and the fuzzy controller, {args.dtype}, engine={eng}, threads={torch.get_num_threads()}, "
          f"{os.cpu_count()} cores\n")
    print("| controller | B | µs / step | robot-steps/s |")
    print("|---|---:|---:|---:|")
    out = {}
    for name in ("fuzzy",) + BASELINES:
        for B in args.batches:
            runs, _, _, _ = time_config(B, 2, dtype, "cpu", eng, args.steps, target_s=args.seconds, controller=name)
            sec = min(runs[1])
            out[f"{name}/{B}"] = B / sec
            print(f"| {name} | {B} | {sec * 1e6:.1f} | {B / sec:.3g} |", flush=True)
    if args.json:
        print(json.dumps({"baselines_robot_steps_per_s": out, "engine": eng, "dtype": args.dtype}))


def run_roofline(args):
    """Robot-steps/s of the adaptive controller against the machine's float32 matmul rate."""
    gf = matmul_gflops()
    bound = gf * 1e9 / FLOPS_PER_ROBOT_STEP
    print(f"float32 matmul 2048×2048: {gf:.1f} GFLOP/s, threads={torch.get_num_threads()}; "
          f"{FLOPS_PER_ROBOT_STEP} flops per robot-step (n = 2, m = 256) → roofline {bound:.3g} robot-steps/s\n")
    print("| engine | B | controller | rules m | robot-steps/s | fraction of the roofline |")
    print("|---|---:|---|---:|---:|---:|")
    out, one = {}, {}
    for eng in args.engines:
        for B in args.batches:
            for controller, m, into in (("fuzzy", 256, out), ("one_rule", 1, one)):
                runs, _, _, _ = time_config(B, 2, torch.float32, "cpu", eng, args.steps, target_s=args.seconds,
                                            reps=2 * args.rounds, controller=controller)  # best of 2 × --rounds
                rate = B / min(runs[1])
                into[f"{eng}/{B}"] = rate / bound
                print(f"| {eng} | {B} | {controller} | {m} | {rate:.3g} | {rate / bound:.2f} |", flush=True)
    if args.json:
        print(json.dumps({"matmul_gflops": gf, "roofline_robot_steps_per_s": bound, "fraction": out,
                          "one_rule_fraction": one}))


#: The reference comparison's targets: the engine's robot-steps/s over the reference kernel's.
REFERENCE_TARGETS = {"q_e": 1.0, "full": 0.85}


def cpu_model() -> str:
    """The CPU's model name (the first ``model name`` of ``/proc/cpuinfo``) and whether it has
    AVX-512 (the ``avx512f`` flag)."""
    name, avx512 = None, False
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name") and name is None:
                    name = line.split(":", 1)[1].strip()
                elif line.startswith("flags"):
                    avx512 = avx512 or "avx512f" in line.split()
    except OSError:
        pass
    return f"{name or platform.processor() or platform.machine()}, AVX-512 {'yes' if avx512 else 'no'}"


def _sized(run_steps, target_s: float, most: int) -> int:
    """Steps per timed run: about ``target_s`` from the cost of one more step (runs of 5 and 25)."""
    t = time.perf_counter()
    run_steps(5)
    t5 = time.perf_counter() - t
    t = time.perf_counter()
    run_steps(25)
    t25 = time.perf_counter() - t
    per_step = max((t25 - t5) / 20, t25 / 25 / 100)
    return max(5, min(most, int(target_s / per_step)))


def _reference_runner(B, dtype, threads):
    """``run(steps) -> seconds`` of the reference kernel on the benchmark's problem for B robots."""
    import numba
    import reference_kernel as ref

    robot, ctrl, traj, q0, qd0 = build(B, 2, dtype, "cpu")
    p = ref.problem_from(robot, ctrl, traj, q0, qd0)
    nt = min(threads, B)
    clock = {"t": 0.0}

    def run(steps):
        if nt > 1:
            numba.set_num_threads(nt)
        t = time.perf_counter()
        ref.run(p, steps, t0=clock["t"], parallel=nt > 1)
        clock["t"] += steps * 1e-3
        return time.perf_counter() - t
    return run


def _engine_runner(B, dtype, record):
    """``run(steps) -> seconds`` of ``simulate(..., engine="numba", record=record)``, resuming each time."""
    robot, ctrl, traj, q0, qd0 = build(B, 2, dtype, "cpu")
    state = {"kw": dict(q0=q0, qd0=qd0, t0=0.0)}

    def run(steps):
        kw = state["kw"]
        t = time.perf_counter()
        res = simulate(robot, ctrl, traj, t_end=kw["t0"] + steps * 1e-3, engine="numba", record=record, **kw)
        sec = time.perf_counter() - t
        assert not bool(res.diverged.any()), "benchmark run diverged"
        state["kw"] = res.resume_kwargs()
        return sec
    return run


def run_reference(args):
    """The engine against ``benchmarks/reference_kernel.py``: robot-steps/s of the reference, of the
    engine with ``record=("q", "e")`` and with full recording, alternating in one run (best of
    ``--rounds``), and their ratios against the targets."""
    dtype = {"float32": torch.float32, "float64": torch.float64}[args.dtype]
    threads = torch.get_num_threads()
    kinds = (("reference", None), ("q_e", ("q", "e")), ("full", None))
    print(f"CPU: {cpu_model()}; numba vectors: {vector_width.describe()}; threads={threads}; dtype={args.dtype}; "
          f"load average before the run {os.getloadavg()[0]:.2f}  ")
    best = {}
    for B in args.batches:
        runners = {k: (_reference_runner(B, dtype, threads) if k == "reference" else _engine_runner(B, dtype, rec))
                   for k, rec in kinds}
        for r in runners.values():
            r(2)  # compiles (or loads) the kernels
        steps = {k: _sized(r, args.seconds, args.steps) for k, r in runners.items()}
        for _ in range(args.rounds):
            for k, r in runners.items():  # alternating, round after round
                rate = B * steps[k] / min(r(steps[k]) for _ in range(2))
                best[B, k] = max(best.get((B, k), 0.0), rate)
        print(f"B={B:>5}: " + "  ".join(f"{k} {best[B, k]:.3g}" for k, _ in kinds) + " robot-steps/s", flush=True)
    print(f"\nload average after the run {os.getloadavg()[0]:.2f}; targets: record=(\"q\", \"e\") ≥ "
          f"{REFERENCE_TARGETS['q_e']:.2f}× the reference, full recording ≥ {REFERENCE_TARGETS['full']:.2f}×\n")
    print("| B | reference robot-steps/s | engine, record=(q, e) | engine, full record | (q, e) / reference "
          "| target met | full / reference | target met |")
    print("|---:|---:|---:|---:|---:|---|---:|---|")
    out = {}
    for B in args.batches:
        r0 = best[B, "reference"]
        ratio = {k: best[B, k] / r0 for k in REFERENCE_TARGETS}
        met = {k: "met" if ratio[k] >= REFERENCE_TARGETS[k] else "not met" for k in REFERENCE_TARGETS}
        out[str(B)] = {"reference": r0, "q_e": best[B, "q_e"], "full": best[B, "full"], "ratios": ratio}
        print(f"| {B} | {r0:.3g} | {best[B, 'q_e']:.3g} | {best[B, 'full']:.3g} | {ratio['q_e']:.2f} | {met['q_e']} "
              f"| {ratio['full']:.2f} | {met['full']} |")
    if args.json:
        print(json.dumps({"reference": out, "threads": threads, "dtype": args.dtype, "cpu": cpu_model()}))


#: ``ControlStep``'s latency targets (µs per call, B = 1, the paper controller).
LATENCY_TARGETS = {"median_us": 10.0, "p99_us": 30.0}


def run_latency(args):
    """``ControlStep`` latency (B = 1, the paper controller, torque and one adaptation step a call)
    in float32 and float64: median, 99th percentile and maximum µs per call against the targets."""
    print(f"CPU: {cpu_model()}; numba vectors: {vector_width.describe()}; threads={torch.get_num_threads()}; "
          f"load average before the run {os.getloadavg()[0]:.2f}  ")
    rows = {name: control_step_latency(dtype) for name, dtype in (("float32", torch.float32),
                                                                 ("float64", torch.float64))}
    print(f"load average after the run {os.getloadavg()[0]:.2f}; targets: median ≤ "
          f"{LATENCY_TARGETS['median_us']:.0f} µs, 99th percentile ≤ {LATENCY_TARGETS['p99_us']:.0f} µs\n")
    print("| dtype | calls | median µs | target met | 99th percentile µs | target met | max µs | outside the dead-zone |")
    print("|---|---:|---:|---|---:|---|---:|---:|")
    for name, r in rows.items():
        met = {k: "met" if r[k] <= v else "not met" for k, v in LATENCY_TARGETS.items()}
        print(f"| {name} | {r['calls']} | {r['median_us']:.1f} | {met['median_us']} | {r['p99_us']:.1f} | "
              f"{met['p99_us']} | {r['max_us']:.1f} | {100 * r['outside_dead_zone']:.0f} % |")
    if args.json:
        print(json.dumps({"control_step": rows}))


def _positive_int(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a positive whole number, got {text!r}") from None
    if v < 1:
        raise argparse.ArgumentTypeError(f"must be a positive whole number, got {v}")
    return v


def _positive_float(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a positive number, got {text!r}") from None
    if not v > 0 or v == float("inf"):
        raise argparse.ArgumentTypeError(f"must be a positive finite number, got {text}")
    return v


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--quick", action="store_true", help="finish in under 60 s (fewer batches and steps)")
    p.add_argument("--json", action="store_true", help="print one JSON line last")
    p.add_argument("--device", default="cpu")
    p.add_argument("--dtype", default="float32", choices=("float32", "float64"))
    p.add_argument("--compile", action="store_true", help="also (only, with --engines unset) torch.compile")
    p.add_argument("--engines", nargs="+", default=None, choices=tuple(ENGINES),
                   help="default: numba fused compile (--quick: numba fused); --scaling times the last "
                        "one, --baselines the first")
    p.add_argument("--batches", nargs="+", type=_positive_int, default=None)
    p.add_argument("--n", "--rules", dest="n", type=int, default=2, choices=(2, 3),
                   help="joints: n = 2 gives 256 rules, n = 3 gives 4096")
    p.add_argument("--steps", type=_positive_int, default=200000,
                   help="most timed control steps per run (each run is sized to about 0.25 s)")
    p.add_argument("--threads", type=_positive_int, default=None)
    p.add_argument("--rounds", type=_positive_int, default=1,
                   help="time every engine this many times at each B, alternating, and keep each one's best")
    p.add_argument("--record-cost", action="store_true",
                   help="also time without recording (record cost column: every step recorded against only "
                        "the first; median over seven back-to-back pairs of runs)")
    p.add_argument("--scaling", action="store_true", help="print the cost-growth tables (markdown)")
    p.add_argument("--seconds", type=_positive_float, default=None,
                   help="length of each timed run (default 0.25; --quick 0.05)")
    p.add_argument("--baselines", action="store_true", help="PD, PID, computed torque (with and without integral "
                   "action) and Slotine-Li against the fuzzy controller, on the first engine")
    p.add_argument("--roofline", action="store_true",
                   help="measure float32 matmul GFLOP/s and the fraction of it the adaptive controller reaches")
    p.add_argument("--stats-cost", action="store_true",
                   help="compare runs with the per-period step statistics (stats_period) with runs without")
    p.add_argument("--law-cost", action="store_true",
                   help="compare runs with the adaptation law (adapt=True) with runs without it (adapt=False)")
    p.add_argument("--no-control-step", action="store_true", help="skip the ControlStep latency line")
    p.add_argument("--latency", action="store_true",
                   help="ControlStep latency in float32 and float64 (median, 99th percentile) with the targets")
    p.add_argument("--reference", action="store_true",
                   help="the numba engine (record=(q, e) and full) against benchmarks/reference_kernel.py, with "
                        "the targets (default batches 1 16 256 4096)")
    args = p.parse_args(argv)
    if args.stats_cost and args.law_cost:
        p.error("--stats-cost and --law-cost are one comparison each: give one of them")
    if args.seconds is None:
        args.seconds = 0.05 if args.quick else 0.25
    if args.threads:
        torch.set_num_threads(args.threads)
    torch.set_grad_enabled(False)
    if args.engines is None:
        args.engines = ["numba", "fused", "compile"] if args.compile or not args.quick else ["numba", "fused"]
        if args.device.startswith("cuda"):  # the CPU kernels
            args.engines = [e for e in args.engines if e != "numba"]
    if args.batches is None and args.reference:
        args.batches = [1, 16, 256, 4096]
    if args.batches is None:
        if args.device.startswith("cuda"):
            args.batches = [1, 16, 256, 4096, 16384, 65536, 262144, 1000000]
        elif args.quick:
            args.batches = [1, 16, 256, 4096]
        else:
            args.batches = [1, 16, 256, 4096, 16384]
    if args.latency:
        run_latency(args)
    elif args.reference:
        run_reference(args)
    elif args.scaling:
        run_scaling(args)
    elif args.baselines:
        run_baselines(args)
    elif args.roofline:
        run_roofline(args)
    else:
        run_table(args)


if __name__ == "__main__":
    main()
