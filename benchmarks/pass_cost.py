"""What one pass over θ costs (n = 2, m = 256, float32), where θ comes from, and the budget of half
the compute roofline.

The pass is the kernel's own :func:`neurofuzzy.sim.engines.kernels.theta_pass_two` (the law's
pending step of θ with the 7 products with ĝ) and ``norms_two`` (the 7 squared norms: two reads of
each row), called with its step on, as a step after one outside the dead-zone is. It runs over the
θ of ``R`` robots in turn, each 6 KiB with its ĝ rows (2 KiB): with ``R = 1`` θ stays in the L1
data cache, as in the kernel's robot-major layout (one robot through a whole segment); with
``R = 16`` (96 KiB) it comes from L2, as it would in a layout with the 16 robots of a float32
vector side by side. Buffers are 64-byte aligned, as the
controller's tensors are. ``theta_pass_two`` is an always-inlined function without a fast-math
setting of its own (it takes its caller's); it is called here from functions compiled with the
float32 kernel's fast-math flags (``kernels._FM``: reassociation, contraction, no signed zeros),
so the pass measured is the float32 kernel's code.

Printed beside it: the matmul rate per thread (``throughput.matmul_gflops``), the pass's share of
it (50 flops a rule: the step's 6 multiplications and 8 multiply-adds, the 14 multiply-adds of the
dot products, a multiply-add counted as 2), and the time per robot-step that half the roofline
leaves each thread (``2 × threads × 15 154 / GFLOP/s`` ns; see ``throughput.py --roofline``).

Usage::

    python benchmarks/pass_cost.py            # R = 1, 4, 16, 64; best of 15 rounds each
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import time

sys.path.insert(0, os.path.join(os.path.dirname(__file__), ".."))
sys.path.insert(0, os.path.dirname(__file__))

import numpy as np  # noqa: E402
import torch  # noqa: E402
from numba import njit  # noqa: E402

from neurofuzzy.sim.engines import vector_width  # noqa: E402
from neurofuzzy.sim.engines.jit import load  # noqa: E402

from throughput import FLOPS_PER_ROBOT_STEP, matmul_gflops  # noqa: E402

K = load("kernels")  # before the njit functions below: the kernels' vector width (neurofuzzy.sim.engines.jit)

M = 256
FLOPS_PER_RULE = 6 + 2 * 8 + 2 * 14


# One call per robot, compiled as the float32 kernel's functions are (its fast-math flags): with the pass
# inlined straight into the loop over robots (tried while writing this file), LLVM kept it scalar,
# ~7x slower for R > 1.
_FAST32 = dict(K._JIT, fastmath=K._FM)


@njit(**_FAST32)
def _one(thc, om, hp, g, cf, Gc, Gw, Sc, Sw, X):
    gg = K.theta_pass_two(thc, om, hp, g, M, True, cf, Gc, Gw)
    K.norms_two(thc, om, M, Sc, Sw, X)
    return gg


@njit(**_FAST32)
def _passes(N, thc, om, hp, g, cf, Gc, Gw, Sc, Sw, X):
    """``N`` rounds of one pass over each robot's θ in turn. Returns a sum, so nothing is dropped."""
    t = thc.dtype.type(0)
    for _ in range(N):
        for r in range(thc.shape[0]):
            t += _one(thc[r], om[r], hp[r], g[r], cf, Gc, Gw, Sc, Sw, X)
    return t


def aligned(shape, rng, scale=1.0):
    """A float32 array of ``shape`` at a 64-byte boundary, filled from ``rng``."""
    n = int(np.prod(shape))
    buf = np.empty(n + 16, np.float32)
    o = (-buf.ctypes.data % 64) // 4
    a = buf[o:o + n].reshape(shape)
    a[...] = rng.standard_normal(shape) * scale
    return a


def pass_ns(R: int, rounds: int, seed: int = 0) -> float:
    """Best over ``rounds`` of the time of one pass (ns), cycling over ``R`` robots' θ."""
    rng = np.random.default_rng(seed)
    thc, om = aligned((R, 2, M), rng), aligned((R, 2, 2, M), rng)
    hp, g = np.abs(aligned((R, M), rng, 1.0 / M)), np.abs(aligned((R, M), rng, 1.0 / M))
    cf = np.zeros((3, 2, 3), np.float32)
    cf[:, :, 0], cf[:, :, 2] = 1.0, 1e-3  # θ ← θ + 1e-3 ĝ: stays finite over every round
    out = [np.zeros(s, np.float32) for s in ((2,), (2, 2), (2,), (2, 2), (2, 2))]
    _passes(1, thc, om, hp, g, cf, *out)  # compiles (cached on disk)
    N = max(1, 20000 // R)
    best = float("inf")
    for _ in range(rounds):
        t = time.perf_counter()
        _passes(N, thc, om, hp, g, cf, *out)
        best = min(best, (time.perf_counter() - t) / (N * R))
    return best * 1e9


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--robots", type=int, nargs="+", default=[1, 4, 16, 64], help="R values (default 1 4 16 64)")
    ap.add_argument("--rounds", type=int, default=15, help="rounds per R, best kept (default 15)")
    ap.add_argument("--json", action="store_true", help="print a JSON line last")
    args = ap.parse_args(argv)
    if any(r < 1 for r in args.robots):
        ap.error(f"--robots takes positive integers, got {args.robots}")
    if args.rounds < 1:
        ap.error(f"--rounds takes a positive integer, got {args.rounds}")
    threads = torch.get_num_threads()
    gf = matmul_gflops()
    per_thread = gf / threads  # GFLOP/s = flops per ns
    budget = 2 * threads * FLOPS_PER_ROBOT_STEP / gf
    print(f"numba vectors: {vector_width.describe()}; float32 matmul 2048×2048: {gf:.1f} GFLOP/s over {threads} threads "
          f"({per_thread:.1f} per thread); half the roofline leaves {budget:.0f} ns per robot-step per thread\n")
    print("| robots cycled R | θ + ĝ rows KiB | ns per pass (m = 256) | ns per rule | share of the matmul rate per thread |")
    print("|---:|---:|---:|---:|---:|")
    rows = {}
    for R in args.robots:
        ns = pass_ns(R, args.rounds)
        share = FLOPS_PER_RULE * M / ns / per_thread
        rows[R] = {"ns_per_pass": ns, "share_of_matmul": share}
        print(f"| {R} | {8 * R} | {ns:.1f} | {ns / M:.3f} | {share:.2f} |", flush=True)
    if args.json:
        print(json.dumps({"gflops": gf, "threads": threads, "budget_ns_per_robot_step": budget, "passes": rows}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
