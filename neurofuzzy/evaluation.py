"""Evaluation reports: run the scenarios and baselines, write metrics, tables, figures and logs.

:func:`evaluate_to` is what ``python -m eval`` does; it calls
:func:`neurofuzzy.experiments.evaluate` one scenario at a time and writes into ``out``:

* ``metrics.json`` — ``{scenario: {"config": {...}, "metrics": {controller: row}}}``, rows
  from :func:`~neurofuzzy.experiments.scenario_metrics` (strict JSON: NaN and ±inf → ``null``);
* ``results.md`` — one markdown table per scenario (:func:`markdown_tables`);
* ``fig4_paper.png`` — Fig. 4 of the paper scenario's two fuzzy ρ variants (element 0);
* ``learning_<scenario>.png`` — RMS error per period of every controller;
* ``tb/`` — TensorBoard events, tags ``eval/<scenario>/<controller>/…``.

:func:`trained_from_checkpoint` turns a training checkpoint into the controller the
``unseen`` scenario starts from; :func:`update_readme` puts the tables between the
README's ``<!-- results:start -->`` / ``<!-- results:end -->`` markers.
"""
from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import torch

from . import experiments as ex, tb
from .checkpoint import CheckpointError, load_checkpoint, resolve_checkpoint
from .config import ExperimentConfig
from .controller import AdaptiveFuzzyController
from .sweep import using

__all__ = ["QUICK", "EvalReport", "evaluate_to", "quick_overrides", "trained_from_checkpoint", "strict_json",
           "markdown_tables", "update_readme", "README_START", "README_END"]

README_START, README_END = "<!-- results:start -->", "<!-- results:end -->"
#: ``--quick``: this many periods, and at most ``batch`` robots per controller.
QUICK = {"periods": 0.125, "batch": 4}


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
    """A short run (:data:`QUICK`) for scenario ``name``; explicit ``overrides`` win."""
    cfg = ex.scenario_config(name, overrides)
    quick = {"periods": QUICK["periods"]}
    if cfg.batch > QUICK["batch"]:
        quick["batch"] = QUICK["batch"]
    return {**quick, **(overrides or {})}


def trained_from_checkpoint(path) -> AdaptiveFuzzyController:
    """The checkpoint's controller element the ``unseen`` scenario uses, as a batch-(1,) controller.

    It is the first element of the last ρ variant (``paper_variants(cfg)[-1]``, as in the
    scenario's own training run when no checkpoint is given).
    """
    p = resolve_checkpoint(path)
    ckpt = load_checkpoint(p)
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


def strict_json(x):
    """``x`` with NaN / ±inf replaced by ``None`` (so ``json.dumps(allow_nan=False)`` accepts it)."""
    if isinstance(x, float):
        return x if math.isfinite(x) else None
    if isinstance(x, dict):
        return {str(k): strict_json(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [strict_json(v) for v in x]
    if isinstance(x, torch.Tensor):
        return strict_json(x.tolist())
    return x


def _fmt(v, spec=".2e") -> str:
    return "—" if v is None or (isinstance(v, float) and not math.isfinite(v)) else format(v, spec)


def _joints(values, spec=".2e") -> str:
    return ", ".join(_fmt(v, spec) for v in values)


def _batch_mean(rows) -> list[float]:
    t = torch.tensor(rows, dtype=torch.float64)  # (B, n)
    return t.nanmean(0).tolist() if t.dim() == 2 else [float(t.nanmean())]


def markdown_tables(results: dict) -> str:
    """One table per scenario (batch means where a controller has several robots)."""
    out = []
    for scenario, res in results.items():
        cfg, metrics = res["config"], res["metrics"]
        many = any(len(row["diverged"]) > 1 for row in metrics.values())
        head = ["controller", "RMS e, last period (rad)", "max abs e after period 1 (rad)", "RMS torque (N m)",
                f"periods to abs e < {cfg['tolerance']:g}", "diverged"]
        if many:
            head += ["median RMS e, last period", "95th pct RMS e, last period", "diverged fraction"]
        title = f"**{scenario}** — robot `{cfg['robot']}`, trajectory `{cfg['trajectory']}`, " \
                f"{cfg['periods']:g} periods, {cfg['batch']} robot(s) per controller"
        lines = [title, "", "| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
        for label, row in metrics.items():
            bands = [b for b in row["periods_to_band"] if b is not None and math.isfinite(b)]
            n_div = sum(bool(d) for d in row["diverged"])
            if len(row["diverged"]) == 1:
                band = _fmt(row["periods_to_band"][0], ".0f")
                div = "yes" if n_div else "no"
            else:
                band = f"{_fmt(float(torch.tensor(bands).median()), '.0f')} (median of {len(bands)})" if bands else "—"
                div = f"{n_div}/{len(row['diverged'])}"
            cells = [label, _joints(_batch_mean(row["rms_last_period"])),
                     _joints(_batch_mean(row["max_abs_after_first"])), _joints(_batch_mean(row["rms_torque"]), ".3g"),
                     band, div]
            if many:
                cells += [_joints(row.get("rms_last_period_median", [])), _joints(row.get("rms_last_period_p95", [])),
                          _fmt(row.get("diverged_fraction"), ".3f")]
            lines.append("| " + " | ".join(cells) + " |")
        out.append("\n".join(lines))
    return "\n\n".join(out) + "\n"


def update_readme(path, markdown: str) -> None:
    """Replace the text between :data:`README_START` and :data:`README_END` in ``path``."""
    p = Path(path)
    text = p.read_text()
    i, j = text.find(README_START), text.find(README_END)
    if i < 0 or j < i:
        raise ValueError(f"{p} has no '{README_START}' ... '{README_END}' markers")
    body = f"{README_START}\n<!-- generated by `python -m eval --update-readme {p.name}`; do not edit -->\n\n" \
           f"{markdown}\n"
    p.write_text(text[:i] + body + text[j:])


def evaluate_to(out, names, overrides: dict | None = None, *, trained=None, quick: bool = False,
                echo: Callable[[str], None] | None = None, sweep=None) -> EvalReport:
    """Run ``names`` (scenario keys of :data:`~neurofuzzy.experiments.SCENARIOS`) and write the report to ``out``.

    ``sweep`` (a :class:`neurofuzzy.sweep.Sweep`, e.g. on Ray) shards the scenarios'
    simulations; the numbers written are the same bit for bit.
    """
    from . import plots

    say = echo or (lambda msg: None)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    probe = out / ".write-test"
    probe.write_text("")  # fail early (OSError) on an unwritable directory
    probe.unlink()
    unknown = [n for n in names if n not in ex.SCENARIOS]
    if unknown:
        raise ValueError(f"unknown scenario(s) {unknown}; choose from {list(ex.SCENARIOS)}")
    writer = tb.open_writer(out / "tb")
    results, figures = {}, []
    try:
        for name in names:
            ov = quick_overrides(name, overrides) if quick else dict(overrides or {})
            say(f"scenario {name} ...")
            with using(sweep):
                res = ex.evaluate([name], ov, trained=trained)[name]
            results[name] = res
            tb.log_eval(writer, name, res["metrics"])
            curves = {label: torch.tensor(row["rms_per_period"], dtype=torch.float64)
                      for label, row in res["metrics"].items()}
            fig = plots.learning_curves(curves, title=f"{name}: RMS position error per period")
            path = out / f"learning_{name}.png"
            plots.save(fig, path)
            tb.log_png(writer, f"eval/{name}/learning", path, 0)
            figures.append(path)
            if name == "paper":
                cfg = ExperimentConfig.from_dict(res["config"])
                labels = [v.label for v in ex.paper_variants(cfg)]
                runs = {label: ex.element(res["runs"][label], 0) for label in labels if label in res["runs"]}
                fig = plots.figure4(runs, title="Fig. 4 (paper scenario)")
                path = out / "fig4_paper.png"
                plots.save(fig, path)
                tb.log_png(writer, "eval/paper/fig4", path, 0)
                figures.append(path)
            writer.flush()
    finally:
        writer.close()
    data = {name: {"config": r["config"], "metrics": r["metrics"]} for name, r in results.items()}
    metrics_path = out / "metrics.json"
    metrics_path.write_text(json.dumps(strict_json(data), indent=1, allow_nan=False, ensure_ascii=False) + "\n")
    markdown = markdown_tables(data)
    table = out / "results.md"
    table.write_text(markdown)
    return EvalReport(out, metrics_path, table, figures, out / "tb", markdown, results)
