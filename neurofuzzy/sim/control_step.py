"""One control period per call, for a real control loop.

``simulate`` drives a simulated plant. A controller on hardware (or inside another
simulator) instead gets a measured state every control period and must answer with a
torque before the next one. :class:`ControlStep` does that: each call computes the
controller's torque from the state and the reference and advances the controller's own
state over one period (for the adaptive controller one step of the law (21)–(25) with the
dead-zone, projection, symmetric variant and discrete projection rescale, as configured;
the integral of the PID-type baselines; the Slotine–Li estimates), in one call of the
engine's numba kernel (:mod:`neurofuzzy.sim.engines.kernels`) with no plant. The controller's
parameters and buffers are updated in place.

Shape: ``q, qd: (B, n)``; ``q_ref, qd_ref, qdd_ref: (n,)`` (one reference for the
batch; ``B`` is usually 1) → ``u: (B, n)``.
"""
from __future__ import annotations

import math

import torch

from .._checks import check_finite
from ..errors import ConfigError, ShapeError
from .engines.base import RECORD
from .engines.numba_engine import DIAGNOSTICS, KernelCall, controller_unsupported_reason

__all__ = ["ControlStep"]

_NAMES = ("q", "qd", "q_ref", "qd_ref", "qdd_ref")


def _ready(x, shape: torch.Size, dtype: torch.dtype) -> bool:
    """Whether ``x`` goes to the kernel as it is: a plain CPU tensor of ``shape`` and ``dtype``,
    C-contiguous (torch's dtypes are singletons: ``is`` compares them)."""
    return type(x) is torch.Tensor and x.dtype is dtype and x.shape == shape and x.is_cpu and x.is_contiguous()


class ControlStep:
    """``u = controller(q, q̇, reference)`` and one step of the controller's state, in one call.

    Args:
        controller: an ``AdaptiveFuzzyController`` (one error rule per joint, the paper's
            kind of labels, ``on_singular="nan"``), a PD/PID, computed-torque or Slotine–Li
            controller, with ``batch_shape (B,)`` (one element per robot; a PD controller
            may be unbatched); any number of joints.
        control_period: the law's time step (s).
        adapt: advance the controller's state; ``False`` computes the torque only.

    θ (and the baselines' integral and estimates) is the controller's own storage, updated in
    place (``state_dict`` sees it). The kernel reads the other constants (``P``, ``R⁻¹``,
    gains, bias, labels) from copies; when any parameter or buffer of the controller is
    changed from outside (a loaded checkpoint, say), the next call sees it through the
    tensors' version counters and reads everything again.

    Call: ``step(q, qd, q_ref, qd_ref, qdd_ref, active=None) -> u`` with ``q, qd: (B, n)`` and
    the reference ``(n,)``, all in the controller's dtype on the CPU; ``u: (B, n)``, a new
    tensor, NaN in the rows whose gain ``D`` is singular (as ``on_singular="nan"``; those rows
    do not adapt). ``active: (B,)`` bool, optional: the rows that are ``False`` get ``u = 0``
    and their state is left alone (a simulation's frozen, diverged robots). A wrong shape or
    dtype raises ``ShapeError`` and a NaN or infinite input raises ``NonFiniteError``; either
    way nothing was changed. ``step.diagnostics`` holds
    the adaptive controller's last ``in_dead_zone``, ``projecting``, ``s_norm`` and
    ``theta_norm`` (``(B,)`` each).

    Examples:
        One PD step on the numba kernel (compiled on first use): ``u = −K_p e − K_v ė`` with the defaults 2000, 500:

        >>> pd = neurofuzzy.PDController(2, dtype=torch.float64)
        >>> step = neurofuzzy.ControlStep(pd, control_period=1e-3)
        >>> q, qd = torch.tensor([[0.1, -0.2]], dtype=torch.float64), torch.zeros(1, 2, dtype=torch.float64)
        >>> zero = torch.zeros(2, dtype=torch.float64)
        >>> u = step(q, qd, zero, zero, zero)
        >>> u.shape, [round(v, 6) for v in u[0].tolist()]
        (torch.Size([1, 2]), [-200.0, 400.0])
    """

    def __init__(self, controller, *, control_period: float = 1e-3, adapt: bool = True):
        buf = next(iter(controller.buffers()), None)
        if buf is None:
            raise ConfigError(f"ControlStep needs a controller of this package, got {type(controller).__name__}")
        n = getattr(controller, "n", None) or getattr(getattr(controller, "model", None), "n", None)
        bs = tuple(getattr(controller, "batch_shape", ()))
        B = bs[0] if len(bs) == 1 else 1
        if n is None and hasattr(controller, "kp"):
            n = controller.kp.shape[-1]
        if hasattr(controller, "a_hat"):
            n, B = 2, (controller.a_hat.shape[0] if controller.a_hat.dim() == 2 else 1)
        why = controller_unsupported_reason(controller, B, adapt, n, buf.dtype) if n else "unknown joint count"
        if why is None and len(bs) > 1:
            why = f"batch_shape must be (B,), got {bs}"
        if why is not None:
            raise ConfigError(f"ControlStep does not support this controller: {why}")
        if not control_period > 0 or not math.isfinite(control_period):
            raise ConfigError(f"control_period must be positive and finite, got {control_period}")
        self.controller, self.control_period, self._adapt = controller, float(control_period), bool(adapt)
        self.B, self.n, self.dtype = B, n, buf.dtype
        self._state_shape, self._ref_shape = torch.Size((B, n)), torch.Size((n,))
        self._shapes = (self._state_shape,) * 2 + (self._ref_shape,) * 3  # of q, qd, q_ref, qd_ref, qdd_ref
        self._sources = list(controller.parameters()) + list(controller.buffers())
        self._setup()

    def _setup(self) -> None:
        """(Re)read the controller: copies of its constants and the kernel's address table, once
        (a call from Python pays about 0.1 µs per array argument; this one passes two)."""
        self.call = KernelCall(self.controller, None, n=self.n, dtype=self.dtype, integrator="euler",
                               dt=self.control_period, control_period=self.control_period, n_sub=0,
                               adapt=self._adapt, q_limit=math.inf, qd_limit=math.inf)
        self._args, self._views = self.call.packed(self.B)
        self._kernel = self.call.kernels[2]  # kernels.run_packed
        self._u = self._views["rec"][:, RECORD.index("u"), 0]  # (B, n) view of the record
        self._diag = self._views["diag"][:, :, 0]  # (B, 4)
        self._frozen = self._views["frozen"]  # (B,) uint8: a frozen row gets u = 0 and keeps its state
        self._written = self.call.written() if self._adapt else []
        # the kernel reads copies of everything but the tensors it updates in place: a change of
        # those copies' sources from outside is what makes the next call read them again
        self._watched = [x for x in self._sources if not any(x is w for w in self._written)]
        self._versions = self._signature()

    def _signature(self) -> list[int]:
        return [x._version for x in self._watched]  # noqa: SLF001 - autograd's in-place counters

    def __call__(self, q, qd, q_ref, qd_ref, qdd_ref, active: torch.Tensor | None = None) -> torch.Tensor:
        dtype, S, R = self.dtype, self._state_shape, self._ref_shape
        if not (_ready(q, S, dtype) and _ready(qd, S, dtype) and _ready(q_ref, R, dtype) and _ready(qd_ref, R, dtype)
                and _ready(qdd_ref, R, dtype)):  # attribute checks only: the common case passes them
            q, qd, q_ref, qd_ref, qdd_ref = self._prepared(q, qd, q_ref, qd_ref, qdd_ref)
        if active is not None and (not isinstance(active, torch.Tensor) or active.shape != (self.B,)
                                   or active.dtype != torch.bool):
            got = f"{tuple(active.shape)} {active.dtype}" if isinstance(active, torch.Tensor) else type(active).__name__
            raise ShapeError(f"active must be a bool tensor of shape ({self.B},), got {got}")
        if self._signature() != self._versions:  # changed from outside since the last call
            self._setup()
        if active is not None:
            self._frozen[:] = ~active.cpu().numpy()
        refused = self._kernel(*self._args, q.data_ptr(), qd.data_ptr(), q_ref.data_ptr(), qd_ref.data_ptr(),
                               qdd_ref.data_ptr())
        if active is not None:
            self._frozen[:] = 0
        if refused:
            for name, x in zip(_NAMES, (q, qd, q_ref, qd_ref, qdd_ref)):  # refused: nothing changed
                check_finite(name, x)
        u = torch.from_numpy(self._u.copy())  # NaN in the rows whose gain D was singular (the kernel's record)
        if self._written:
            torch.autograd.graph.increment_version(self._written)  # one bump each
        return u

    def _prepared(self, *args) -> tuple:
        """The inputs as the kernel reads them (C-contiguous copies of strided ones, a subclass
        such as a ``Parameter`` as it is), or ``ShapeError`` naming the one that is wrong."""
        self._refuse_wrong(args)
        return tuple(x.contiguous() for x in args)

    def _refuse_wrong(self, args) -> None:
        """``ShapeError`` naming the first input that is not a CPU tensor of its shape and dtype."""
        for name, x, shape in zip(_NAMES, args, self._shapes):
            if isinstance(x, torch.Tensor) and not x.is_cpu:
                raise ShapeError(f"{name} must be on the CPU, got a tensor on {x.device}")
            if not isinstance(x, torch.Tensor) or x.shape != shape or x.dtype != self.dtype:
                got = f"{tuple(x.shape)} {x.dtype}" if isinstance(x, torch.Tensor) else type(x).__name__
                raise ShapeError(f"{name} must be a {self.dtype} tensor of shape {tuple(shape)} "
                                 f"({'(B, n)' if shape == self._state_shape else 'one reference for the batch'}), "
                                 f"got {got}")

    @property
    def diagnostics(self) -> dict[str, torch.Tensor]:
        """The adaptive controller's last ``in_dead_zone``, ``projecting``, ``s_norm``,
        ``theta_norm``: ``(B,)`` each (empty without adaptation or for a baseline)."""
        if not self._adapt or self.call.ints["kind"] != 0:
            return {}
        d = self._diag  # (B, 4) NumPy view of the record: NumPy copies cost a third of torch ops here
        return {k: torch.from_numpy(d[:, j] != 0 if j < 2 else d[:, j].copy()) for j, k in enumerate(DIAGNOSTICS)}
