"""Figures with matplotlib (Agg backend; nothing is shown, figures are returned or saved)."""
from __future__ import annotations

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import torch  # noqa: E402

from ._files import atomic_write  # noqa: E402
from .trajectories import PaperTrajectory  # noqa: E402

__all__ = ["figure4", "learning_curves", "save"]

_STYLES = ["-", ":", "--", "-."]


def figure4(runs: dict[str, dict[str, torch.Tensor]], *, title: str = "") -> plt.Figure:
    """The Fig. 4 layout: (a) position errors, (b) velocity errors, (c) control inputs, per joint.

    Args:
        runs: label → ``{"t": (T,), "e": (T, n), "ed": (T, n), "u": (T, n)}`` for one
            batch element each; the first is drawn solid, the second dotted (as the paper's
            ρ = 0.01 and ρ = 0.5), further ones dashed.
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
    for ax in axes[-1]:
        ax.set_xlabel("t (s)")
    axes[0, -1].legend(fontsize=8)
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    return fig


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
        ax.set_xlabel(f"period ({period:g} s each)")
        ax.set_ylabel("RMS position error (rad)" if j == 0 else "")
        ax.set_title(f"joint {j + 1}", fontsize=9)
        ax.grid(alpha=0.3, which="both")
    axes[0, -1].legend(fontsize=7)
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    return fig


def save(fig: plt.Figure, path) -> None:
    """Write ``fig`` as PNG, atomically (a full disk leaves the previous file or none, never a
    truncated one), and close it."""
    try:
        atomic_write(path, lambda f: fig.savefig(f, format="png", dpi=110))
    finally:
        plt.close(fig)
