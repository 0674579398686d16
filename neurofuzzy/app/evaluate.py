"""Evaluation reports: run the scenarios and baselines, write metrics, tables, figures and logs.

:func:`evaluate_to` is what ``python -m eval`` does; it calls
:func:`neurofuzzy.experiments.scenarios.evaluate` one scenario at a time and writes into ``out``:

* ``metrics.json`` — ``{scenario: {"config": {...}, "metrics": {controller: row}, "long_horizon": …}}``,
  rows from :func:`neurofuzzy.experiments.results.row_of`: every metric per seed, its median and interval,
  the seed count (``"seeds"``) and the learning curve; strict JSON (±inf as the strings
  ``"inf"`` / ``"-inf"``, NaN as ``null``), written atomically;
* ``results.md`` — one markdown table per scenario (:func:`neurofuzzy.experiments.report.tables.markdown_tables`);
* ``fig4_paper.png`` — Fig. 4 of the paper scenario's two fuzzy ρ variants (seed 0);
* ``learning_<scenario>.png`` — median RMS error per period over the seeds, interval as a band;
* ``boxes_<scenario>.png`` — the per-seed last-period RMS errors as box plots;
* ``pareto_<scenario>.png`` — for a tuned scenario whose tuner trials exist, every tuned controller's
  trials and Pareto front (:mod:`neurofuzzy.experiments.pareto`; ``metrics.json`` gets the section
  under ``"pareto"``, with the reason where it is skipped);
* ``tb/`` — TensorBoard events, tags ``eval/<scenario>/<controller>/…``.

:func:`trained_from_checkpoint` turns a training checkpoint into the controller the
``unseen`` scenario starts from.
"""
from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import torch

from .._files import atomic_write
from ..control.controller import AdaptiveFuzzyController
from ..errors import ConfigError
from ..experiments import results as R
from ..experiments import scenarios as ex
from ..experiments.config import ExperimentConfig
from ..experiments.pareto import pareto_section
from ..experiments.report.strict_json import from_strict_json, strict_json
from ..experiments.report.tables import markdown_tables
from ..experiments.tuned import TUNED_SCENARIOS, tuned_outcomes
from ..sim.sweep import using
from . import tb
from .checkpoint import CheckpointError, load_checkpoint, resolve_checkpoint
from .history import HISTORY_DIR, verify_parts

__all__ = ["QUICK", "EvalReport", "evaluate_to", "quick_overrides", "trained_from_checkpoint"]

#: ``--quick``: this many periods, and at most ``batch`` seeds per entry.
QUICK = {"periods": 0.125, "batch": 4}
#: ``--quick`` curves: windows of this fraction of a period (a full run: one period each).
QUICK_WINDOWS_PER_PERIOD = 200
#: Scenarios of at least this many periods get the long-horizon table (:func:`neurofuzzy.experiments.results.long_horizon`).
LONG_HORIZON = 100


@dataclass
class EvalReport:
    out: Path
    metrics: Path
    table: Path
    figures: list[Path]
    tb_dir: Path
    markdown: str
    results: dict


def quick_overrides(name: str, overrides: dict | None = None) -> dict:
    """A short run (:data:`QUICK`) for scenario ``name``; explicit ``overrides`` win. A scenario's own
    ``payload_time`` moves to the same fraction of the shorter run (else it would lie after its end)."""
    overrides = overrides or {}
    full = ex.scenario_config(name, {k: v for k, v in overrides.items() if k != "periods"})
    quick = {"periods": QUICK["periods"]}
    if full.batch > QUICK["batch"]:
        quick["batch"] = QUICK["batch"]
    out = {**quick, **overrides}
    if full.payload_time is not None and "payload_time" not in overrides:
        out["payload_time"] = full.payload_time * out["periods"] / full.periods
    return out


def trained_from_checkpoint(path) -> AdaptiveFuzzyController:
    """The checkpoint's controller element the ``unseen`` scenario uses, as a batch-(1,) controller.

    It is the first element of the last ρ variant (``paper_variants(cfg)[-1]``, as in the
    scenario's own training run when no checkpoint is given). Where the checkpoint lies in its
    run directory (a ``history/`` folder beside it), the history parts are verified against its run
    identity first, as ``--resume`` does, so another run's checkpoint or parts are refused; a
    checkpoint file on its own is used as it is (the controller is all in it).
    """
    p = resolve_checkpoint(path)
    ckpt = load_checkpoint(p)
    if (p.parent / HISTORY_DIR).is_dir():
        h = ckpt["history"]
        verify_parts(p.parent, int(h["parts"]), int(h["rows"]), ckpt["run"])
    try:
        cfg = ExperimentConfig.from_dict(ckpt["config"])
    except ValueError as err:
        raise CheckpointError(f"checkpoint {p} has an invalid config: {err}") from None
    if cfg.n != 2:
        raise CheckpointError(f"checkpoint {p} is a {cfg.n}-joint controller; the unseen scenario needs 2 joints")
    setup = ex.build_setup(cfg)
    variants = ex.paper_variants(cfg)
    full = ex.build_fuzzy(setup, variants)
    try:
        full.load_state_dict(ckpt["controller"])
    except (RuntimeError, KeyError) as err:
        raise CheckpointError(f"checkpoint {p} does not match its config: {str(err).splitlines()[0]}") from None
    b = (len(variants) - 1) * cfg.batch
    one = ex.build_fuzzy(setup, variants[-1:], 1)
    src, dst = full.state_dict(), one.state_dict()
    with torch.no_grad():
        for name, v in dst.items():
            s = src[name]
            if s.shape != v.shape and s.dim() and s.shape[0] == full.batch_shape[0]:
                s = s[b:b + 1]
            v.copy_(s)
    return one


def checkpoint_mismatch(path, overrides: dict | None = None) -> str | None:
    """Why the checkpoint's training differs from the ``unseen`` scenario's plant and law, or None.

    The scenario still runs (comparing across plants can be intended); the CLI prints this.
    """
    cfg = ExperimentConfig.from_dict(load_checkpoint(resolve_checkpoint(path))["config"])
    target = ex.scenario_config("unseen", overrides)
    keys = ("robot", "disturbance", "gains", "q_weight", "adaptation_weights", "normalize", "symmetric")
    diff = [f"{k}={getattr(cfg, k)!r} (scenario: {getattr(target, k)!r})" for k in keys
            if getattr(cfg, k) != getattr(target, k)]
    return ("the checkpoint was trained with " + ", ".join(diff)) if diff else None


def _write_json(path: Path, data) -> None:
    text = json.dumps(strict_json(data), indent=1, allow_nan=False, ensure_ascii=False) + "\n"
    atomic_write(path, lambda f: f.write(text.encode()))


def _figures(name: str, res: dict, out: Path, writer) -> list[Path]:
    from ..experiments.report import figures as plots

    cfg, metrics, runs = res["config"], res["metrics"], res["runs"]
    paths = []
    curves = {label: row["curve"] for label, row in metrics.items()}
    window = next(iter(metrics.values()))["curve_window"]
    fig = plots.learning_bands(curves, window=window, tol=cfg["tolerance"],
                               title=f"{name}: RMS position error per period, {_seeds_text(metrics)}")
    paths.append(out / f"learning_{name}.png")
    plots.save(fig, paths[-1])
    tb.log_png(writer, f"eval/{name}/learning", paths[-1], 0)
    values = {label: torch.tensor(row["rms_last_period"], dtype=torch.float64) for label, row in metrics.items()}
    fig = plots.seed_boxes(values, ylabel="RMS e, last period (rad)",
                           title=f"{name}: last-period RMS error of every seed")
    paths.append(out / f"boxes_{name}.png")
    plots.save(fig, paths[-1])
    if res.get("pareto", {}).get("trials"):
        fig = plots.pareto_fronts(res["pareto"]["trials"], title=f"{name}: tuner trials (training robots) and "
                                  f"fronts; stars: medians on this scenario's seeds")
        paths.append(out / f"pareto_{name}.png")
        plots.save(fig, paths[-1])
    if name == "paper":
        labels = [v.label for v in ex.paper_variants(ExperimentConfig.from_dict(cfg))]
        rows = {label: {"t": runs[label].record["t"], **{k: runs[label].record[k][:, 0] for k in ("e", "ed", "u")}}
                for label in labels if label in runs and runs[label].record is not None}
        if rows:
            fig = plots.figure4(rows, title=f"Fig. 4 (paper scenario, seed {cfg['seed']})")
            paths.append(out / "fig4_paper.png")
            plots.save(fig, paths[-1])
            tb.log_png(writer, "eval/paper/fig4", paths[-1], 0)
    return paths


def _seeds_text(metrics: dict) -> str:
    seeds = sorted({row["seeds"] for row in metrics.values()})
    return "seeds " + "/".join(map(str, seeds))


def _kept(path: Path, names) -> dict:
    """The scenarios of an earlier ``metrics.json`` at ``path`` other than ``names`` (``{}`` if none)."""
    if not path.is_file():
        return {}
    try:
        old = from_strict_json(json.loads(path.read_text()))
    except (OSError, ValueError) as err:
        raise ConfigError(f"--keep-others: {path} is not a readable metrics file ({err})") from None
    return {k: v for k, v in old.items() if k not in names and k in ex.SCENARIOS}


def evaluate_to(out, names, overrides: dict | None = None, *, trained=None, quick: bool = False,
                echo: Callable[[str], None] | None = None, sweep=None, keep_others: bool = False,
                perturb: float = 0.0, trials_dir=None) -> EvalReport:
    """Run ``names`` (scenario keys of :data:`~neurofuzzy.experiments.scenarios.SCENARIOS`) and write the report to ``out``.

    ``sweep`` (a :class:`neurofuzzy.sim.sweep.Sweep`, e.g. on Ray) shards the scenarios'
    simulations; the numbers written are the same bit for bit. ``metrics.json`` is rewritten
    (atomically) after every scenario, so an interrupted evaluation keeps what it finished.
    ``keep_others``: keep the other scenarios of ``out``'s existing ``metrics.json`` (and
    their figures): only ``names`` are rerun, and the tables are rendered from the union, in
    the order of :data:`~neurofuzzy.experiments.scenarios.SCENARIOS`. The file is re-read at every write,
    so another evaluation writing other scenarios into the same folder meanwhile is kept too.
    ``perturb > 0`` reruns every adaptive entry with θ(0) perturbed by that relative amount
    (:mod:`neurofuzzy.experiments.perturbation`; MuJoCo entries are not rerun) and each such row
    gets ``"perturbation"``: how far each metric moved. ``trials_dir``: where the tuner trials of
    the Pareto statement are read (default: the tuned presets' folder).
    """
    say = echo or (lambda msg: None)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    probe = out / ".write-test"
    probe.write_text("")  # fail early (OSError) on an unwritable directory
    probe.unlink()
    unknown = [n for n in names if n not in ex.SCENARIOS]
    if unknown:
        raise ConfigError(f"unknown scenario(s) {unknown}; choose from {list(ex.SCENARIOS)}")
    per = QUICK_WINDOWS_PER_PERIOD if quick else 1
    metrics_path = out / "metrics.json"
    writer = tb.open_writer(out / "tb")
    results, figures, data = {}, [], {}

    def everything() -> dict:
        merged = {**(_kept(metrics_path, names) if keep_others else {}), **data}
        return {k: merged[k] for k in ex.SCENARIOS if k in merged}

    try:
        for name in names:
            ov = quick_overrides(name, overrides) if quick else dict(overrides or {})
            say(f"scenario {name} ...")
            options = dict(window=ex.PERIOD / per, keep_until=10 * ex.PERIOD if name == "paper" else 0.0)
            if perturb:
                options["perturb"] = perturb
            with using(sweep):
                res = ex.evaluate([name], ov, trained=trained, **options)[name]
                if name in TUNED_SCENARIOS:  # the tuned presets on the same held-out seeds
                    res["runs"].update(tuned_outcomes(ExperimentConfig.from_dict(res["config"]), options))
            res["metrics"] = R.scenario_rows(res["runs"], res["config"], per)
            if name in TUNED_SCENARIOS:
                res["pareto"] = pareto_section(res["metrics"], trials_dir)
            if res["config"]["periods"] >= LONG_HORIZON:
                res["long_horizon"] = R.long_horizon(res["runs"], res["config"]["tolerance"])
            results[name] = res
            tb.log_eval(writer, name, res["metrics"])
            figures += _figures(name, res, out, writer)
            writer.flush()
            data[name] = {k: v for k, v in res.items() if k != "runs"}
            _write_json(metrics_path, everything())
    finally:
        writer.close()
    data = everything()
    if keep_others:
        _write_json(metrics_path, data)
    markdown = markdown_tables(data)
    table = out / "results.md"
    atomic_write(table, lambda f: f.write(markdown.encode()))
    return EvalReport(out, metrics_path, table, figures, out / "tb", markdown, results)
