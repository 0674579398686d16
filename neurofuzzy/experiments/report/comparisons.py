"""Comparisons between controllers, read off the metrics of an evaluation (nothing typed by hand).

:func:`comparison_bullets` turns the ``metrics.json`` data of :func:`neurofuzzy.app.evaluate.evaluate_to`
into one bullet per comparison, each with the numbers it rests on (medians over the seeds with
their 95 % interval of the median) and what the comparison it states gives, counted (on how
many joints, against how many baselines). A scenario that was not run leaves its bullets out.

A comparison says "lower", "higher", "sooner", "below" or "never" only where the 95 % intervals
of the median say so: "lower" where the two intervals lie apart, "never" where the whole
interval of the median is "never". Where the intervals overlap it says that the difference is
within the seed noise (:func:`interval_order`), with the numbers.
"""
from __future__ import annotations

import math

__all__ = ["comparison_bullets", "fmt", "FUZZY_NO_PRIOR", "interval_order", "from_period"]

#: Label prefix of the fuzzy controller without prior knowledge (random c_u(0)).
FUZZY_NO_PRIOR = "fuzzy ρ="


def _iv(row: dict, key: str, j: int) -> dict:
    return row["summary"][key][j]


def fmt(v, spec=".2e", inf="∞") -> str:
    """One table or bullet value: ``—`` for a missing one, ``inf`` (e.g. "never") for +∞."""
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return "—"
    if isinstance(v, float) and math.isinf(v):
        return inf if v > 0 else "−∞"
    return format(v, spec)


def _f(v, spec=".2e") -> str:
    return fmt(v, spec, inf="never")


def from_period(iv: dict, horizon: float) -> str:
    """When a condition holds for good, from the interval of the median of the period it starts
    (``median``, ``lo``, ``hi``; +∞ = never within ``horizon`` periods): "from period m [lo, hi] on";
    "never within … periods" only where the whole interval is never; otherwise the median seed's
    never, said to be within the seed noise."""
    def never(v):
        return v is None or (isinstance(v, float) and (math.isinf(v) or math.isnan(v)))

    text = f"[{_f(iv.get('lo'), '.0f')}, {_f(iv.get('hi'), '.0f')}]"
    if not never(iv["median"]):
        return f"from period {_f(iv['median'], '.0f')} {text} on"
    if never(iv.get("lo")):
        return f"never within {horizon:g} periods (median and its interval {text})"
    return (f"not within {horizon:g} periods by the median, but its interval {text} includes a finite period: "
            "whether the median seed gets there is within the seed noise")


def _ivs(iv: dict, spec=".2e") -> str:
    return f"{_f(iv['median'], spec)} [{_f(iv['lo'], spec)}, {_f(iv['hi'], spec)}]"


def interval_order(a: dict, b: dict) -> int:
    """``-1`` where ``a``'s interval of the median lies wholly below ``b``'s, ``1`` wholly above, ``0``
    where they overlap (the difference is within the seed noise)."""
    return -1 if a["hi"] < b["lo"] else 1 if b["hi"] < a["lo"] else 0


def _cmp(a: dict, b: dict) -> str:
    """``"lower"``/``"higher"`` where the intervals of ``a`` and ``b`` lie apart, else "within the seed noise"."""
    return {-1: "lower (intervals apart)", 1: "higher (intervals apart)",
            0: "within the seed noise (intervals overlap)"}[interval_order(a, b)]


def _find(metrics: dict, prefix: str) -> list[str]:
    return [label for label in metrics if label.startswith(prefix)]


def _md(label: str) -> str:
    """A controller label inside markdown bold: its ``*`` (as in ``1.05 γ*``) escaped, so it stays a character."""
    return label.replace("*", "\\*")


def _long_horizon(data: dict) -> list[str]:
    res = data.get("paper_long")
    if not res or "long_horizon" not in res:
        return []
    cfg, lh = res["config"], res["long_horizon"]
    out = []
    rhos = [label for label in lh if label.startswith(FUZZY_NO_PRIOR)]
    horizon = cfg["periods"]
    for label in rhos + [label for label in lh if label not in rhos]:
        e = lh[label]
        band = e["periods_to_band"]
        text = (f"`paper_long`, **{_md(label)}**: max abs e stays below {cfg['tolerance']:g} rad "
                f"{from_period(band, horizon)} (median [95 % interval]; range {_f(band['min'], '.0f')}–"
                f"{_f(band['max'], '.0f')}, {band['reached']}/{band['seeds']} seeds reach it within "
                f"{horizon:g} periods)")
        if "overtakes_ablation" in e:
            o = e["overtakes_ablation"]
            text += (f"; it stays below the no-learning ablation {from_period(o, horizon)} (range "
                     f"{_f(o['min'], '.0f')}–{_f(o['max'], '.0f')}, {o['reached']}/{o['seeds']} seeds)")
        out.append(text + ".")
    if len(rhos) >= 2:
        a, b = (lh[r]["periods_to_band"] for r in rhos[:2])
        order = interval_order(a, b)
        nums = f"{_ivs(a, '.0f')} against {_ivs(b, '.0f')} periods"
        out.append("`paper_long`, which ρ enters the band sooner: "
                   + (f"**{_md(rhos[0] if order < 0 else rhos[1])}** ({nums}; the intervals lie apart)." if order else
                      f"the difference is within the seed noise ({nums}; the intervals overlap)."))
    drift = {label: row for label, row in res["metrics"].items() if "theta_drift" in row and label in rhos}
    if drift:
        from ..intervals import median_interval

        parts = []
        for label, row in drift.items():
            d = row["theta_drift"]
            mid = _ivs(median_interval(d["10"]).to_dict(), ".3g") if "10" in d else "—"
            parts.append(f"{label}: abs(θ − θ(0))/abs(θ(0)) = {mid} after period 10, "
                         f"{_ivs(median_interval(d['end']).to_dict(), '.3g')} at the end; bᵀP = "
                         + "; ".join("(" + ", ".join(f"{x:.4g}" for x in p) + ")" for p in row["bTP"]))
        out.append("`paper_long`, why the two ρ lines of a short run coincide — " + " | ".join(parts) + ".")
    return out


def _bias(data: dict) -> list[str]:
    res = data.get("bias")
    if not res:
        return []
    from ..intervals import median_interval

    out = []
    for label, row in res["metrics"].items():
        d = row.get("bias_difference")
        if d:
            out.append(f"`bias`, {label} against C = mean G0 (same seeds): max over t of abs(Δe) = "
                       f"{_ivs(median_interval(d['max_abs']).to_dict())} rad, relative to max abs e "
                       f"{_ivs(median_interval(d['relative']).to_dict())}.")
    return out


def _half_ablation(data: dict) -> list[str]:
    res = data.get("physical")
    if not res:
        return []
    m = res["metrics"]
    fuzzy, abl = _find(m, FUZZY_NO_PRIOR), _find(m, "no learning")
    if not fuzzy or not abl:
        return []
    f, a = m[fuzzy[0]], m[abl[0]]
    n = len(f["summary"]["rms_last_period"])
    below = sum(_iv(f, "rms_last_period", j)["hi"] < 0.5 * _iv(a, "rms_last_period", j)["lo"] for j in range(n))
    nums = "; ".join(f"joint {j + 1}: {_ivs(_iv(f, 'rms_last_period', j))} against half of "
                     f"{_ivs(_iv(a, 'rms_last_period', j))}" for j in range(n))
    return [f"`physical`, {fuzzy[0]} against half the no-learning ablation's last-period RMS error after "
            f"{res['config']['periods']:g} periods: its interval of the median lies below half the ablation's "
            f"interval on **{below} of {n} joints** (elsewhere within the seed noise or above) — {nums}."]


def _prior_vs_ct(data: dict) -> list[str]:
    res = data.get("physical")
    if not res:
        return []
    m = res["metrics"]
    prior, ct = _find(m, "fuzzy + prior"), _find(m, "computed torque, nominal")
    if not prior or not ct:
        return []
    p, c = m[prior[0]], m[ct[0]]
    n = len(p["summary"]["rms_last_period"])
    parts = [f"joint {j + 1}: {_ivs(_iv(p, 'rms_last_period', j))} vs {_ivs(_iv(c, 'rms_last_period', j))}, "
             f"{_cmp(_iv(p, 'rms_last_period', j), _iv(c, 'rms_last_period', j))}" for j in range(n)]
    return ["`physical`, prior-knowledge init against computed torque with the nominal model, last-period RMS "
            "error: " + "; ".join(parts) + "."]


def _joint_orders(f: dict, b: dict, key: str, n: int) -> list[int]:
    return [interval_order(_iv(f, key, j), _iv(b, key, j)) for j in range(n)]


def _pareto_words(res: dict, label: str) -> str:
    """The Pareto verdict of the fuzzy front against baseline ``label`` (``pareto`` section), or ``""``."""
    verdict = res.get("pareto", {}).get("verdicts", {}).get(label)
    return f"; Pareto: the fuzzy controller's front {verdict} this baseline's" if verdict else ""


def _tuned_comparison(data: dict) -> list[str]:
    """The tuned fuzzy controller without prior knowledge against each tuned baseline: error and torque
    on the evaluation seeds, decided by the intervals joint by joint, and the Pareto verdict of the
    tuner trials' fronts (:mod:`neurofuzzy.experiments.pareto`) where it exists."""
    out = []
    for name in ("payload", "montecarlo"):
        res = data.get(name)
        if not res:
            continue
        m = res["metrics"]
        fuzzy = [label for label, row in m.items() if row.get("tuned") == "fuzzy"]
        tuned = [label for label, row in m.items() if row.get("tuned") not in (None, "fuzzy")]
        if not fuzzy or not tuned:
            out.append(f"`{name}`, tuned comparison: not run (no tuned presets in this evaluation).")
            continue
        f = m[fuzzy[0]]
        n = len(f["summary"]["rms_last_period"])
        wins, parts = 0, []
        for label in tuned:
            b = m[label]
            lower = all(o < 0 for o in _joint_orders(f, b, "rms_last_period", n))
            cheaper = all(_iv(f, "rms_torque", j)["hi"] <= _iv(b, "rms_torque", j)["lo"] for j in range(n))
            wins += lower and cheaper
            e = "lower error" if lower else ("higher error" if all(o > 0 for o in _joint_orders(
                f, b, "rms_last_period", n)) else "error within the seed noise on some joint")
            u = "no more torque" if cheaper else "more torque or within the seed noise"
            parts.append(f"{label}: e {', '.join(_ivs(_iv(b, 'rms_last_period', j)) for j in range(n))} rad, "
                         f"u {', '.join(_ivs(_iv(b, 'rms_torque', j), '.3g') for j in range(n))} N m "
                         f"({e}, {u} for the fuzzy{_pareto_words(res, label)})")
        out.append(f"`{name}`, the tuned fuzzy controller without prior knowledge has, on every joint, an interval of "
                   f"the median last-period RMS error below the baseline's and of the whole-run RMS torque not above "
                   f"it against **{wins} of {len(tuned)} tuned baselines** — {fuzzy[0]}: e "
                   f"{', '.join(_ivs(_iv(f, 'rms_last_period', j)) for j in range(n))} rad, u "
                   f"{', '.join(_ivs(_iv(f, 'rms_torque', j), '.3g') for j in range(n))} N m; "
                   + "; ".join(parts) + ".")
        if "skipped" in res.get("pareto", {}):
            out.append(f"`{name}`, Pareto comparison of the tuner trials: skipped — {res['pareto']['skipped']}.")
    return out


def _payload(data: dict) -> list[str]:
    """After the payload change: each controller's last-period error against its own before the change."""
    out = []
    for name in ("payload", "payload_mid"):
        res = data.get(name)
        if not res:
            continue
        parts = []
        for label, row in res["metrics"].items():
            med = row["curve"]["median"]
            P = len(med)
            if P < 4:
                continue
            before = max(0, P // 2 - 1)  # the last whole period before the change (payload at half-way or later)
            ratio = [med[-1][j] / med[before][j] if med[before][j] else math.inf for j in range(len(med[-1]))]
            parts.append(f"{label} ×{', '.join(_f(r, '.2g') for r in ratio)}")
        if parts:
            out.append(f"`{name}`, median RMS error of the last period over that of period {before + 1} (before the "
                       f"payload change), per joint: " + "; ".join(parts) + ".")
    return out


def _robust(data: dict) -> list[str]:
    """What the dead-zone does under a measured state: each fuzzy entry's d0, its time inside the
    dead-zone in the last period and its last-period RMS error."""
    out = []
    for name in ("noise", "quantised", "delay", "saturation"):
        res = data.get(name)
        if not res:
            continue
        parts = []
        for label, row in res["metrics"].items():
            if "d0" not in row or "theorem" not in row:
                continue
            dz = row["theorem"]["summary"]["dead_zone_fraction_last"]
            e = "; ".join(_ivs(iv) for iv in row["summary"]["rms_last_period"])
            parts.append(f"d0 = {row['d0']:.3g}: in the dead-zone {_ivs(dz, '.3f')} of the last period, "
                         f"last-period RMS e {e} rad")
        if parts:
            out.append(f"`{name}`, the fuzzy controller — " + " | ".join(parts) + ".")
    return out


def _divergence(data: dict) -> list[str]:
    out = []
    for name, res in data.items():
        bad = {label: sum(bool(d) for d in row["diverged"]) for label, row in res["metrics"].items()}
        bad = {k: v for k, v in bad.items() if v}
        if bad:
            out.append(f"`{name}`, diverged: " + ", ".join(f"{k} {v}/{res['metrics'][k]['seeds']}"
                                                           for k, v in bad.items()) + ".")
    return out


def comparison_bullets(data: dict) -> str:
    """The bullets (markdown) of every comparison that ``data``'s scenarios allow."""
    lines = (_long_horizon(data) + _bias(data) + _half_ablation(data) + _prior_vs_ct(data) + _payload(data)
             + _tuned_comparison(data) + _robust(data) + _divergence(data))
    if not lines:
        return ""
    return "**Read off the tables below** (generated with them):\n\n" + "\n".join(f"- {x}" for x in lines) + "\n"
