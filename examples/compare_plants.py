"""
The same controllers on different plants
========================================

Last-period RMS error side by side, from ``metrics.json`` files.

Each source is ``[LABEL=]PATH:SCENARIO`` (a ``metrics.json`` that ``python -m eval`` wrote, one of
its scenarios, and the column's name, by default the scenario's). For every controller of the
first source, the table gives the median (over the controller's elements) last-period RMS error
of each joint in every source, and the largest relative difference of any element from the first
source, element by element (the sources must draw the same c_u(0) per element index: the same
seed and config).

Run: ``python examples/compare_plants.py runs/x/metrics.json:physical "MuJoCo RK4=runs/x/metrics.json:mujoco"``
(this page: the ``physical`` and ``mujoco`` scenarios of the committed ``results/metrics.json``)
"""
from __future__ import annotations

import argparse
import json

import torch

from neurofuzzy.experiments.report.strict_json import from_strict_json


def load(source: str) -> tuple[str, dict]:
    label, _, rest = source.rpartition("=")
    path, _, scenario = rest.rpartition(":")
    data = from_strict_json(json.loads(open(path).read()))  # "inf" (a diverged seed) back to a float
    if scenario not in data:
        raise SystemExit(f"error: {path} has no scenario {scenario!r}; it has {sorted(data)}")
    return label or scenario, data[scenario]["metrics"]


def table(sources: list[str]) -> str:
    named = [load(s) for s in sources]
    first = named[0][1]
    head = ["controller"] + [f"{name}: median RMS e, last period (rad)" for name, _ in named] + \
        [f"{name} vs {named[0][0]}: max rel. diff." for name, _ in named[1:]]
    lines = ["| " + " | ".join(head) + " |", "|---|" + "---:|" * (len(head) - 1)]
    for label in first:
        rows = [torch.tensor(m[label]["rms_last_period"], dtype=torch.float64) if label in m else None
                for _, m in named]
        cells = [label] + ["—" if r is None else ", ".join(f"{v:.3e}" for v in r.median(0).values.tolist())
                           for r in rows]
        base = rows[0]
        for r in rows[1:]:
            k = min(len(r), len(base)) if r is not None else 0
            cells.append("—" if not k else f"{float(((r[:k] - base[:k]).abs() / base[:k]).max()):.1e}")
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.strip().split("\n")[0])
    ap.add_argument("sources", nargs="+", metavar="PATH:SCENARIO")
    print(table(ap.parse_args().sources))
