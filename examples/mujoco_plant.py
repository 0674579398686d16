"""
MuJoCo's model of the arm against the closed form
=================================================

How far MuJoCo's model of the physical arm is from the closed form of ``TwoLinkArm``.

Builds the MJCF from ``TwoLinkArm("physical")`` (and, with ``--print-mjcf``, prints it), then
compares at ``--states`` random states (q ∈ (−π, π)², q̇ ∈ (−3, 3)², q̈ ∈ (−10, 10)², u ∈
(−200, 200)², t ∈ (0, 80)): MuJoCo's mass matrix (``mj_fullM``) with ``M(q)``, its inverse
dynamics (``mj_inverse``) with ``M q̈ + c + g``, and its forward dynamics with the paper's
disturbance applied as a generalized force with ``TwoLinkArm.forward_dynamics``. Also on
uncertain robots (±20 % masses and rotor inertias) when ``--sampled`` is given.

Run: ``python examples/mujoco_plant.py [--states 1000] [--sampled 8] [--print-mjcf]``
(this page: ``--states 100 --sampled 2``)
(needs ``pip install -e ".[mujoco]"``).
"""
from __future__ import annotations

import argparse

import numpy as np
import torch

from neurofuzzy import TwoLinkArm
from neurofuzzy.plants.mujoco import MujocoArm, arm_mjcf


def max_differences(robot, states: int, seed: int = 0) -> dict[str, float]:
    """Largest absolute differences MuJoCo − closed form over ``states`` random states of every element."""
    B = robot.batch_shape[0] if robot.batch_shape else 1
    plant = MujocoArm(robot, B)
    rng = np.random.default_rng(seed)
    out = {"M (kg m^2)": 0.0, "M q'' + c + g (N m)": 0.0, "q'' with d (rad/s^2)": 0.0}
    for b in range(B):
        one = robot if not robot.batch_shape else _element(robot, b)
        for _ in range(states):
            q, qd, qdd = rng.uniform(-np.pi, np.pi, 2), rng.uniform(-3, 3, 2), rng.uniform(-10, 10, 2)
            u, t = rng.uniform(-200, 200, 2), float(rng.uniform(0, 80))
            tq, tqd = torch.tensor(q)[None], torch.tensor(qd)[None]
            M = one.inertia(tq)[0]
            tau = M @ torch.tensor(qdd) + one.coriolis(tq, tqd)[0] + one.gravity(tq)[0]
            acc = one.forward_dynamics(tq, tqd, torch.tensor(u)[None], torch.tensor(t, dtype=torch.float64))[0]
            for key, a, e in (("M (kg m^2)", plant.inertia(b, q), M),
                              ("M q'' + c + g (N m)", plant.inverse_dynamics(b, q, qd, qdd), tau),
                              ("q'' with d (rad/s^2)", plant.forward_dynamics(b, q, qd, u, t), acc)):
                out[key] = max(out[key], float(np.abs(a - e.numpy()).max()))
    return out


def _element(robot, b: int):
    """Element ``b`` of a sampled robot, as an unbatched robot."""
    one = TwoLinkArm("physical", dtype=robot.masses.dtype)
    one.set_parameters(masses=robot.masses[b], lengths=robot.lengths[b], armature=robot.armature[b],
                       gravity=robot.g0[b])
    return one


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.strip().split("\n")[0])
    ap.add_argument("--states", type=int, default=1000)
    ap.add_argument("--sampled", type=int, default=0, help="also this many uncertain robots")
    ap.add_argument("--print-mjcf", action="store_true")
    a = ap.parse_args()
    arm = TwoLinkArm.paper_true("physical", dtype=torch.float64)
    if a.print_mjcf:
        print(arm_mjcf(arm))
    rows = [("TwoLinkArm('physical')", 1, max_differences(arm, a.states))]
    if a.sampled:
        sampled = arm.sample_uncertain(a.sampled, generator=torch.Generator().manual_seed(0))
        rows.append((f"{a.sampled} robots, ±20 % masses and J", a.sampled, max_differences(sampled, a.states, 1)))
    keys = list(rows[0][2])
    print(f"max |MuJoCo − closed form| over {a.states} random states per robot, float64")
    print()
    print("| robot | " + " | ".join(keys) + " |")
    print("|---|" + "---:|" * len(keys))
    for name, _, d in rows:
        print(f"| {name} | " + " | ".join(f"{d[k]:.1e}" for k in keys) + " |")
