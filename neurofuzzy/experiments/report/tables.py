"""The results as markdown: one table per scenario, its long-horizon, theorem and measurement tables.

:func:`markdown_tables` is what ``python -m eval`` writes to ``results.md``: a small headline table
(:func:`headline_table`, between :data:`HEADLINE_START` / :data:`HEADLINE_END`), the comparison
bullets and every scenario's tables. :func:`update_readme` (``--update-readme FILE``) puts that
text into ``FILE`` by its markers:

- between ``<!-- results:start -->`` / ``<!-- results:end -->``: the whole text (the results page
  of the documentation, ``docs/results.md``);
- between ``<!-- results-headline:start -->`` / ``<!-- results-headline:end -->``: the headline
  table only (the README's front page). A file with these markers also updates the results
  page :data:`RESULTS_PAGE` beside it (relative to the file's folder) where that page exists, so
  ``python -m eval --out results --update-readme README.md`` rewrites both.

Cells are ``median [lo, hi]`` over the seeds, the interval the 95 % order-statistic interval of
the median (:mod:`neurofuzzy.experiments.intervals`).
"""
from __future__ import annotations

import math
from pathlib import Path

from ..._files import atomic_write
from ...errors import ConfigError
from .. import results as R
from .comparisons import fmt as _fmt
from .comparisons import comparison_bullets

__all__ = ["markdown_tables", "headline_table", "whole_run_table", "perturbation_table", "pareto_table",
           "update_readme", "README_START", "README_END", "HEADLINE_START",
           "HEADLINE_END", "RESULTS_PAGE", "HEADLINE_SCENARIOS"]

README_START, README_END = "<!-- results:start -->", "<!-- results:end -->"
HEADLINE_START, HEADLINE_END = "<!-- results-headline:start -->", "<!-- results-headline:end -->"
#: The page that a file with headline markers updates too, relative to that file's folder.
RESULTS_PAGE = "docs/results.md"
#: The scenarios of the headline table, in column order (those present in a run are shown).
HEADLINE_SCENARIOS = ("physical", "payload", "montecarlo", "mujoco")


def _cell(intervals: list[dict], spec: str) -> str:
    """``median [lo, hi]`` per joint, joints separated by ``<br>``."""
    return "<br>".join(f"{_fmt(iv['median'], spec)} [{_fmt(iv['lo'], spec)}, {_fmt(iv['hi'], spec)}]"
                       for iv in intervals)


def _periods(iv: dict) -> str:
    """``median [lo, hi]`` of a count of periods; ``+inf`` (never) reads "never"."""
    def one(v):
        return "never" if v is None or v == math.inf else _fmt(v, ".0f")
    return f"{one(iv['median'])} [{one(iv['lo'])}, {one(iv['hi'])}]"


def _range_cell(r: dict) -> str:
    """``median [lo, hi]`` (95 % interval of the median), then the range over the seeds that get there."""
    if r["reached"] == 0:
        return f"never (0/{r['seeds']})"
    return (f"{_periods(r)}; range {_fmt(r['min'], '.0f')}–{_fmt(r['max'], '.0f')} "
            f"({r['reached']}/{r['seeds']} seeds)")


def _seeds_cell(row: dict) -> str:
    """``"1 run"`` for an entry no seed changes (a baseline on an unsampled plant), else the seed count."""
    return "1 run" if row.get("deterministic") else str(row["seeds"])


def _plant_note(cfg: dict, metrics: dict) -> str:
    """What the seeds of a scenario vary: the sampled robot, or only the fuzzy controller's own draws
    (and which entries are then one run)."""
    if cfg.get("uncertainty", 0) > 0:
        return f"plant sampled per seed (masses and rotor inertias ±{100 * cfg['uncertainty']:g} %)"
    once = any(row.get("deterministic") for row in metrics.values())
    return ("one plant (not sampled): the seeds vary the fuzzy controller's own draws"
            + ("; each baseline is 1 run" if once else ""))


def _coverage_note(metrics: dict) -> str:
    covs = sorted({iv["coverage"] for row in metrics.values() for iv in row["summary"]["rms_last_period"]})
    seeds = sorted({row["seeds"] for row in metrics.values()})
    return (f"seeds per entry: {', '.join(map(str, seeds))}; cells: median [95 % interval of the median] "
            f"(order statistics, exact coverage {', '.join(f'{100 * c:.1f} %' for c in covs)})")


def markdown_tables(results: dict) -> str:
    """Per scenario: the metrics table (median and interval per joint), then the long-horizon and
    theorem tables where the scenario has them, then its measured explanations."""
    bullets = comparison_bullets(results)
    headline = headline_table(results)
    out = [f"{HEADLINE_START}\n{headline}\n{HEADLINE_END}"] if headline else []
    out += [bullets] if bullets else []
    for scenario, res in results.items():
        cfg, metrics = res["config"], res["metrics"]
        head = ["controller", "seeds"] + [h for _, h, _ in R.METRICS] + \
            [f"periods to abs e < {cfg['tolerance']:g}", "diverged"]
        title = f"**{scenario}** — robot `{cfg['robot']}`, trajectory `{cfg['trajectory']}`, " \
                f"{cfg['periods']:g} periods; {_plant_note(cfg, metrics)}; {_coverage_note(metrics)}"
        lines = [title, "", "| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
        for label, row in metrics.items():
            cells = [label, _seeds_cell(row)] + [_cell(row["summary"][k], spec) for k, _, spec in R.METRICS]
            cells += [_periods(row["summary"]["periods_to_band"][0]),
                      f"{sum(bool(d) for d in row['diverged'])}/{row['seeds']}"]
            lines.append("| " + " | ".join(cells) + " |")
        out.append("\n".join(lines))
        out += [t for t in (whole_run_table(scenario, metrics), perturbation_table(scenario, metrics),
                            pareto_table(scenario, res.get("pareto"))) if t]
        if res.get("long_horizon"):
            out.append(_long_horizon_table(scenario, res["long_horizon"], cfg))
        theorem = {label: row["theorem"] for label, row in metrics.items() if "theorem" in row}
        if theorem:
            out.append(_theorem_table(scenario, theorem))
        out += _measured_explanations(scenario, metrics)
    return "\n\n".join(out) + "\n"


def _long_horizon_table(scenario: str, lh: dict, cfg: dict) -> str:
    ats = sorted({int(p) for e in lh.values() for p in e["rms_at"]})
    head = ["controller", f"periods until max abs e stays < {cfg['tolerance']:g} rad",
            "periods until it stays below the ablation"] + [f"RMS e in period {p} (rad)" for p in ats]
    lines = [f"**{scenario}, long horizon** — per seed, the number of whole periods before the condition holds "
             f"for every later period: median [95 % interval of the median]; range over the seeds that reach it",
             "",
             "| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for label, e in lh.items():
        over = _range_cell(e["overtakes_ablation"]) if "overtakes_ablation" in e else "—"
        cells = [label, _range_cell(e["periods_to_band"]), over] + \
            [_cell(e["rms_at"][str(p)], ".2e") if str(p) in e["rms_at"] else "—" for p in ats]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def whole_run_table(scenario: str, metrics: dict) -> str:
    """The metrics of the whole run (:data:`~neurofuzzy.experiments.results.WHOLE_RUN_METRICS`, and the
    payload step's where the scenario has one), median [interval] per joint; empty for rows written
    without them."""
    rows = {label: row for label, row in metrics.items() if "rms_whole_run" in row["summary"]}
    if not rows:
        return ""
    keys = R.WHOLE_RUN_METRICS + [m for m in R.STEP_METRICS if all(m[0] in r["summary"] for r in rows.values())]
    head = ["controller"] + [h for _, h, _ in keys] + ["seeds over U_max"]
    lines = [f"**{scenario}, the whole run** — the start-up transient, the torque after it, the peak against the "
             f"tuner's limit U_max{' and the payload step' if len(keys) > len(R.WHOLE_RUN_METRICS) else ''}; "
             "median [95 % interval of the median]", "", "| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for label, row in rows.items():
        cells = [label] + [_periods(row["summary"][k][0]) if k == "periods_to_reenter_band" else
                           _cell(row["summary"][k], spec) for k, _, spec in keys]
        cells.append(f"{sum(v > 1 for v in row['peak_torque_over_limit'])}/{row['seeds']}")
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def perturbation_table(scenario: str, metrics: dict) -> str:
    """Per rerun entry and metric: the largest relative change over the seeds when θ(0) was perturbed,
    and how many seeds changed by more than 1 % (``max (k/S)``, per joint); empty without reruns."""
    rows = {label: row for label, row in metrics.items() if "perturbation" in row}
    if not rows:
        return ""
    first = next(iter(rows.values()))["perturbation"]
    keys = [(k, h) for k, h, _ in R.METRICS + R.WHOLE_RUN_METRICS + R.STEP_METRICS
            if k in first["max"] and k != "peak_torque_over_limit"]  # the peak torque's change, scaled
    keys.append(("periods_to_band", "periods to the band"))
    head = ["controller"] + [h for _, h in keys]
    lines = [f"**{scenario}, θ(0) perturbed by {first['rel']:g} (relative)** — per metric, the largest relative "
             f"change over the seeds, and (in parentheses) the seeds that changed by more than "
             f"{100 * first['unstable_above']:g} %: a figure that moves far more than {first['rel']:g} amplifies "
             "rounding: any rounding-level change of the run moves it as much", "", "| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for label, row in rows.items():
        pr, S = row["perturbation"], row["seeds"]
        cells = [label] + ["<br>".join("—" if m is None or math.isnan(m) else f"{_fmt(m, '.1e')} ({o}/{S})"
                                       for m, o in zip(pr["max"][k], pr["over"][k])) for k, _ in keys]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def pareto_table(scenario: str, pareto: dict | None) -> str:
    """The Pareto verdicts of a tuned scenario (:func:`neurofuzzy.experiments.pareto.pareto_section`),
    or the reason they are skipped; empty for a scenario without the section."""
    if not pareto:
        return ""
    title = (f"**{scenario}, tuned: the fuzzy controller's Pareto front against each baseline's** — fronts of "
             "last-period RMS error against whole-run RMS torque over the feasible tuner trials (no diverged "
             f"robot, peak within U_max; `neurofuzzy.experiments.pareto`)")
    if "skipped" in pareto:
        return f"{title}: skipped — {pareto['skipped']}."
    t = pareto["trials"]
    head = ["tuned baseline", "the fuzzy front …", "trials (feasible) of the baseline", "front points"]
    lines = [title, "", "| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    by_label = {v["label"]: v for v in t.values()}
    for label, verdict in pareto["verdicts"].items():
        b = by_label.get(label)
        lines.append(f"| {label} | {verdict} | " + (f"{b['trials']} ({len(b['points'])}) | {len(b['front'])} |"
                                                    if b else "— | — |"))
    f = t["fuzzy"]
    lines.append(f"| (the fuzzy controller itself) | — | {f['trials']} ({len(f['points'])}) | {len(f['front'])} |")
    return "\n".join(lines)


def _measured_explanations(scenario: str, metrics: dict) -> list[str]:
    """Tables of the ``theta_drift`` / ``bTP`` and ``bias_difference`` measurements, where present."""
    out = []
    drift = {label: row for label, row in metrics.items() if "theta_drift" in row}
    if drift:
        keys = [k for k in ("10", "end") if any(k in r["theta_drift"] for r in drift.values())]
        head = ["controller"] + [f"abs(θ − θ(0)) / abs(θ(0)) after {'period 10' if k == '10' else 'the last period'}"
                                 for k in keys] + ["bᵀP per joint"]
        lines = [f"**{scenario}, how far θ moved and bᵀP** — median [95 % interval of the median] over the seeds", "",
                 "| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
        for label, row in drift.items():
            cells = [label] + [_cell([R.median_interval(row["theta_drift"][k]).to_dict()], ".3g")
                               if k in row["theta_drift"] else "—" for k in keys]
            cells.append("; ".join("(" + ", ".join(f"{x:.4g}" for x in p) + ")" for p in row["bTP"]))
            lines.append("| " + " | ".join(cells) + " |")
        out.append("\n".join(lines))
    bias = {label: row["bias_difference"] for label, row in metrics.items() if "bias_difference" in row}
    if bias:
        head = ["run against its C = mean G0 twin", "seeds", "max over t of abs(e_C=1 − e_mean) (rad)",
                "the same / max abs e"]
        lines = [f"**{scenario}, C = 1 against C = mean G0** — the same seeds, every control step; "
                 "median [95 % interval of the median]", "", "| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
        for label, d in bias.items():
            lines.append(f"| {label} | {len(d['max_abs'])} | "
                         f"{_cell([R.median_interval(d['max_abs']).to_dict()], '.2e')} | "
                         f"{_cell([R.median_interval(d['relative']).to_dict()], '.2e')} |")
        out.append("\n".join(lines))
    return out


def _theorem_table(scenario: str, theorem: dict) -> str:
    head = ["controller", "time in the dead-zone, whole run", "time in the dead-zone, last period",
            "seeds whose e stays in the dead-zone set for the whole last period (d0)", "max over i of abs θ_i",
            "seeds within radius + ε*", "time projecting"]
    lines = [f"**{scenario}, the theorem measured** — median [95 % interval of the median] over the seeds", "",
             "| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for label, t in theorem.items():
        S = len(t["theta_max"])
        sm = t["summary"]
        cells = [label, _cell([sm["dead_zone_fraction"]], ".3f"), _cell([sm["dead_zone_fraction_last"]], ".3f"),
                 f"{t['in_residual_set']}/{S} ({t['d0']:g})",
                 _cell([sm["theta_max"]], ".4g"), f"{t['theta_within_bound']}/{S} ({t['theta_bound']:g})",
                 _cell([sm["projection_fraction"]], ".3f")]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def headline_table(results: dict) -> str:
    """Every controller of the :data:`HEADLINE_SCENARIOS` scenarios of ``results`` (in the order
    they first appear: the tuned presets of ``payload`` and ``montecarlo`` included), one column per
    headline scenario present: the median over the seeds of the last-period RMS error per joint
    (``—`` where a scenario has no such controller). Empty when no headline scenario ran."""
    names = [s for s in HEADLINE_SCENARIOS if s in results]
    if not names:
        return ""
    head = ["controller"] + [f"`{s}`: median RMS e, last period (rad)" for s in names]
    lines = ["| " + " | ".join(head) + " |", "|---|" + "---|" * len(names)]
    for label in dict.fromkeys(label for s in names for label in results[s]["metrics"]):
        cells = [label]
        for s in names:
            row = results[s]["metrics"].get(label)
            cells.append("—" if row is None else
                         ", ".join(_fmt(iv["median"], ".2e") for iv in row["summary"]["rms_last_period"]))
        lines.append("| " + " | ".join(cells) + " |")
    seeds = sorted({row["seeds"] for s in names for row in results[s]["metrics"].values()})
    return (f"Median over the seeds ({', '.join(map(str, seeds))} per entry) of each joint's RMS tracking "
            f"error over the last period:\n\n" + "\n".join(lines))


def _between(text: str, start: str, end: str) -> tuple[int, int] | None:
    i, j = text.find(start), text.find(end)
    return (i, j) if i >= 0 and j > i else None


def _replace(text: str, span: tuple[int, int], start: str, body: str, name: str) -> str:
    note = f"<!-- generated by `python -m eval --update-readme {name}`; do not edit -->"
    return text[:span[0]] + f"{start}\n{note}\n\n{body}\n" + text[span[1]:]


def update_readme(path, markdown: str, *, command_file: str | None = None) -> None:
    """Put :func:`markdown_tables`' text into ``path`` by its markers (module docstring): the whole
    text between :data:`README_START` / :data:`README_END`, the headline table between
    :data:`HEADLINE_START` / :data:`HEADLINE_END`; a file with headline markers also updates
    :data:`RESULTS_PAGE` beside it, where that page has results markers. ``command_file`` is the
    file name the generated-by note gives (default ``path``'s). Raises :class:`ConfigError` if
    ``path`` has neither pair of markers."""
    p = Path(path)
    name = command_file or p.name
    text = p.read_text()
    full, head = _between(text, README_START, README_END), _between(text, HEADLINE_START, HEADLINE_END)
    if full is None and head is None:
        raise ConfigError(f"{p} has neither '{README_START}' ... '{README_END}' nor "
                          f"'{HEADLINE_START}' ... '{HEADLINE_END}' markers")
    if head is not None and full is None:
        inner = _between(markdown, HEADLINE_START, HEADLINE_END)
        table = markdown[inner[0] + len(HEADLINE_START):inner[1]].strip() if inner else "(no headline scenario ran)"
        text = _replace(text, head, HEADLINE_START, table, name)
        page = p.parent / RESULTS_PAGE
        if page.is_file() and _between(page.read_text(), README_START, README_END):
            update_readme(page, markdown, command_file=name)
    else:
        text = _replace(text, full, README_START, markdown, name)
    atomic_write(p, lambda f: f.write(text.encode()))
