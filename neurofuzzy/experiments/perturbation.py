"""A rounding-level perturbation of the adaptive controllers' initial parameters θ(0).

The evaluation's ``--perturb REL`` reruns every adaptive entry with θ(0) changed by ``REL``
(relative, e.g. ``1e-12``: a few units of float64 rounding) and reports how much each metric
moves (:func:`neurofuzzy.experiments.results.perturbation_row`). A metric that moves by far
more than ``REL`` is amplifying rounding: any rounding-level change of the run (another order
of operations, float32's CPU-dependent sums) can move it as much. (Float64 runs of the numba
engine give the same bits on every CPU; the perturbation says how far from a knife edge each
figure is, not how the CPU changes it.)

**The perturbation.** Every entry ``θ_k`` of an element's adapted parameters becomes
``θ_k (1 + REL σ_k)`` with signs ``σ_k = ±1`` drawn for that element from its seed
(:func:`perturbation_generator`), so each non-zero entry changes by exactly ``REL`` relative
(up to the rounding of the product) and ``|θ' − θ| / |θ| = REL``. Zero entries stay zero. The
adapted parameters are the fuzzy controller's ``θ = (θ_c, α, ω)`` and Slotine–Li's estimates
``â``; controllers without such a state (PD, PID, computed torque) are left as they are.

Shape symbols: ``B`` elements.
"""
from __future__ import annotations

import torch

from ..control.baselines import ControllerBank, SlotineLiController
from ..control.controller import AdaptiveFuzzyController
from ..errors import ConfigError

__all__ = ["PERTURB_SEED_OFFSET", "perturbation_generator", "adapted_parameters", "perturb_theta_"]

#: The perturbation of seed ``s`` draws from ``manual_seed(PERTURB_SEED_OFFSET + s)``: above every stream
#: ``4 s + kind`` of :func:`neurofuzzy.experiments.scenarios.draw_generator` for seeds below 2³⁸.
PERTURB_SEED_OFFSET = 2 ** 40


def perturbation_generator(seed: int) -> torch.Generator:
    """The generator of seed ``seed``'s perturbation signs (its own stream, module docstring)."""
    if seed < 0:
        raise ConfigError(f"seeds must be >= 0, got {seed}")
    return torch.Generator().manual_seed(PERTURB_SEED_OFFSET + int(seed))


def adapted_parameters(controller) -> list[tuple[torch.Tensor, slice]]:
    """The tensors holding the adapted parameters of ``controller``, each with the rows of the batch
    it covers (a :class:`ControllerBank` member's rows; nested banks resolved). Each tensor's first
    dimension is the element. Empty for a controller that adapts nothing."""
    if isinstance(controller, AdaptiveFuzzyController):
        B = int(controller.batch_shape[0]) if len(controller.batch_shape) else 1
        rows = slice(0, B)
        return [(controller.implication.theta_c, rows), (controller.implication.alpha, rows),
                (controller.defuzzification.omega, rows)]
    if isinstance(controller, SlotineLiController):
        B = int(controller.batch_shape[0]) if len(controller.batch_shape) else 1
        return [(controller.a_hat, slice(0, B))]
    if isinstance(controller, ControllerBank):
        out = []
        for member, s in zip(controller.members, controller.slices):
            out += [(t, slice(s.start + r.start, s.start + r.stop)) for t, r in adapted_parameters(member)]
        return out
    return []


@torch.no_grad()
def perturb_theta_(controller, seeds: list[int], rel: float) -> torch.Tensor:
    """Multiply every adapted parameter of element ``b`` by ``1 + rel σ`` (signs ``σ = ±1`` from
    ``perturbation_generator(seeds[b])``), in place; returns the mask of perturbed elements.

    The signs of element ``b`` are drawn tensor by tensor in the order of :func:`adapted_parameters`,
    so the same seed perturbs the same controller the same way in every run.

    Shape: ``seeds``: ``B`` ints → mask ``(B,)`` bool.
    """
    if not rel > 0:
        raise ConfigError(f"the perturbation must be a positive relative size, got {rel!r}")
    mask = torch.zeros(len(seeds), dtype=torch.bool)
    gens: dict[int, torch.Generator] = {}
    for tensor, rows in adapted_parameters(controller):
        batched = tensor.dim() > 0 and tensor.shape[0] == rows.stop - rows.start
        for j, b in enumerate(range(rows.start, rows.stop)):
            g = gens.setdefault(b, perturbation_generator(seeds[b]))
            view = tensor[j] if batched else tensor
            sign = torch.randint(0, 2, view.shape, generator=g, dtype=torch.int64).to(view) * 2 - 1
            view.mul_(1 + rel * sign)
            mask[b] = True
    return mask
