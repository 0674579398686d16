"""Memory checks before a run allocates: the bytes its sizes ask for, against the memory available.

Every size that sets an allocation (``batch``, the ρ variants, ``trajectory_samples`` and
``region_samples``, the rows held between checkpoints; ``python -m tune``'s ``--batch × --robots``)
is turned into an estimate of the bytes the run needs *before* anything of that size is
built; a run whose estimate exceeds the available memory (``MemAvailable`` of
``/proc/meminfo``, else the free physical pages; on a CUDA device the device's free memory) is
refused with one line that gives both numbers. The estimate (:func:`run_bytes`) measures the per-element tensors of the same
controller built for one element and adds the simulation's per-element state and the recorded
rows held at once; it is an estimate, meant to refuse what cannot fit (a typo such as
``batch=100000000``), not to budget a run to the last megabyte. Where the available memory
cannot be read, nothing is refused.

The estimate is made on the CPU whatever the run's device (its one-element controller is
small, and a tensor's bytes do not depend on where it lives), so checking a CUDA run allocates
nothing on the device; only :func:`device_free_bytes` asks the device. That CUDA branch is
tested with a stub of ``torch.cuda.mem_get_info`` and ``torch.cuda.is_available``
(``tests/test_sizes_cuda.py``), not on a GPU.

Shape symbols: ``B`` elements, ``n`` joints, ``S`` least-squares samples, ``m`` rules.
"""
from __future__ import annotations

import math
import os

import torch

from ..errors import ConfigError
from ..experiments import scenarios as ex
from ..experiments.config import ExperimentConfig

__all__ = ["available_bytes", "device_free_bytes", "check_fits", "run_bytes", "check_run", "check_tune", "human"]

#: Per element and control step the simulation keeps this many n-vectors of state and scratch.
STATE_VECTORS = 64
#: Records of one chunk: q, q̇, q_ref, q̇_ref, u, e, ė per row and element (n each), plus 4 diagnostics.
RECORD_FIELDS = 7
#: A least-squares sample holds its basis row (m), G_0 (n²) and its memberships and inputs; the fit
#: makes about this many copies of that.
SAMPLE_COPIES = 4


def device_free_bytes(device: torch.device) -> int:
    """Free memory of the CUDA ``device`` now (the first of ``torch.cuda.mem_get_info``'s ``(free, total)``)."""
    free, _total = torch.cuda.mem_get_info(device)
    return int(free)


def available_bytes(device: torch.device | None = None) -> int | None:
    """Memory a new allocation can get now: on a CUDA ``device`` its free memory (:func:`device_free_bytes`);
    else ``MemAvailable`` (Linux), else free physical pages, else None."""
    if device is not None and device.type == "cuda":
        return device_free_bytes(device)
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    try:
        return os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (ValueError, OSError, AttributeError):
        return None


def human(n: float) -> str:
    """``12.8 GB``-style bytes."""
    for unit in ("B", "kB", "MB", "GB", "TB", "PB"):
        if abs(n) < 1000 or unit == "PB":
            return f"{n:.3g} {unit}" if unit != "B" else f"{int(n)} B"
        n /= 1000
    return f"{n:.3g} PB"


def check_fits(need: int, what: str, device: torch.device | None = None) -> None:
    """Raise ``ConfigError`` when ``need`` bytes exceed :func:`available_bytes` (``what`` names the sizes)."""
    have = available_bytes(device)
    if have is not None and need > have:
        cuda = device is not None and device.type == "cuda"
        where, instead = (f" on {device}", " or run on the CPU (device=cpu)") if cuda else ("", "")
        raise ConfigError(f"{what} needs about {human(need)} of memory{where}, but {human(have)} is available: "
                          f"choose smaller sizes{instead}")


def _tensor_bytes(module: torch.nn.Module) -> int:
    return sum(t.numel() * t.element_size() for t in (*module.parameters(), *module.buffers()))


def _small(cfg: ExperimentConfig) -> ExperimentConfig:
    """``cfg`` with one element per variant and few least-squares samples, on the CPU (cheap to build)."""
    data = cfg.to_dict()
    data.update(device="cpu", batch=1, trajectory_samples=min(cfg.trajectory_samples, 32), region_samples=min(cfg.region_samples, 64))
    return ExperimentConfig.from_dict(data)


def run_bytes(cfg: ExperimentConfig, elements: int | None = None, rows_held: int | None = None) -> tuple[int, str]:
    """``(bytes, what)``: the estimated memory of a run of ``cfg`` with ``elements`` batch elements
    (default ``batch × variants``) holding ``rows_held`` recorded rows at once (default one
    checkpoint interval), and a text naming the sizes (for the message)."""
    small = _small(cfg)
    setup = ex.build_setup(small)
    variants = ex.paper_variants(small)
    controller = ex.build_fuzzy(setup, variants)
    per_ctrl = _tensor_bytes(controller) / len(variants)
    m = int(controller.theta.shape[-1]) if hasattr(controller, "theta") else 1
    B = cfg.batch * len(variants) if elements is None else elements
    n, size = setup.n, torch.finfo(setup.dtype).bits // 8
    steps = math.floor(cfg.periods * ex.PERIOD / cfg.control_period + 1e-9)
    if rows_held is None:
        per_ckpt = max(1, round(cfg.checkpoint_every * ex.PERIOD / cfg.control_period))
        rows_held = math.ceil(min(steps, per_ckpt) / cfg.record_every)
    per_element = per_ctrl + size * n * (STATE_VECTORS + RECORD_FIELDS * rows_held) + size * 4 * rows_held
    S = cfg.trajectory_samples + cfg.region_samples
    per_sample = SAMPLE_COPIES * size * (m + n * n + 8 * n)
    need = int(B * per_element + S * per_sample)
    elements = f"{B} element{'s' if B != 1 else ''}"
    what = (f"batch={cfg.batch} ({elements}, {human(per_element)} each) with trajectory_samples="
            f"{cfg.trajectory_samples} and region_samples={cfg.region_samples}")
    return need, what


def check_run(cfg: ExperimentConfig, chunk_steps: int | None = None) -> None:
    """Refuse a run of ``cfg`` (in chunks of ``chunk_steps`` control steps) that cannot fit in memory
    (see the module docstring)."""
    rows = None
    if chunk_steps is not None:
        steps = math.floor(cfg.periods * ex.PERIOD / cfg.control_period + 1e-9)
        per_ckpt = max(1, round(cfg.checkpoint_every * ex.PERIOD / cfg.control_period))
        rows = math.ceil(min(steps, max(per_ckpt, chunk_steps)) / cfg.record_every)
    check_fits(*run_bytes(cfg, rows_held=rows), ex.resolve_device(cfg.device))


def check_tune(batch: int, robots: int, periods: float) -> None:
    """Refuse a tuning batch (``batch`` trials × ``robots`` robots, every step of a chunk recorded) that
    cannot fit, before the training robots are drawn."""
    from ..experiments.tuning.objective import CHUNK_STEPS

    cfg = ex.scenario_config("montecarlo", dict(batch=1, periods=periods, record_every=1))
    need, _ = run_bytes(cfg, elements=batch * robots, rows_held=CHUNK_STEPS)
    check_fits(need, f"--batch {batch} × --robots {robots} ({batch * robots} elements)")
