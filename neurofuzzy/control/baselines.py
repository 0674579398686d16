"""Baseline controllers that share the simulation loop and batch with the fuzzy controller.

All follow the controller protocol of :mod:`neurofuzzy.sim.simulation`:
``forward(t, q, qd, ref) -> u`` and, for the adaptive ones, ``adapt_``; each declares what
the compiled fast path needs to run it, ``numba_spec()`` (a
:class:`~neurofuzzy.fuzzy.fast_path.FastPathSpec`; the kinds are listed in
:mod:`neurofuzzy.sim.engines.numba_engine`).

* :class:`PDController` — joint PD, no model: ``u = −K_p e − K_v ė``.
* :class:`PIDController` — joint PID, no model: ``u = −K_p e − K_v ė − K_i z``,
  ``z = ∫ e dt``.
* :class:`ComputedTorqueController` — ``u = M̂(q)(q̈_d − k_p e − k_v ė − k_i z) + ĉ + ĝ``
  with a model robot (the nominal one, or a copy of the true one; the
  disturbance ``d`` is never known to it); ``k_i = 0`` (default) is the plain one.

The integral ``z`` of the PID and computed-torque controllers is a buffer
``integral: (*batch_shape, n)`` advanced at the control rate by ``adapt_`` (the
protocol's once-per-period state update, ``z ← z + dt e``), so ``state_dict``,
checkpoints and resume see it; ``simulate(adapt=False)`` holds it.
* :class:`SlotineLiController` — the Slotine–Li adaptive controller with the
  two-link regressor ``Y a = M q̈_r + C q̇_r + g`` (both gravity presets).
* The no-learning ablation is :class:`~neurofuzzy.AdaptiveFuzzyController`
  with the least-squares ``D``, ``θ_c = 0`` and adaptation off (``adapt=False``
  in :func:`~neurofuzzy.sim.simulation.simulate`); see :mod:`neurofuzzy.experiments.scenarios`.

Shape: ``q, qd: (B, n)`` (or any leading dims the parameters broadcast with) → ``u: (B, n)``.
"""
from __future__ import annotations

from typing import Sequence

import torch
from torch import nn

from ..errors import ConfigError, ShapeError
from ..fuzzy.fast_path import FastPathSpec
from .diagnostics import LAW_DIAGNOSTICS, LAW_ROWS

__all__ = ["PDController", "PIDController", "ComputedTorqueController", "SlotineLiController", "ControllerBank",
           "BASELINES", "nominal_scaled_gamma"]


def _gain(value, shape, factory) -> torch.Tensor:
    """A gain broadcast to ``shape`` (``(n,)`` shared or ``(*batch_shape, n)`` per element)."""
    x = torch.as_tensor(value, **factory)
    try:
        return torch.broadcast_to(x, shape).clone()
    except RuntimeError:
        raise ShapeError(f"a gain must broadcast to {tuple(shape)}, got shape {tuple(x.shape)}") from None


class _IntegralAction(nn.Module):
    """The integral ``z = ∫ e dt`` of the PID-type controllers: ``integral: (*batch_shape, n)``."""

    def _setup_integral(self, n, batch_shape, ki, factory) -> None:
        self.batch_shape = torch.Size(batch_shape)
        shape = (*self.batch_shape, n)
        self.register_buffer("ki", _gain(ki, shape, factory))
        self.register_buffer("integral", torch.zeros(shape, **factory))

    @torch.no_grad()
    def adapt_(self, t, q, qd, ref, u, dt, active=None):
        """``z ← z + dt (q − q_d)`` for the ``active`` elements (all where ``active`` is None).

        An unbatched controller driving a batch has one shared ``z``: with ``k_i = 0`` (plain PD
        or computed torque) there is nothing to integrate and this does nothing; with ``k_i ≠ 0``
        it is refused (one integral per robot needs ``batch_shape (B,)``)."""
        if self.integral.dim() < q.dim():
            if bool((self.ki != 0).any()):
                raise ShapeError(f"{type(self).__name__} with k_i != 0 needs batch_shape (B,) = ({q.shape[0]},) "
                                 f"to integrate each robot's error; it has batch_shape {tuple(self.batch_shape)}")
            return None
        new = self.integral + dt * (q - ref.q)
        keep = torch.isfinite(new).all(-1)
        if active is not None:
            keep = keep & active
        self.integral.copy_(torch.where(keep[..., None], new, self.integral))
        return None


class PDController(nn.Module):
    """``u = −K_p (q − q_d) − K_v (q̇ − q̇_d)`` with per-joint torque gains (no model).

    ``kp``, ``kv`` broadcast to ``(*batch_shape, n)``: one gain per joint, or per element
    and joint (a batch of differently tuned controllers).

    Examples:
        >>> pd = neurofuzzy.PDController(2, kp=100.0, kv=20.0, dtype=torch.float64)
        >>> ref = neurofuzzy.Reference(*(torch.zeros(2, dtype=torch.float64) for _ in range(3)))
        >>> q, qd = torch.tensor([0.1, -0.2], dtype=torch.float64), torch.tensor([0.0, 1.0], dtype=torch.float64)
        >>> [round(v, 6) for v in pd(torch.tensor(0.0), q, qd, ref).tolist()]  # -100 e - 20 ė
        [-10.0, 0.0]
    """

    def __init__(self, n: int, kp=2000.0, kv=500.0, *, batch_shape: Sequence[int] = (), device=None, dtype=None):
        super().__init__()
        factory = {"device": device, "dtype": dtype}
        self.batch_shape = torch.Size(batch_shape)
        shape = (*batch_shape, n)
        self.register_buffer("kp", _gain(kp, shape, factory))
        self.register_buffer("kv", _gain(kv, shape, factory))

    def forward(self, t, q, qd, ref):
        return -self.kp * (q - ref.q) - self.kv * (qd - ref.qd)

    def numba_spec(self) -> FastPathSpec:
        """Kind ``"pid"`` with ``kp``, ``kv`` (no integral: ``k_i = 0``)."""
        return FastPathSpec("pid", arrays={"kp": self.kp, "kv": self.kv})


class PIDController(_IntegralAction):
    """``u = −K_p e − K_v ė − K_i z``, ``z = ∫ e dt`` (no model); gains as :class:`PDController`.

    Examples:
        The integral ``z`` starts at 0 and grows by ``e dt`` at every adaptation step:

        >>> pid = neurofuzzy.PIDController(1, kp=100.0, kv=20.0, ki=50.0, dtype=torch.float64)
        >>> ref = neurofuzzy.Reference(*(torch.zeros(1, dtype=torch.float64) for _ in range(3)))
        >>> q, qd, t = torch.tensor([0.1], dtype=torch.float64), torch.zeros(1, dtype=torch.float64), torch.tensor(0.0)
        >>> u = pid(t, q, qd, ref)
        >>> _ = pid.adapt_(t, q, qd, ref, u, 0.01)
        >>> round(u.item(), 6), round(pid.integral.item(), 6), round(pid(t, q, qd, ref).item(), 6)
        (-10.0, 0.001, -10.05)
    """

    def __init__(self, n: int, kp=2000.0, kv=500.0, ki=0.0, *, batch_shape: Sequence[int] = (), device=None,
                 dtype=None):
        super().__init__()
        factory = {"device": device, "dtype": dtype}
        shape = (*batch_shape, n)
        self.register_buffer("kp", _gain(kp, shape, factory))
        self.register_buffer("kv", _gain(kv, shape, factory))
        self._setup_integral(n, batch_shape, ki, factory)

    def forward(self, t, q, qd, ref):
        return -self.kp * (q - ref.q) - self.kv * (qd - ref.qd) - self.ki * self.integral

    def numba_spec(self) -> FastPathSpec:
        """Kind ``"pid"`` with ``kp``, ``kv``, ``ki`` and the ``integral`` it advances."""
        return FastPathSpec("pid", arrays={"kp": self.kp, "kv": self.kv, "ki": self.ki, "integral": self.integral},
                            state=("integral",))


class ComputedTorqueController(_IntegralAction):
    """``u = M̂(q)(q̈_d − k_p e − k_v ė − k_i z) + ĉ(q, q̇) + ĝ(q)`` with the ``model`` robot's
    ``M̂, ĉ, ĝ``; ``k_i = 0`` (default) is plain computed torque. The gains broadcast to
    ``(*batch_shape, n)``.

    Examples:
        With the true model (and no disturbance) the closed loop is ``ë = −k_p e − k_v ė``:

        >>> robot = neurofuzzy.TwoLinkArm("paper", disturbance=None, dtype=torch.float64)
        >>> ct = neurofuzzy.ComputedTorqueController(robot, kp=100.0, kv=65.0)
        >>> ref = neurofuzzy.Reference(*(torch.zeros(2, dtype=torch.float64) for _ in range(3)))
        >>> q, qd, t = torch.tensor([0.1, -0.2], dtype=torch.float64), torch.zeros(2, dtype=torch.float64), torch.tensor(0.0)
        >>> qdd = robot.forward_dynamics(q, qd, ct(t, q, qd, ref), t)
        >>> torch.allclose(qdd, -100 * q)
        True
    """

    def __init__(self, model: nn.Module, kp=100.0, kv=65.0, ki=0.0, *, batch_shape: Sequence[int] = ()):
        super().__init__()
        self.model = model
        buf = next(iter(model.buffers()), None)
        factory = {"device": buf.device, "dtype": buf.dtype} if buf is not None else {}
        shape = (*batch_shape, model.n)
        self.register_buffer("kp", _gain(kp, shape, factory))
        self.register_buffer("kv", _gain(kv, shape, factory))
        self._setup_integral(model.n, batch_shape, ki, factory)

    def forward(self, t, q, qd, ref):
        v = ref.qdd - self.kp * (q - ref.q) - self.kv * (qd - ref.qd) - self.ki * self.integral
        M = self.model.inertia(q)
        return (M @ v[..., None])[..., 0] + self.model.coriolis(q, qd) + self.model.gravity(q)

    def numba_spec(self) -> FastPathSpec:
        """Kind ``"computed_torque"``: as ``"pid"``, with option ``model`` (the model robot)."""
        return FastPathSpec("computed_torque",
                            arrays={"kp": self.kp, "kv": self.kv, "ki": self.ki, "integral": self.integral},
                            options={"model": self.model}, state=("integral",))


def two_link_parameters(robot) -> torch.Tensor:
    """Base parameters ``a = (a1..a6)`` of the two-link r-form (for :class:`SlotineLiController`).

    ``M11 = a1 + 2 a2 cos q2``, ``M12 = a3 + a2 cos q2``, ``M22 = a4``,
    ``C = a2 sin q2 [[−q̇2, −(q̇1+q̇2)], [q̇1, 0]]``, ``g1 = a5 γ(q) + a6 cos(q1+q2)``,
    ``g2 = a6 cos(q1+q2)`` with ``γ = cos q1`` (physical) or ``cos q2`` (paper).

    Shape: → ``(*robot.batch_shape, 6)``.
    """
    m1, m2 = robot.masses[..., 0], robot.masses[..., 1]
    r1, r2 = robot.lengths[..., 0], robot.lengths[..., 1]
    J1, J2 = robot.armature[..., 0], robot.armature[..., 1]
    if robot.preset == "paper":
        l1, l2 = robot.link_lengths[..., 0], robot.link_lengths[..., 1]
        a5, a6 = (m1 + m2) * l1, m2 * l2
    else:
        a5, a6 = robot.g0 * (m1 + m2) * r1, robot.g0 * m2 * r2
    a = [(m1 + m2) * r1 * r1 + m2 * r2 * r2 + J1, m2 * r1 * r2, m2 * r2 * r2, m2 * r2 * r2 + J2, a5, a6]
    return torch.stack(torch.broadcast_tensors(*a), -1)


#: Floor of :func:`nominal_scaled_gamma`'s magnitudes, as a fraction of the largest ``|a_nom,j|``.
GAMMA_FLOOR = 1e-2


def nominal_scaled_gamma(nominal, gamma=1.0, *, floor: float = GAMMA_FLOOR) -> torch.Tensor:
    """The diagonal Slotine–Li gain ``Γ_j = γ · max(|a_nom,j|, floor · max_k |a_nom,k|)²`` from the
    nominal model's parameters ``a_nom`` (:func:`two_link_parameters`).

    Why the square: in the normalised parameters ``z_j = a_j / |a_nom,j|`` the regressor is
    ``Y_j |a_nom,j|``, and the gradient law ``ż = −γ (Y diag|a_nom|)ᵀ s`` is ``â̇ = −Γ Yᵀ s``
    with this ``Γ``. So every parameter adapts at the same rate relative to its own size, and
    the law does not change when a parameter is written in other units (one tuned ``γ``
    serves parameters from about 4 to 67). The floor keeps a parameter whose nominal value
    is 0 adapting.

    Shape: ``gamma`` a number or ``(*batch,)`` → ``(*batch, 6)`` (``nominal`` unbatched).

    Examples:
        Every entry is γ times its nominal parameter squared, so Γ_j / a_nom,j² is the same for all:

        >>> from neurofuzzy.control.baselines import two_link_parameters
        >>> arm = neurofuzzy.TwoLinkArm(dtype=torch.float64)
        >>> G = neurofuzzy.nominal_scaled_gamma(arm, 0.01)
        >>> G.shape, torch.allclose(G / two_link_parameters(arm) ** 2, torch.full((6,), 0.01, dtype=torch.float64))
        (torch.Size([6]), True)
        >>> neurofuzzy.nominal_scaled_gamma(arm, torch.tensor([0.01, 0.1], dtype=torch.float64)).shape  # one γ per element
        torch.Size([2, 6])
    """
    a = two_link_parameters(nominal).detach().abs()
    scale = torch.clamp(a, min=floor * float(a.max())).square()
    g = torch.as_tensor(gamma, dtype=a.dtype, device=a.device)
    return g[..., None] * scale


def two_link_regressor(q, qd, qr_dot, qr_ddot, preset: str) -> torch.Tensor:
    """``Y(q, q̇, q̇_r, q̈_r)`` with ``Y a = M q̈_r + C q̇_r + g``. Shape: ``(*, 2) → (*, 2, 6)``."""
    c2, s2 = torch.cos(q[..., 1]), torch.sin(q[..., 1])
    c12 = torch.cos(q[..., 0] + q[..., 1])
    gam = torch.cos(q[..., 1]) if preset == "paper" else torch.cos(q[..., 0])
    v1, v2 = qr_ddot[..., 0], qr_ddot[..., 1]
    r1, r2 = qr_dot[..., 0], qr_dot[..., 1]
    qd1, qd2 = qd[..., 0], qd[..., 1]
    z = torch.zeros_like(v1)
    row1 = [v1, c2 * (2 * v1 + v2) - s2 * (qd2 * r1 + (qd1 + qd2) * r2), v2, z, gam, c12]
    row2 = [z, c2 * v1 + s2 * qd1 * r1, v1, v2, z, c12]
    return torch.stack([torch.stack(row1, -1), torch.stack(row2, -1)], -2)


class SlotineLiController(nn.Module):
    """Slotine–Li adaptive controller for the two-link arm.

    ``q̇_r = q̇_d − Λ e``, ``s = ė + Λ e``, ``u = Y(q, q̇, q̇_r, q̈_r) â − K_D s``,
    ``â̇ = −Γ Yᵀ s`` (Euler at the control rate in :meth:`adapt_`).
    ``â(0)`` comes from the ``nominal`` robot. Parameter estimates are a
    buffer ``a_hat: (*batch_shape, 6)``: element b is controller b.

    ``lam`` (Λ) and ``kd`` (K_D) are scalars times the identity, one number or one per element
    (shape ``batch_shape``: a batch of differently tuned controllers), buffers of shape
    ``(*batch_shape, 1)``. ``gamma`` (Γ) is diagonal, ``Γ = diag(Γ_1..Γ_6)``: one number (the
    scalar form ``Γ = γ I`` of the literal reading), one per element (shape ``batch_shape``),
    or one entry per regressor parameter (shape ``(*batch_shape, 6)``); it is the buffer
    ``gamma: (*batch_shape, 6)``. :func:`nominal_scaled_gamma` gives the diagonal the tuner
    uses, ``Γ = γ diag(max(|a_nom|, floor))²``. Every buffer is per element, so the
    controller (alone or in a :class:`ControllerBank`) can be cut at any element
    (:mod:`neurofuzzy.sim.sweep` splits it along ``batch_shape``).

    Examples:
        The estimates ``â`` start from the nominal model, one row per element:

        >>> nominal = neurofuzzy.TwoLinkArm.paper_nominal("paper", dtype=torch.float64)
        >>> ctrl = neurofuzzy.SlotineLiController(nominal, batch_shape=(4,))
        >>> ref = neurofuzzy.PaperTrajectory(dtype=torch.float64)(torch.tensor(0.0, dtype=torch.float64))
        >>> q, qd = torch.zeros(4, 2, dtype=torch.float64), torch.zeros(4, 2, dtype=torch.float64)
        >>> ctrl.a_hat.shape, ctrl(torch.tensor(0.0), q, qd, ref).shape
        (torch.Size([4, 6]), torch.Size([4, 2]))
    """

    def __init__(self, nominal, *, batch_shape: Sequence[int] = (), lam=10.0, kd=200.0, gamma=5.0):
        super().__init__()
        if getattr(nominal, "n", None) != 2 or not hasattr(nominal, "preset"):
            raise ConfigError("SlotineLiController needs a TwoLinkArm model (its regressor is two-link only)")
        self.preset = nominal.preset
        self.batch_shape = torch.Size(batch_shape)
        a0 = two_link_parameters(nominal).detach()
        self.register_buffer("a_hat", a0.expand(*batch_shape, 6).clone())
        factory = {"device": a0.device, "dtype": a0.dtype}
        for name, value in (("lam", lam), ("kd", kd)):
            x = torch.as_tensor(value, **factory)
            if x.dim() and tuple(x.shape) != tuple(batch_shape):
                raise ShapeError(f"{name} must be a number or have shape batch_shape = {tuple(batch_shape)}, "
                                 f"got shape {tuple(x.shape)}")
            self.register_buffer(name, _gain(x[..., None], (*batch_shape, 1), factory))
        g = torch.as_tensor(gamma, **factory)
        if g.dim() and tuple(g.shape) == tuple(batch_shape):
            g = g[..., None]  # one Γ per element: γ I
        elif g.dim() and tuple(g.shape) != (*batch_shape, 6):
            raise ShapeError(f"gamma must be a number or have shape batch_shape = {tuple(batch_shape)} or "
                             f"(*batch_shape, 6) = {(*batch_shape, 6)}, got shape {tuple(g.shape)}")
        self.register_buffer("gamma", _gain(g, (*batch_shape, 6), factory))

    def _terms(self, q, qd, ref):
        e, ed = q - ref.q, qd - ref.qd
        qr_dot = ref.qd - self.lam * e
        qr_ddot = ref.qdd - self.lam * ed
        s = ed + self.lam * e
        return two_link_regressor(q, qd, qr_dot, qr_ddot, self.preset), s

    def forward(self, t, q, qd, ref):
        Y, s = self._terms(q, qd, ref)
        return (Y @ self.a_hat[..., None])[..., 0] - self.kd * s

    @torch.no_grad()
    def adapt_(self, t, q, qd, ref, u, dt, active=None):
        Y, s = self._terms(q, qd, ref)
        new = self.a_hat - dt * self.gamma * (Y.transpose(-1, -2) @ s[..., None])[..., 0]
        keep = torch.isfinite(new).all(-1)
        if active is not None:
            keep = keep & active
        self.a_hat.copy_(torch.where(keep[..., None], new, self.a_hat))
        return None

    def extra_repr(self) -> str:
        def show(x):
            return f"{float(x.flatten()[0]):g}" if bool((x == x.flatten()[0]).all()) else "per element"
        gam = show(self.gamma) if bool((self.gamma == self.gamma[..., :1]).all()) else "diagonal"
        return f"lam={show(self.lam)}, kd={show(self.kd)}, gamma={gam}"

    def numba_spec(self) -> FastPathSpec:
        """Kind ``"slotine_li"``: the estimates ``a_hat`` it advances, ``lam``, ``kd`` ``(*, 1)``,
        the diagonal ``gamma`` ``(*, 6)`` and option ``preset`` (the regressor's gravity)."""
        return FastPathSpec("slotine_li", arrays={"a_hat": self.a_hat, "lam": self.lam, "kd": self.kd,
                                                  "gamma": self.gamma},
                            options={"preset": self.preset}, state=("a_hat",))


BASELINES = {"pd": PDController, "pid": PIDController, "computed_torque": ComputedTorqueController, "slotine_li": SlotineLiController}


class ControllerBank(nn.Module):
    """Different controllers side by side in one batch: rows ``[o_k, o_k + sizes[k])`` belong to controller k.

    Lets baselines share one simulation loop (and one plant integration) with each
    other. Each controller sees only its rows; ``adapt_`` is forwarded to those that have it.

    Shape: ``q, qd: (Σ sizes, n)`` → ``u: (Σ sizes, n)``.

    Examples:
        A PD controller on row 0 and two computed-torque controllers on rows 1 and 2, in one batch:

        >>> robot = neurofuzzy.TwoLinkArm("paper", dtype=torch.float64)
        >>> bank = neurofuzzy.ControllerBank(
        ...     {"pd": neurofuzzy.PDController(2, dtype=torch.float64),
        ...      "ct": neurofuzzy.ComputedTorqueController(robot, batch_shape=(2,))}, sizes=[1, 2])
        >>> ref = neurofuzzy.Reference(*(torch.zeros(2, dtype=torch.float64) for _ in range(3)))
        >>> q, qd = torch.full((3, 2), 0.1, dtype=torch.float64), torch.zeros(3, 2, dtype=torch.float64)
        >>> u = bank(torch.tensor(0.0), q, qd, ref)
        >>> u.shape, [round(v, 6) for v in u[0].tolist()]  # row 0: -2000 e of the PD defaults
        (torch.Size([3, 2]), [-200.0, -200.0])
    """

    def __init__(self, controllers: dict[str, nn.Module], sizes: Sequence[int]):
        super().__init__()
        if len(controllers) != len(sizes) or any(s < 1 for s in sizes):
            raise ConfigError(f"need one positive size per controller, got {len(controllers)} controllers, sizes {list(sizes)}")
        self.labels = list(controllers)
        self.members = nn.ModuleList(controllers.values())
        offsets = [0]
        for s in sizes:
            offsets.append(offsets[-1] + int(s))
        self.slices = [slice(a, b) for a, b in zip(offsets[:-1], offsets[1:])]

    def _ref(self, ref, s):
        return type(ref)(*(x[s] for x in ref))

    def forward(self, t, q, qd, ref):
        return torch.cat([c(t, q[s], qd[s], self._ref(ref, s)) for c, s in zip(self.members, self.slices)])

    @torch.no_grad()
    def adapt_(self, t, q, qd, ref, u, dt, active=None):
        """Each member's ``adapt_`` on its rows. The diagnostics members return come back as one
        dict over all rows, zeros (``False``) on the rows of members that return none, with
        ``law_rows (Σ sizes,)`` (``diagnostics.LAW_ROWS``): the rows whose member returned the
        law's diagnostics (``LAW_DIAGNOSTICS``; a nested bank's own ``law_rows``), the only rows
        the law's statistics count. ``None`` when no member returns any. A key must have the
        same dtype and per-row shape in every member that returns it."""
        B = q.shape[0]
        out: dict[str, torch.Tensor] = {}
        rows = torch.zeros(B, dtype=torch.bool, device=q.device)
        for label, c, s in zip(self.labels, self.members, self.slices):
            if not hasattr(c, "adapt_"):
                continue
            d = c.adapt_(t, q[s], qd[s], self._ref(ref, s), u[s], dt, None if active is None else active[s])
            if not d:
                continue
            for key, v in d.items():
                if key == LAW_ROWS:
                    continue
                v = torch.as_tensor(v, device=q.device)
                if key not in out:
                    out[key] = torch.zeros((B, *v.shape[1:]), dtype=v.dtype, device=q.device)
                elif v.dtype != out[key].dtype or v.shape[1:] != out[key].shape[1:]:
                    raise ShapeError(f"member {label!r} returns diagnostic {key!r} as {v.dtype} of per-row shape "
                                     f"{tuple(v.shape[1:])}; an earlier member returned {out[key].dtype} of "
                                     f"{tuple(out[key].shape[1:])}: a key must have one dtype and shape")
                out[key][s] = v
            if LAW_ROWS in d:
                rows[s] = torch.as_tensor(d[LAW_ROWS], dtype=torch.bool, device=q.device)
            elif all(k in d for k in LAW_DIAGNOSTICS):
                rows[s] = True
        if not out:
            return None
        out[LAW_ROWS] = rows
        return out

    def numba_spec(self) -> FastPathSpec:
        """Kind ``"bank"``: option ``members``, ``(rows, controller)`` pairs (each member
        declares its own)."""
        return FastPathSpec("bank", options={"members": tuple(zip(self.slices, self.members))})
