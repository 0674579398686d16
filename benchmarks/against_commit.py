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

Prints one markdown table (B, ours, theirs in robot-steps/s and µs per step, ours/theirs);
``--json`` adds one JSON line last.
"""
from __future__ import annotations

import argparse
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


def run_side(root: str, engine: str, batches: list[int], dtype: str, threads: int | None) -> dict[int, dict]:
    """One ``throughput.py --json`` run of the checkout at ``root``: ``{B: {robot_steps_per_s, us_per_step}}``."""
    cmd = [sys.executable, os.path.join(root, "benchmarks", "throughput.py"), "--engines", engine, "--dtype", dtype,
           "--batches", *map(str, batches), "--json", "--no-control-step"] + (["--threads", str(threads)] if threads else [])
    done = subprocess.run(cmd, cwd=root, capture_output=True, text=True)
    if done.returncode != 0:
        tail = (done.stderr or done.stdout).strip().splitlines()[-1:] or ["no output"]
        raise BenchmarkFailed(f"{' '.join(cmd[1:3])} in {root} failed (exit {done.returncode}): {tail[0]}")
    last = done.stdout.strip().splitlines()[-1]
    return {int(b): v for b, v in json.loads(last)["batched"].items()}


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
    p.add_argument("--json", action="store_true")
    args = p.parse_args(argv)
    if args.rounds < 1 or any(b < 1 for b in args.batches) or (args.threads is not None and args.threads < 1):
        p.error("--rounds, --threads and every --batches value must be positive whole numbers")
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="nf_commit_") as tmp:
        theirs_root = os.path.join(tmp, "checkout")
        try:
            add = subprocess.run(["git", "-C", ROOT, "worktree", "add", "--detach", theirs_root, args.commit],
                                 capture_output=True, text=True)
        except FileNotFoundError:
            print("error: --commit needs git on PATH and a git checkout of this repository", file=sys.stderr)
            return 2
        if add.returncode != 0:
            why = (add.stderr.strip().splitlines() or ["git failed"])[-1]
            print(f"error: cannot check out --commit {args.commit!r}: {why}", file=sys.stderr)
            return 2
        try:
            best: dict[str, dict[int, dict]] = {"ours": {}, "theirs": {}}
            for r in range(args.rounds):
                for side, root, eng in (("ours", ROOT, args.our_engine), ("theirs", theirs_root, args.their_engine)):
                    res = run_side(root, eng, args.batches, args.dtype, args.threads)
                    for B, v in res.items():
                        if B not in best[side] or v["us_per_step"] < best[side][B]["us_per_step"]:
                            best[side][B] = v
                    print(f"round {r + 1}/{args.rounds} {side} ({eng}): "
                          + ", ".join(f"B={B} {v['robot_steps_per_s']:.3g}/s" for B, v in sorted(res.items())),
                          flush=True)
        except BenchmarkFailed as e:
            print(f"error: {e}", file=sys.stderr)
            return 1
        finally:
            subprocess.run(["git", "-C", ROOT, "worktree", "remove", "--force", theirs_root], capture_output=True)
    print()
    threads = f"threads={args.threads}" if args.threads else "default threads"
    print(f"{args.dtype}, {threads}, best of {args.rounds} alternating runs each; ours: this checkout, engine={args.our_engine}; "
          f"theirs: commit {args.commit}, engine={args.their_engine} (took {time.perf_counter() - t0:.0f} s)")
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
    return 0


if __name__ == "__main__":
    sys.exit(main())
