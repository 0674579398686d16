"""The tuned comparison as a Pareto statement: last-period error against whole-run torque.

Each tuner trial of a controller is a point ``(u, e)``: ``u`` its whole-run RMS torque and ``e``
its last-period RMS error on the tuner's training robots (both means over the joints, as the
tuning objective scores them: :mod:`neurofuzzy.experiments.tuning.objective`); both are to be
minimised. The trials of every tuner seed of a controller are pooled. A trial counts only where
it is **feasible**: no training robot diverged, its peak torque is at most the tuner's limit
``U_max`` (:data:`~neurofuzzy.experiments.tuning.objective.PEAK_LIMIT`) and both values are finite.

* ``b`` **weakly dominates** ``a`` when ``u_b ≤ u_a`` and ``e_b ≤ e_a``; the **front** of a set is
  its points that no other point of the set dominates with one of the two strictly lower
  (:func:`pareto_front`).
* Write ``E_A(U) = min {e : (u, e) ∈ A, u ≤ U}``, the lowest error front ``A`` reaches within a
  torque budget ``U`` (``+∞`` below its cheapest point). :func:`front_verdict` compares two fronts:

  - **dominates** — ``E_A ≤ E_B`` at every budget and ``<`` at some: every point of ``B`` is
    weakly dominated by a point of ``A`` and some point of ``A`` is weakly dominated by none of ``B``;
  - **is dominated by** — the same with ``A`` and ``B`` exchanged;
  - **crosses** — each front has a point the other does not weakly dominate: at some budget
    ``A`` reaches the lower error and at another ``B`` does (the two curves ``E`` cross, or one
    front reaches torques the other cannot);
  - **equal** — neither has such a point (the same attainable set);
  - **undecided** — a front is empty (no feasible trial).

Shape symbols: ``N`` points.
"""
from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path

from ..errors import ConfigError
from .tuning.objective import PEAK_LIMIT
from .tuning.presets import PRESET_DIR

__all__ = ["Trial", "trials_path", "load_trials", "feasible_points", "pareto_front", "front_verdict", "VERDICTS",
           "pareto_section"]

#: The verdicts of :func:`front_verdict`, as the report words them.
VERDICTS = ("dominates", "is dominated by", "crosses", "equal", "undecided")
_KEYS = ("tuner_seed", "number", "params", "objective", "e_last", "u_rms", "peak", "diverged")


@dataclass(frozen=True)
class Trial:
    """One trial of a tuner study, as ``<controller>.trials.json`` holds it."""

    tuner_seed: int
    number: int
    params: dict
    objective: float
    e_last: float
    u_rms: float
    peak: float
    diverged: int

    @property
    def feasible(self) -> bool:
        """No diverged robot, peak within ``U_max``, finite error and torque (module docstring)."""
        return (not self.diverged and self.peak <= PEAK_LIMIT and math.isfinite(self.e_last)
                and math.isfinite(self.u_rms))


def trials_path(controller: str, directory: str | Path | None = None) -> Path:
    """``<directory>/<controller>.trials.json`` (default: the tuned presets' folder)."""
    return (Path(directory) if directory is not None else PRESET_DIR) / f"{controller}.trials.json"


def _shown(path: Path) -> str:
    """``path`` as the report prints it: relative to the working directory where it lies below it."""
    try:
        return str(path.resolve().relative_to(Path.cwd().resolve()))
    except ValueError:
        return str(path)


def _number(v) -> float:
    """A trial value as a float: ``None`` (JSON null) and the strings ``"inf"``/``"nan"`` as IEEE values."""
    return math.nan if v is None else float(v)


def load_trials(controller: str, directory: str | Path | None = None) -> list[Trial] | None:
    """The trials of ``controller``'s tuner studies, or None where no trials file exists.

    The file is a JSON list of objects with the keys ``tuner_seed``, ``number``, ``params``,
    ``objective``, ``e_last``, ``u_rms``, ``peak``, ``diverged``; anything else is a ConfigError.
    """
    path = trials_path(controller, directory)
    if not path.is_file():
        return None
    try:
        data = json.loads(path.read_text())
        if not isinstance(data, list):
            raise ValueError("the file is not a JSON list")
        out = []
        for i, item in enumerate(data):
            missing = [k for k in _KEYS if k not in item]
            if missing:
                raise ValueError(f"trial {i} lacks {missing}")
            out.append(Trial(int(item["tuner_seed"]), int(item["number"]), dict(item["params"]),
                             *(_number(item[k]) for k in ("objective", "e_last", "u_rms", "peak")),
                             int(item["diverged"])))
    except (OSError, ValueError, TypeError) as err:
        raise ConfigError(f"{path} is not a trials file (a JSON list of {{{', '.join(_KEYS)}}}): {err}") from None
    return out


def feasible_points(trials: list[Trial]) -> list[tuple[float, float]]:
    """``(u_rms, e_last)`` of the feasible trials."""
    return [(t.u_rms, t.e_last) for t in trials if t.feasible]


def _weakly_dominated(p: tuple[float, float], by: list[tuple[float, float]]) -> bool:
    return any(q[0] <= p[0] and q[1] <= p[1] for q in by)


def pareto_front(points: list[tuple[float, float]]) -> list[tuple[float, float]]:
    """The non-dominated points of ``(u, e)`` pairs (both minimised), sorted by ``u``; duplicates once.

    Shape: ``N`` pairs → at most ``N`` pairs, ``u`` increasing and ``e`` decreasing.
    """
    front: list[tuple[float, float]] = []
    for u, e in sorted(set(points)):  # by u, then e: a point is on the front iff its e beats every cheaper one
        if not front or e < front[-1][1]:
            front.append((u, e))
    return front


def front_verdict(a: list[tuple[float, float]], b: list[tuple[float, float]]) -> str:
    """How front ``a`` compares with front ``b``: one of :data:`VERDICTS` (module docstring)."""
    if not a or not b:
        return "undecided"
    a_better = any(not _weakly_dominated(p, b) for p in a)
    b_better = any(not _weakly_dominated(p, a) for p in b)
    if a_better and b_better:
        return "crosses"
    if a_better:
        return "dominates"
    if b_better:
        return "is dominated by"
    return "equal"


def _evaluated_point(row: dict) -> list[float]:
    """A metrics row's ``(u, e)`` on the evaluation seeds: medians over the seeds of the means over
    the joints of the whole-run RMS torque and the last-period RMS error (the trials' measures)."""
    def med(key):
        per_seed = sorted(sum(v) / len(v) for v in row[key])
        S = len(per_seed)
        return (per_seed[(S - 1) // 2] + per_seed[S // 2]) / 2
    return [med("rms_torque"), med("rms_last_period")]


def pareto_section(metrics: dict, directory: str | Path | None = None) -> dict:
    """The Pareto statement of one tuned scenario (its ``metrics.json`` rows; tuned rows carry
    ``"tuned": <controller>``), as JSON: per tuned controller its feasible trial points, front and
    evaluated point (``"trials"``), and per tuned baseline the verdict of the fuzzy controller's front
    against that baseline's (``"verdicts"``: label → one of :data:`VERDICTS`). Where the fuzzy
    controller's or a baseline's trials file is missing, ``"skipped"`` (whole section) or that
    verdict says why instead."""
    tuned = {row["tuned"]: label for label, row in metrics.items() if row.get("tuned")}
    if "fuzzy" not in tuned:
        return {"skipped": "no tuned fuzzy entry in this scenario"}
    trials = {}
    for controller, label in tuned.items():
        found = load_trials(controller, directory)
        if found is None:
            continue
        pts = feasible_points(found)
        trials[controller] = {"label": label, "trials": len(found), "points": [list(p) for p in pts],
                              "front": [list(p) for p in pareto_front(pts)],
                              "evaluated": _evaluated_point(metrics[label])}
    if "fuzzy" not in trials:
        return {"skipped": f"no trials file {_shown(trials_path('fuzzy', directory))} (the tuner writes it)"}
    fuzzy = [tuple(p) for p in trials["fuzzy"]["front"]]
    verdicts = {}
    for controller, label in tuned.items():
        if controller == "fuzzy":
            continue
        if controller in trials:
            verdicts[label] = front_verdict(fuzzy, [tuple(p) for p in trials[controller]["front"]])
        else:
            verdicts[label] = f"skipped: no trials file {_shown(trials_path(controller, directory))}"
    return {"trials": trials, "verdicts": verdicts, "peak_limit": PEAK_LIMIT}
