"""One control period of the adaptive controller per call, for a real control loop.

``simulate`` drives a simulated plant. A controller on hardware (or inside another
simulator) instead gets a measured state every control period and must answer with a
torque before the next one. :class:`ControlStep` does that: each call computes
``u`` of eq. (12) from the state and the reference and applies one step of the law
(21)–(25) (dead-zone, projection, symmetric variant, discrete projection rescale, as
the controller is configured), in one call of the native C kernel with no plant
substeps. The controller's parameters are updated in place.

Shape: ``q, qd: (B, n)``; ``q_ref, qd_ref, qdd_ref: (n,)`` (one reference for the
batch; ``B`` is usually 1) → ``u: (B, n)``.
"""
from __future__ import annotations

import math

import torch

from . import native
from ._checks import check_finite
from .controller import AdaptiveFuzzyController
from .errors import ConfigError, ShapeError
from .robots import PlanarArm, TwoLinkArm
from .simulation import Divergence
from .trajectories import SinusoidTrajectory

__all__ = ["ControlStep"]


class ControlStep:
    """``u = controller(q, q̇, reference)`` and one adaptation step, in one call.

    Args:
        controller: an ``AdaptiveFuzzyController`` of 2 to 4 joints with ``batch_shape (B,)``
            (one element per robot), within the native kernel's scope
            (:func:`neurofuzzy.native.unsupported_reason`).
        control_period: the law's time step (s).
        adapt: apply the law; ``False`` computes the torque only.

    θ is the controller's own storage (updated in place, ``state_dict`` sees it). The
    kernel reads the other constants (``P``, ``R⁻¹``, gains, bias, labels) from copies;
    when any parameter or buffer of the controller is changed from outside (a loaded
    checkpoint, say), the next call sees it through the tensors' version counters and
    reads everything again.

    Call: ``step(q, qd, q_ref, qd_ref, qdd_ref) -> u`` with ``q, qd: (B, n)`` and the
    reference ``(n,)``, all in the controller's dtype; ``u: (B, n)``, a new tensor, NaN in
    the rows whose gain ``D`` is singular (as ``on_singular="nan"``; those rows do not
    adapt). A wrong shape or dtype raises ``ShapeError`` and a NaN or infinite input
    raises ``NonFiniteError``; either way nothing was changed. ``step.diagnostics`` holds
    the last call's ``in_dead_zone``, ``projecting``, ``s_norm`` and ``theta_norm``
    (``(B,)`` each).
    """

    def __init__(self, controller: AdaptiveFuzzyController, *, control_period: float = 1e-3, adapt: bool = True):
        if type(controller) is not AdaptiveFuzzyController:
            raise ConfigError(f"ControlStep needs an AdaptiveFuzzyController, got {type(controller).__name__}")
        if not native.MIN_JOINTS <= controller.n <= native.MAX_JOINTS or len(controller.batch_shape) != 1:
            raise ConfigError(f"ControlStep needs {native.MIN_JOINTS} to {native.MAX_JOINTS} joints and batch_shape "
                              f"(B,), got n = {controller.n} and batch_shape {tuple(controller.batch_shape)}")
        if not control_period > 0:
            raise ConfigError(f"control_period must be positive, got {control_period}")
        self.controller, self.control_period, self._adapt = controller, float(control_period), bool(adapt)
        self.B, self.n = controller.batch_shape[0], controller.n
        self.dtype = controller.implication.theta_c.dtype
        f = dict(dtype=self.dtype)
        B, n = self.B, self.n
        self.q, self.qd = torch.zeros(B, n, **f), torch.zeros(B, n, **f)
        self.ref = torch.zeros(1, 3, n, **f)  # q_d, q̇_d, q̈_d
        self.frozen = torch.zeros(B, dtype=torch.bool)
        self.reason = torch.zeros(B, dtype=torch.int64)
        self.step_of = torch.full((B,), -1, dtype=torch.int64)
        self.record = native.record_buffers(B, 1, n, self.dtype)
        for x in self.record.values():
            x.zero_()
        self._state_shape, self._ref_shape = torch.Size((B, n)), torch.Size((n,))
        self._reason_np = self.reason.numpy()  # a view: checked without a tensor op
        self._ref_rows = tuple(self.ref[0, i] for i in range(3))  # views made once (indexing costs µs)
        self._u = self.record["u"][:, 0]
        self._sources = list(controller.parameters()) + list(controller.buffers())
        theta = (controller.implication.theta_c, controller.implication.alpha, controller.defuzzification.omega)
        self._theta_at = [i for i, x in enumerate(self._sources) if any(x is t for t in theta)]
        self._setup()

    def _setup(self) -> None:
        """(Re)read the controller: hoisted constants, the α decision, the kernel's arguments."""
        c, f = self.controller, dict(dtype=self.dtype)
        # The kernel needs a plant and a reference to set up; with no substeps neither is used.
        n = self.n
        placeholder = (TwoLinkArm("paper", dtype=self.dtype, disturbance=None) if n == 2 else
                       PlanarArm(n, masses=[1.0] * n, lengths=[1.0] * n, armature=[1.0] * n, dtype=self.dtype))
        reference = SinusoidTrajectory([[0.0]] * n, [[1.0]] * n, dtype=self.dtype)
        self.loop = native.NativeLoop(placeholder, c, reference, integrator="euler",
                                      dt=self.control_period, control_period=self.control_period, n_sub=1,
                                      adapt=self._adapt, q_limit=math.inf, qd_limit=math.inf, B=self.B,
                                      dtype=self.dtype, device="cpu")
        tensors, self._iv, self._dv = self.loop.kernel_arguments(
            self.q, self.qd, self.frozen, self.reason, self.step_of, self.ref, torch.zeros(1, **f), self.record,
            k0=0, nsteps=1, rec_every=1, T_rec=1, nsub=0, check_inputs=1)  # nsub = 0: no plant
        tensors["work"] = torch.empty(self.loop.work_size, **f)
        self._tensors = tensors  # keeps every buffer alive as long as the pointers
        self._ptrs = native.pointers(tensors)
        self._versions = self._signature()

    def _signature(self) -> list[int]:
        return [x._version for x in self._sources]  # noqa: SLF001 - autograd's in-place counters

    def __call__(self, q, qd, q_ref, qd_ref, qdd_ref) -> torch.Tensor:
        args = (("q", q, self._state_shape), ("qd", qd, self._state_shape), ("q_ref", q_ref, self._ref_shape),
                ("qd_ref", qd_ref, self._ref_shape), ("qdd_ref", qdd_ref, self._ref_shape))
        for name, x, shape in args:  # attribute checks only: no tensor op, no sync
            if not isinstance(x, torch.Tensor) or x.shape != shape or x.dtype != self.dtype:
                got = f"{tuple(x.shape)} {x.dtype}" if isinstance(x, torch.Tensor) else type(x).__name__
                raise ShapeError(f"{name} must be a {self.dtype} tensor of shape {tuple(shape)} "
                                 f"({'(B, n)' if shape == self._state_shape else 'one reference for the batch'}), "
                                 f"got {got}")
        if self._signature() != self._versions:  # changed from outside since the last call
            self._setup()
        self.q.copy_(q)
        self.qd.copy_(qd)
        r0, r1, r2 = self._ref_rows
        r0.copy_(q_ref)
        r1.copy_(qd_ref)
        r2.copy_(qdd_ref)
        if self.loop.lib.run(self._ptrs, self._iv, self._dv, 0, self.B):  # refused: nothing changed
            for name, x, _ in args:
                check_finite(name, x)
        u = self._u.clone()
        if self._reason_np.any():  # only NONFINITE_TORQUE can occur (no plant): a singular D
            u[self.reason == int(Divergence.NONFINITE_TORQUE)] = math.nan  # the kernel froze it with u = 0
            self.frozen.zero_()
            self.reason.zero_()
        if self._adapt:
            for x in (self.loop.theta_c, self.loop.alpha, self.loop.omega):
                torch.autograd.graph.increment_version(x)
            for i in self._theta_at:  # our own update is not a change from outside
                self._versions[i] = self._sources[i]._version  # noqa: SLF001
        return u

    @property
    def diagnostics(self) -> dict[str, torch.Tensor]:
        """The last call's ``in_dead_zone``, ``projecting``, ``s_norm``, ``theta_norm``: ``(B,)`` each
        (empty without adaptation)."""
        if not self._adapt:
            return {}
        return {k: self.record[k][:, 0].clone() for k in native.DIAGNOSTICS}
