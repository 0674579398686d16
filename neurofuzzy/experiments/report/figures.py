"""Figures with matplotlib (Agg backend; nothing is shown, figures are returned or saved)."""
from __future__ import annotations

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import torch  # noqa: E402

from ..._files import atomic_write  # noqa: E402
from ...sim.trajectories import PaperTrajectory  # noqa: E402

__all__ = ["figure4", "learning_curves", "learning_bands", "seed_boxes", "pareto_fronts", "save", "TORQUE_CLIP_AFTER"]

#: Fig. 4's torque axes are scaled to the torque after this time (s); an inset shows the start.
TORQUE_CLIP_AFTER = 0.5

_STYLES = ["-", ":", "--", "-."]


def figure4(runs: dict[str, dict[str, torch.Tensor]], *, title: str = "") -> plt.Figure:
    """The Fig. 4 layout: (a) position errors, (b) velocity errors, (c) control inputs, per joint.

    Args:
        runs: label → ``{"t": (T,), "e": (T, n), "ed": (T, n), "u": (T, n)}`` for one
            batch element each; the first is drawn solid, the second dotted (as the paper's
            ρ = 0.01 and ρ = 0.5), further ones dashed.

    The torque panels (c) are scaled to the torque after :data:`TORQUE_CLIP_AFTER` seconds
    (the start from the paper's q(0) far off the trajectory reaches thousands of N m and would
    flatten the rest); an inset in each shows the first seconds at full scale, and the panel
    title says the axis is clipped.
    """
    first = next(iter(runs.values()))
    n = first["e"].shape[-1]
    fig, axes = plt.subplots(3, n, figsize=(5.0 * n, 8.0), sharex=True, squeeze=False)
    rows = [("e", "position error (rad)"), ("ed", "velocity error (rad/s)"), ("u", "control input (N m)")]
    for r, (key, label) in enumerate(rows):
        for j in range(n):
            ax = axes[r, j]
            for k, (name, run) in enumerate(runs.items()):
                ax.plot(run["t"].cpu(), run[key][:, j].cpu(), _STYLES[k % len(_STYLES)], lw=1.0, label=name)
            ax.set_ylabel(label if j == 0 else "")
            ax.set_title(f"({'abc'[r]}) joint {j + 1}", fontsize=9)
            ax.grid(alpha=0.3)
            if key == "u":
                _clip_torque(ax, runs, j)
    for ax in axes[-1]:
        ax.set_xlabel("t (s)")
    axes[0, -1].legend(fontsize=8)
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    return fig


def _clip_torque(ax, runs, j: int) -> None:
    """Scale the axis to ``|u|`` after :data:`TORQUE_CLIP_AFTER` s; inset: the first seconds, full scale."""
    late = [run["u"][run["t"] >= TORQUE_CLIP_AFTER, j] for run in runs.values()]
    late = torch.cat([x for x in late if x.numel()]) if any(x.numel() for x in late) else None
    if late is None:
        return
    full = max(float(run["u"][:, j].abs().max()) for run in runs.values())
    lo, hi = float(late.min()), float(late.max())
    if full <= 1.5 * max(abs(lo), abs(hi)):
        return  # nothing to clip
    pad = 0.08 * (hi - lo + 1e-12)
    ax.set_ylim(lo - pad, hi + pad)
    ax.set_title(ax.get_title() + f", axis clipped to t ≥ {TORQUE_CLIP_AFTER:g} s (inset: start, full scale)",
                 fontsize=8)
    t_end = float(next(iter(runs.values()))["t"][-1])
    inset = ax.inset_axes([0.58, 0.58, 0.4, 0.38])
    for k, run in enumerate(runs.values()):
        keep = run["t"] <= min(t_end, 20 * TORQUE_CLIP_AFTER)
        inset.plot(run["t"][keep].cpu(), run["u"][keep, j].cpu(), _STYLES[k % len(_STYLES)], lw=0.8)
    inset.tick_params(labelsize=6)
    inset.grid(alpha=0.3)


def learning_curves(curves: dict[str, torch.Tensor], *, period: float = PaperTrajectory.period,
                    title: str = "") -> plt.Figure:
    """RMS position error per period, one panel per joint, log scale.

    Args:
        curves: label → ``(P, n)`` RMS per period.
    """
    n = next(iter(curves.values())).shape[-1]
    fig, axes = plt.subplots(1, n, figsize=(5.0 * n, 3.6), squeeze=False)
    for j in range(n):
        ax = axes[0, j]
        for k, (name, c) in enumerate(curves.items()):
            periods = torch.arange(1, c.shape[0] + 1)
            ax.semilogy(periods, c[:, j].cpu().clamp_min(1e-12), _STYLES[k % len(_STYLES)], marker="o", ms=3,
                        lw=1.0, label=name)
        _per_period_axes(ax, j, period, f"joint {j + 1}", 9)
    return _finish_per_joint(fig, axes, title, 7)


def _per_period_axes(ax, j: int, period: float, panel_title: str, fontsize: float) -> None:
    ax.set_xlabel(f"period ({period:g} s each)")
    ax.set_ylabel("RMS position error (rad)" if j == 0 else "")
    ax.set_title(panel_title, fontsize=fontsize)
    ax.grid(alpha=0.3, which="both")


def _finish_per_joint(fig, axes, title: str, legend_size: float) -> plt.Figure:
    axes[0, -1].legend(fontsize=legend_size)
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    return fig


def learning_bands(curves: dict[str, dict], *, window: float = PaperTrajectory.period, title: str = "",
                   tol: float | None = None) -> plt.Figure:
    """Median RMS position error per window over the seeds, with the 95 % interval of the median as a band.

    Args:
        curves: label → ``{"median", "lo", "hi"}``, each ``(W, n)`` (lists or tensors), windows of
            ``window`` seconds (the trajectory period for a full run; shorter for ``--quick``).
        tol: a tolerance band to draw (rad), or None.
    """
    first = torch.as_tensor(next(iter(curves.values()))["median"])
    n = first.shape[-1]
    period = PaperTrajectory.period
    fig, axes = plt.subplots(1, n, figsize=(5.5 * n, 3.8), squeeze=False)
    for j in range(n):
        ax = axes[0, j]
        for k, (name, c) in enumerate(curves.items()):
            med, lo, hi = (torch.as_tensor(c[key], dtype=torch.float64)[:, j].clamp(1e-12, 1e12) for key in
                           ("median", "lo", "hi"))
            x = (torch.arange(1, med.shape[0] + 1, dtype=torch.float64) * window / period)
            line, = ax.semilogy(x, med, _STYLES[k % len(_STYLES)], lw=1.0, label=name,
                                marker="o" if med.shape[0] <= 30 else None, ms=2.5)
            ax.fill_between(x, lo, hi, color=line.get_color(), alpha=0.18, lw=0)
        if tol is not None:
            ax.axhline(tol, color="k", lw=0.6, ls=(0, (1, 3)))
        _per_period_axes(ax, j, period, f"joint {j + 1}: median over seeds, band: 95 % interval of the median", 8)
    return _finish_per_joint(fig, axes, title, 6)


def seed_boxes(values: dict[str, torch.Tensor], *, ylabel: str, title: str = "") -> plt.Figure:
    """One box per controller and joint of a per-seed metric (box: quartiles, line: median, whiskers:
    1.5 IQR, dots: every seed), log scale.

    Args:
        values: label → ``(S, n)`` per-seed values (non-finite ones are left out and counted in the label).
    """
    n = next(iter(values.values())).shape[-1]
    fig, axes = plt.subplots(1, n, figsize=(max(5.0, 0.9 * len(values) + 2) * n, 4.6), squeeze=False)
    for j in range(n):
        ax = axes[0, j]
        data, names = [], []
        for label, v in values.items():
            x = torch.as_tensor(v, dtype=torch.float64)[:, j]
            ok = x[torch.isfinite(x) & (x > 0)]
            missing = x.numel() - ok.numel()
            data.append(ok.numpy() if ok.numel() else [float("nan")])
            names.append(label + (f" ({missing} non-finite)" if missing else "") + f", S={x.numel()}")
        ax.boxplot(data, vert=True, showfliers=False)
        for k, d in enumerate(data):
            ax.plot([k + 1] * len(d), d, ".", ms=2, alpha=0.4, color="k")
        ax.set_yscale("log")
        ax.set_xticks(range(1, len(names) + 1), names, rotation=35, ha="right", fontsize=6)
        ax.set_ylabel(ylabel if j == 0 else "")
        ax.set_title(f"joint {j + 1}", fontsize=9)
        ax.grid(alpha=0.3, which="both", axis="y")
    if title:
        fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    return fig


def pareto_fronts(section: dict, *, title: str = "") -> plt.Figure:
    """Last-period error against whole-run torque: every tuned controller's feasible tuner trials as
    points, its Pareto front as a step line and its evaluated median as a star
    (``section``: :func:`neurofuzzy.experiments.pareto.pareto_section`'s ``"trials"``; log axes)."""
    fig, ax = plt.subplots(figsize=(7.5, 5.0))
    for k, (controller, t) in enumerate(section.items()):
        color = f"C{k % 10}"
        if t["points"]:
            u, e = zip(*t["points"])
            ax.scatter(u, e, s=6, alpha=0.35, color=color)
        if t["front"]:
            u, e = zip(*t["front"])
            ax.step(u, e, where="post", color=color, lw=1.5, label=f"{t['label']} ({len(t['points'])} feasible)")
        ax.scatter(*t["evaluated"], marker="*", s=120, color=color, edgecolor="k", zorder=3)
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("whole-run RMS torque, mean over joints (N m)")
    ax.set_ylabel("last-period RMS error, mean over joints (rad)")
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=8)
    if title:
        ax.set_title(title, fontsize=10)
    fig.tight_layout()
    return fig


def save(fig: plt.Figure, path) -> None:
    """Write ``fig`` as PNG, atomically (a full disk leaves the previous file or none, never a
    truncated one), and close it."""
    try:
        atomic_write(path, lambda f: fig.savefig(f, format="png", dpi=110))
    finally:
        plt.close(fig)
