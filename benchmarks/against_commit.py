"""Throughput of this checkout's engine against an engine of another commit, in alternating runs.

Two versions of the package cannot share one process, so this runs
``benchmarks/throughput.py --json`` of each side in turn, ``--rounds`` times, and keeps each
side's best run at every B: a drift of the machine's load hits both alike. The other commit is
checked out into a temporary git worktree (removed afterwards) and runs its own
``throughput.py``, with whatever that commit needs to build (commit ``9749070``'s ``native`` engine
is C: a C compiler). Both sides run in this Python environment.

Usage::

    python benchmarks/against_commit.py --commit 9749070 --their-engine native --batches 1 16 256 4096 --rounds 3
    python benchmarks/against_commit.py --commit 9749070 --their-engine native --dtype float64
    python benchmarks/against_commit.py --commit 9749070 --their-engine native --threads 1   # one core each

    python benchmarks/against_commit.py --commit e26cc71 --latency   # ControlStep's latency instead

Prints one markdown table (B, ours, theirs in robot-steps/s and µs per step, ours/theirs; with
``--latency``: ``ControlStep``'s median and 99th-percentile µs per call of each side, from
``throughput.py --latency``, float32 and float64, best of the rounds); ``--json`` adds one JSON
line last.
"""
from __future__ import annotations

import argparse
import contextlib
import json
import os
import subprocess
import sys
import tempfile
import time

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)


class BenchmarkFailed(RuntimeError):
    pass


class CheckoutFailed(RuntimeError):
    pass


def _json_of(cmd: list[str], root: str) -> dict:
    """The last stdout line of ``cmd`` run in ``root``, as JSON (``BenchmarkFailed`` if it fails)."""
    done = subprocess.run(cmd, cwd=root, capture_output=True, text=True)
    if done.returncode != 0:
        tail = (done.stderr or done.stdout).strip().splitlines()[-1:] or ["no output"]
        raise BenchmarkFailed(f"{' '.join(cmd[1:3])} in {root} failed (exit {done.returncode}): {tail[0]}")
    return json.loads(done.stdout.strip().splitlines()[-1])


def run_side(root: str, engine: str, batches: list[int], dtype: str, threads: int | None) -> dict[int, dict]:
    """One ``throughput.py --json`` run of the checkout at ``root``: ``{B: {robot_steps_per_s, us_per_step}}``."""
    cmd = [sys.executable, os.path.join(root, "benchmarks", "throughput.py"), "--engines", engine, "--dtype", dtype,
           "--batches", *map(str, batches), "--json", "--no-control-step"] + (["--threads", str(threads)] if threads else [])
    return {int(b): v for b, v in _json_of(cmd, root)["batched"].items()}


def run_latency_side(root: str, threads: int | None) -> dict[str, dict]:
    """One ``throughput.py --latency --json`` run at ``root``: ``{dtype: {median_us, p99_us, …}}``."""
    cmd = [sys.executable, os.path.join(root, "benchmarks", "throughput.py"), "--latency", "--json",
           "--threads", str(threads or 1)]
    return _json_of(cmd, root)["control_step"]


@contextlib.contextmanager
def worktree(commit: str):
    """A temporary detached git worktree of ``commit`` (removed afterwards); ``CheckoutFailed`` if
    git is missing or cannot check it out."""
    with tempfile.TemporaryDirectory(prefix="nf_commit_") as tmp:
        root = os.path.join(tmp, "checkout")
        try:
            add = subprocess.run(["git", "-C", ROOT, "worktree", "add", "--detach", root, commit],
                                 capture_output=True, text=True)
        except FileNotFoundError:
            raise CheckoutFailed("--commit needs git on PATH and a git checkout of this repository") from None
        if add.returncode != 0:
            why = (add.stderr.strip().splitlines() or ["git failed"])[-1]
            raise CheckoutFailed(f"cannot check out --commit {commit!r}: {why}")
        try:
            yield root
        finally:
            subprocess.run(["git", "-C", ROOT, "worktree", "remove", "--force", root], capture_output=True)


def alternate(args, theirs_root: str) -> dict[str, dict]:
    """``args.rounds`` runs of each side in turn; each side's best (lowest µs) per B, or per dtype
    and statistic with ``--latency``."""
    best: dict[str, dict] = {"ours": {}, "theirs": {}}
    for r in range(args.rounds):
        for side, root, eng in (("ours", ROOT, args.our_engine), ("theirs", theirs_root, args.their_engine)):
            if args.latency:
                res = run_latency_side(root, args.threads)
                for dt, v in res.items():
                    keep = best[side].setdefault(dt, {})
                    for k in ("median_us", "p99_us"):
                        keep[k] = min(keep.get(k, float("inf")), v[k])
                print(f"round {r + 1}/{args.rounds} {side}: "
                      + ", ".join(f"{dt} median {v['median_us']:.1f} µs" for dt, v in res.items()), flush=True)
                continue
            res = run_side(root, eng, args.batches, args.dtype, args.threads)
            for B, v in res.items():
                if B not in best[side] or v["us_per_step"] < best[side][B]["us_per_step"]:
                    best[side][B] = v
            print(f"round {r + 1}/{args.rounds} {side} ({eng}): "
                  + ", ".join(f"B={B} {v['robot_steps_per_s']:.3g}/s" for B, v in sorted(res.items())), flush=True)
    return best


def print_throughput(args, best, seconds: float) -> None:
    threads = f"threads={args.threads}" if args.threads else "default threads"
    print(f"{args.dtype}, {threads}, best of {args.rounds} alternating runs each; ours: this checkout, engine={args.our_engine}; "
          f"theirs: commit {args.commit}, engine={args.their_engine} (took {seconds:.0f} s)")
    print()
    print("| B | ours robot-steps/s | theirs robot-steps/s | ours µs / step | theirs µs / step | ours / theirs |")
    print("|---:|---:|---:|---:|---:|---:|")
    ratio = {}
    for B in args.batches:
        o, t = best["ours"][B], best["theirs"][B]
        ratio[B] = o["robot_steps_per_s"] / t["robot_steps_per_s"]
        print(f"| {B} | {o['robot_steps_per_s']:.3g} | {t['robot_steps_per_s']:.3g} | {o['us_per_step']:.1f} | "
              f"{t['us_per_step']:.1f} | {ratio[B]:.2f} |")
    if args.json:
        print(json.dumps({"commit": args.commit, "dtype": args.dtype, "ours": best["ours"], "theirs": best["theirs"],
                          "ours_over_theirs": ratio}))


def print_latency(args, best, seconds: float) -> None:
    print(f"ControlStep, B = 1, threads={args.threads or 1}, best of {args.rounds} alternating runs each of "
          f"throughput.py --latency; ours: this checkout; theirs: commit {args.commit} (took {seconds:.0f} s)")
    print()
    print("| dtype | ours median µs | theirs median µs | ours 99th percentile µs | theirs 99th percentile µs | "
          "theirs / ours (median) |")
    print("|---|---:|---:|---:|---:|---:|")
    for dt, o in best["ours"].items():
        t = best["theirs"][dt]
        print(f"| {dt} | {o['median_us']:.2f} | {t['median_us']:.2f} | {o['p99_us']:.1f} | {t['p99_us']:.1f} | "
              f"{t['median_us'] / o['median_us']:.2f} |")
    if args.json:
        print(json.dumps({"commit": args.commit, "control_step": best}))


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--commit", required=True, help="the other commit (any git revision)")
    p.add_argument("--their-engine", default="native", help="the engine name at that commit (default native)")
    p.add_argument("--our-engine", default="numba")
    p.add_argument("--batches", nargs="+", type=int, default=[1, 16, 256, 4096])
    p.add_argument("--dtype", default="float32", choices=("float32", "float64"))
    p.add_argument("--rounds", type=int, default=3, help="runs of each side, alternating (default 3)")
    p.add_argument("--threads", type=int, default=None,
                   help="torch's and the kernels' threads on both sides (default: throughput.py's own default)")
    p.add_argument("--latency", action="store_true",
                   help="instead: ControlStep's latency (throughput.py --latency) of each side")
    p.add_argument("--json", action="store_true")
    args = p.parse_args(argv)
    if args.rounds < 1 or any(b < 1 for b in args.batches) or (args.threads is not None and args.threads < 1):
        p.error("--rounds, --threads and every --batches value must be positive whole numbers")
    t0 = time.perf_counter()
    try:
        with worktree(args.commit) as theirs_root:
            best = alternate(args, theirs_root)
    except CheckoutFailed as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    except BenchmarkFailed as e:
        print(f"error: {e}", file=sys.stderr)
        return 1
    print()
    (print_latency if args.latency else print_throughput)(args, best, time.perf_counter() - t0)
    return 0


if __name__ == "__main__":
    sys.exit(main())
