"""TensorBoard logging of training and evaluation runs.

Tags are grouped (CleanRL style), every value against a step (the global control step
for training, the period index or 0 for evaluation):

* ``track/<variant>/e_joint<j>``, ``track/<variant>/u_joint<j>`` — position error and
  torque of the variant's first element (subsampled); ``track/<variant>/rms_period_joint<j>``
  — RMS error of each completed period (batch mean).
* ``adapt/<variant>/V`` — ``½ Σ_i ẽ_iᵀ P_i ẽ_i``, ``ẽ_i = (e_i, ė_i)`` (the tracking part of
  the Lyapunov function, eq. 19) from the recorded errors and the controller's ``P``;
  ``adapt/<variant>/theta_norm_<block>`` — ``‖θ_c‖`` and ``‖ω‖`` (first element);
  ``adapt/<variant>/dead_zone_fraction`` and ``projection_fraction`` — share of the
  variant's robots (and samples since the last point) in the dead-zone / projecting.
* ``params/<variant>/<block>`` — histograms of ``theta_c``, ``alpha``, ``omega``.
* ``eval/<scenario>/<controller>/…`` — evaluation metrics and curves.
* ``hparams/settings`` — the run's config as a markdown table; ``figures/fig4`` the Fig. 4 image.

Shape symbols: ``T`` recorded samples, ``B`` batch, ``n`` joints, ``m`` rules.
"""
from __future__ import annotations

import re
from pathlib import Path

import torch

__all__ = ["slug", "slugs", "open_writer", "lyapunov_tracking", "log_settings", "log_chunk", "log_parameters",
           "log_period_rms", "log_png", "log_eval"]


def slug(label: str) -> str:
    """A short TensorBoard-safe tag part: ``"fuzzy ρ=0.01 (run at 0.05137 = 1.05 γ*)"`` → ``"fuzzy_rho_0.01"``.

    Parenthesised remarks are dropped; use :func:`slugs` for a set of labels (it keeps
    them where dropping would make two tags equal).
    """
    short = re.sub(r"\s*\([^)]*\)", "", label)
    return _slug(short if short.strip() else label)


def slugs(labels) -> dict[str, str]:
    """label → tag part, unique over ``labels``."""
    short = {label: slug(label) for label in labels}
    if len(set(short.values())) == len(short):
        return short
    return {label: _slug(label) for label in labels}


def _slug(label: str) -> str:
    s = label.replace("ρ", "rho").replace("γ*", "gamma").replace("–", "-")
    s = re.sub(r"[^A-Za-z0-9_.\-]+", "_", s)
    return s.strip("_") or "_"


def open_writer(logdir, purge_step: int | None = None):
    """A ``SummaryWriter`` on ``logdir``; ``purge_step`` hides events at or after it (resume)."""
    from torch.utils.tensorboard import (
        SummaryWriter,  # imported lazily: tensorboard is heavy
    )

    Path(logdir).mkdir(parents=True, exist_ok=True)
    # max_queue: a run logs a few thousand scalars per chunk; with torch's default queue of 10,
    # each add_scalar waited for the writer thread to write the one before
    return SummaryWriter(log_dir=str(logdir), purge_step=purge_step, flush_secs=30, max_queue=1000)


def lyapunov_tracking(e: torch.Tensor, ed: torch.Tensor, P: torch.Tensor) -> torch.Tensor:
    """``V_e = ½ Σ_i ẽ_iᵀ P_i ẽ_i`` with ``ẽ_i = (e_i, ė_i)``.

    Shape: ``e, ed: (T, B, n)``, ``P: (B, n, 2, 2)`` → ``(T, B)``.
    """
    x = torch.stack([e, ed], dim=-1).to(P.dtype)  # (T, B, n, 2)
    return 0.5 * torch.einsum("tbni,bnij,tbnj->tb", x, P, x)


def log_settings(writer, cfg_dict: dict, extra: dict | None = None) -> None:
    """The run's settings as a markdown table under ``hparams/settings`` (step 0)."""
    rows = {**cfg_dict, **(extra or {})}
    lines = ["| setting | value |", "|---|---|"]
    lines += [f"| {k} | `{v}` |" for k, v in rows.items()]
    writer.add_text("hparams/settings", "\n".join(lines), 0)


def log_chunk(writer, groups: dict[str, slice], chunk: dict[str, torch.Tensor], steps: torch.Tensor,
              P: torch.Tensor, every: int = 1) -> None:
    """Per-sample scalars of one simulated chunk.

    Args:
        groups: variant label → slice of batch elements.
        chunk: ``{"e", "ed", "u": (T, B, n), "diag/<name>": (T, B)}`` of the chunk.
        steps: ``(T,)`` global control step of every recorded row.
        P: ``(B, n, 2, 2)`` the controller's Riccati solutions.
        every: log one row in ``every`` (fractions average over the rows in between).
    """
    e, ed, u = chunk["e"], chunk["ed"], chunk["u"]
    T, _, n = e.shape
    if T == 0:
        return
    rows = list(range(0, T, every))
    V = lyapunov_tracking(e, ed, P)[rows].cpu()  # (R, B)
    dz, pr = chunk.get("diag/in_dead_zone"), chunk.get("diag/projecting")
    tags = slugs(groups)
    for label, s in groups.items():
        tag = tags[label]
        b = s.start
        e_b, u_b, V_b = e[rows, b].tolist(), u[rows, b].tolist(), V[:, b].tolist()  # (R, n), (R, n), (R,)
        fractions = {}
        for name, d in (("dead_zone_fraction", dz), ("projection_fraction", pr)):
            if d is not None:  # share of the variant's robots and of the rows since the previous point
                per_row = d[:, s].double().mean(1).cpu()  # (T,)
                fractions[name] = [float(per_row[r:r + every].mean()) for r in rows]
        for i, r in enumerate(rows):
            step = int(steps[r])
            for j in range(n):
                writer.add_scalar(f"track/{tag}/e_joint{j + 1}", e_b[i][j], step)
                writer.add_scalar(f"track/{tag}/u_joint{j + 1}", u_b[i][j], step)
            writer.add_scalar(f"adapt/{tag}/V", V_b[i], step)
            for name, vals in fractions.items():
                writer.add_scalar(f"adapt/{tag}/{name}", vals[i], step)

def log_parameters(writer, controller, groups: dict[str, slice], step: int) -> None:
    """``‖θ‖`` per block (first element of each variant) and histograms of every block."""
    blocks = {"theta_c": controller.implication.theta_c, "alpha": controller.implication.alpha,
              "omega": controller.defuzzification.omega}
    tags = slugs(groups)
    for label, s in groups.items():
        tag = tags[label]
        for name, p in blocks.items():
            x = p.detach()[s]
            if name != "alpha":
                writer.add_scalar(f"adapt/{tag}/theta_norm_{name}", float(x[0].norm()), step)
            writer.add_histogram(f"params/{tag}/{name}", x.flatten().double().cpu(), step)


def log_period_rms(writer, groups: dict[str, slice], rms: torch.Tensor, steps: list[int], first: int = 0) -> None:
    """RMS error of completed periods ``first..`` (batch mean over each variant).

    Shape: ``rms: (P, B, n)``; ``steps[p]`` the control step at the end of period ``p``.
    """
    tags = slugs(groups)
    for label, s in groups.items():
        tag = tags[label]
        for p in range(first, rms.shape[0]):
            for j in range(rms.shape[-1]):
                writer.add_scalar(f"track/{tag}/rms_period_joint{j + 1}", float(rms[p, s, j].mean()), steps[p])


def log_png(writer, tag: str, path, step: int) -> None:
    """A PNG file as an image (cheaper than re-rendering the figure)."""
    import matplotlib.image

    img = matplotlib.image.imread(str(path))  # (H, W, 3 | 4) float in [0, 1]
    writer.add_image(tag, img[..., :3], step, dataformats="HWC")


def log_eval(writer, scenario: str, metrics: dict[str, dict]) -> None:
    """``eval/<scenario>/<controller>/…``: last-period RMS per joint (mean over the seeds, step 0),
    RMS torque, diverged fraction, and the median RMS-per-period curve over the seeds (step = window)."""
    tags = slugs(metrics)
    for label, row in metrics.items():
        tag = f"eval/{_slug(scenario)}/{tags[label]}"
        last = torch.tensor(row["rms_last_period"], dtype=torch.float64)  # (B, n)
        torque = torch.tensor(row["rms_torque"], dtype=torch.float64)
        for j in range(last.shape[-1]):
            writer.add_scalar(f"{tag}/rms_last_period_joint{j + 1}", float(last[:, j].mean()), 0)
            writer.add_scalar(f"{tag}/rms_torque_joint{j + 1}", float(torque[:, j].mean()), 0)
        writer.add_scalar(f"{tag}/diverged_fraction", float(row.get("diverged_fraction", 0.0)), 0)
        for p, vals in enumerate(row.get("curve", {}).get("median", [])):
            for j, v in enumerate(vals):
                writer.add_scalar(f"{tag}/rms_period_joint{j + 1}", float(v), p + 1)


