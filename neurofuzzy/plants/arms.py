"""Robot plants of eq. (1)–(2): ``M(q) q̈ + c(q, q̇) + g(q) = u + d(q, q̇, t)``.

``PlanarArm`` is a planar n-link chain of point masses with rotor inertias on the
diagonal of ``M`` (paper notes §1, "r-form"); ``TwoLinkArm`` is the two-link arm of Sec. 6
in closed form, with the printed (``"paper"``) or the physically consistent
(``"physical"``) gravity.

Every robot is an ``nn.Module`` whose inertial parameters are buffers with leading
``batch_shape`` dims, so ``B`` robots in one module each have their own masses and
inertias, ``state_dict``/``.to()`` see them, and ``set_parameters`` changes them mid
run (e.g. a payload).

Shape symbols: ``B`` batch of independent robots, ``n`` joints. State tensors
``q, qd: (*, n)`` must broadcast against ``batch_shape``.
"""
from __future__ import annotations

import copy

import torch
from torch import nn

from ..errors import ConfigError, ShapeError
from .disturbances import make_disturbance

# --------------------------------------------------------------------------- pure math


def _tail_sum(m: torch.Tensor) -> torch.Tensor:
    """``μ_a = Σ_{k ≥ a} m_k`` (mass carried past joint a).  Shape: ``(*, n) -> (*, n)``."""
    return m.flip(-1).cumsum(-1).flip(-1)


def _pair_tail_mass(m: torch.Tensor) -> torch.Tensor:
    """``μ_{max(a, b)}``.  Shape: ``(*, n) -> (*, n, n)``."""
    n = m.shape[-1]
    idx = torch.arange(n, device=m.device)
    idx = torch.maximum(idx[:, None], idx[None, :])  # (n, n)
    return _tail_sum(m)[..., idx]  # (*, n, n)


def _upper_ones(n: int, like: torch.Tensor) -> torch.Tensor:
    """``U_ia = 1 if a ≥ i``: maps segment quantities to joints.  Shape: ``(n, n)``."""
    idx = torch.arange(n, device=like.device)
    return (idx[None, :] >= idx[:, None]).to(like.dtype)  # (n, n); faster than ones().triu() on CPU


def planar_inertia(q: torch.Tensor, masses: torch.Tensor, lengths: torch.Tensor,
                   armature: torch.Tensor) -> torch.Tensor:
    """Inertia matrix ``M(q)`` of eq. (1) for the planar point-mass chain.

    With absolute angles ``φ_a = q_1 + … + q_a``,
    ``M = U W Uᵀ + diag(J)``, ``W_ab = r_a r_b μ_max(a,b) cos(φ_a − φ_b)``,
    ``U_ia = [a ≥ i]``, ``μ_a = Σ_{k≥a} m_k``.

    Shape: ``q: (*, n)``, parameters ``(*, n)`` (broadcast) -> ``(*, n, n)``.
    """
    phi = q.cumsum(-1)  # (*, n)
    rr = lengths[..., :, None] * lengths[..., None, :]  # (*, n, n)
    w = rr * _pair_tail_mass(masses) * torch.cos(phi[..., :, None] - phi[..., None, :])  # (*, n, n)
    u = _upper_ones(q.shape[-1], w)
    return u @ w @ u.transpose(-1, -2) + torch.diag_embed(armature)


def _sine_weights(q, masses, lengths):
    """``Z_ab = r_a r_b μ_max(a,b) sin(φ_a − φ_b)`` (antisymmetric).  Shape: ``(*, n, n)``."""
    phi = q.cumsum(-1)  # (*, n)
    rr = lengths[..., :, None] * lengths[..., None, :]
    return rr * _pair_tail_mass(masses) * torch.sin(phi[..., :, None] - phi[..., None, :])


def planar_coriolis(q, qd, masses, lengths) -> torch.Tensor:
    """Coriolis and centrifugal torque ``c(q, q̇) = C(q, q̇) q̇`` of eq. (1).

    ``c = U Z (φ̇ ∘ φ̇)`` with ``φ̇ = cumsum(q̇)`` and ``Z`` as in ``_sine_weights``
    (from ``c = Ṁq̇ − ½ ∂(q̇ᵀMq̇)/∂q``).

    Shape: ``q, qd: (*, n)`` -> ``(*, n)``.
    """
    z = _sine_weights(q, masses, lengths)  # (*, n, n)
    phid = qd.cumsum(-1)
    zc = (z @ (phid * phid)[..., None])[..., 0]  # (*, n)
    return zc.flip(-1).cumsum(-1).flip(-1)  # U @ zc


def planar_coriolis_matrix(q, qd, masses, lengths) -> torch.Tensor:
    """Christoffel-form ``C(q, q̇)``: ``C_ij = ½ Σ_k (∂_k M_ij + ∂_j M_ik − ∂_i M_jk) q̇_k``,
    so that ``Ṁ − 2C`` is skew-symmetric (the property used by the proof of Sec. 5.3).

    ``∂M/∂q_k = −U Y_k Uᵀ`` with ``(Y_k)_ab = Z_ab (U_ka − U_kb)``.

    Shape: ``q, qd: (*, n)`` -> ``(*, n, n)``.
    """
    n = q.shape[-1]
    z = _sine_weights(q, masses, lengths)  # (*, n, n)
    u = _upper_ones(n, z)
    y = z[..., None, :, :] * (u[:, :, None] - u[:, None, :])  # (*, k, n, n)
    dm = -(u @ y @ u.transpose(-1, -2))  # (*, k, i, j) = ∂M_ij/∂q_k
    t1 = torch.einsum("...kij,...k->...ij", dm, qd)
    t2 = torch.einsum("...jik,...k->...ij", dm, qd)
    t3 = torch.einsum("...ijk,...k->...ij", dm, qd)
    return 0.5 * (t1 + t2 - t3)


def planar_gravity(q, masses, lengths, g0) -> torch.Tensor:
    """Gravity torque ``g(q) = ∂V/∂q``, ``V = g0 Σ_a μ_a r_a sin φ_a`` (gravity −g0 along y).

    Shape: ``q: (*, n)``, ``g0: (*)`` -> ``(*, n)``.
    """
    seg = g0[..., None] * _tail_sum(masses) * lengths * torch.cos(q.cumsum(-1))  # (*, n)
    return seg.flip(-1).cumsum(-1).flip(-1)


def planar_potential(q, masses, lengths, g0) -> torch.Tensor:
    """Potential energy ``V = g0 Σ_a μ_a r_a sin φ_a``.  Shape: ``(*, n) -> (*)``."""
    return g0 * (_tail_sum(masses) * lengths * torch.sin(q.cumsum(-1))).sum(-1)


def solve_inertia(m: torch.Tensor, rhs: torch.Tensor) -> torch.Tensor:
    """``M⁻¹ rhs`` without host syncs: closed-form inverse for ``n = 2``, a batched
    ``solve_ex`` (no error check, so a bad element cannot raise for the others) otherwise.

    Shape: ``m: (*, n, n)``, ``rhs: (*, n)`` -> ``(*, n)``.
    """
    if m.shape[-1] == 2:
        a, b, d = m[..., 0, 0], m[..., 0, 1], m[..., 1, 1]
        det = a * d - b * b
        r0, r1 = rhs[..., 0], rhs[..., 1]
        return torch.stack(((d * r0 - b * r1) / det, (a * r1 - b * r0) / det), -1)
    m, rhs = torch.broadcast_tensors(m, rhs[..., None])
    return torch.linalg.solve_ex(m, rhs, check_errors=False)[0][..., 0]


def two_link_inertia(c2: torch.Tensor, k: dict) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """``(M11, M12, M22)`` of the two-link arm (paper notes §1) from ``cos q2`` and the
    constants ``k`` of :meth:`TwoLinkArm.closed_form_constants`:
    ``M11 = m11c + a2 cos q2 + J1``, ``M12 = b + a cos q2``, ``M22 = m22``.

    Shape: ``c2: (*)``, constants ``(*batch_shape,)`` -> three broadcast ``(*)``.
    """
    return k["m11c"] + k["a2"] * c2 + k["J1"], k["b"] + k["a"] * c2, k["m22"]


def two_link_coriolis(s2: torch.Tensor, qd: torch.Tensor, k: dict) -> tuple[torch.Tensor, torch.Tensor]:
    """``(c1, c2)`` of eq. (1) for the two-link arm: ``h = −a sin q2``,
    ``c1 = h (2 q̇1 q̇2 + q̇2²)``, ``c2 = −h q̇1²``.

    Shape: ``s2: (*)`` (``sin q2``), ``qd: (*, 2)`` -> two ``(*)``.
    """
    h = -k["a"] * s2
    qd1, qd2 = qd[..., 0], qd[..., 1]
    return h * (2 * qd1 * qd2 + qd2 * qd2), -h * qd1 * qd1


def two_link_gravity(gamma: torch.Tensor, c12: torch.Tensor, k: dict) -> tuple[torch.Tensor, torch.Tensor]:
    """``(g1, g2)`` of eq. (1): ``g2 = g2c cos(q1 + q2)``, ``g1 = g1c γ + g2`` with ``γ = cos q2``
    (``"paper"`` preset) or ``cos q1`` (``"physical"``).

    Shape: ``gamma, c12: (*)`` -> two ``(*)``.
    """
    g2 = k["g2c"] * c12
    return k["g1c"] * gamma + g2, g2


def two_link_acceleration(q: torch.Tensor, qd: torch.Tensor, tau: torch.Tensor, k: dict,
                          paper_gravity: bool) -> torch.Tensor:
    """``q̈ = M⁻¹(τ − c − g)`` of the two-link arm (eqs. 1–2, ``τ = u + d``): the terms of
    :func:`two_link_inertia`, :func:`two_link_coriolis` and :func:`two_link_gravity` with one
    ``sin``/``cos`` of ``q2`` and the closed-form 2×2 inverse. The one definition of the
    closed form: ``TwoLinkArm.forward_dynamics`` and the fused engine call it.

    Shape: ``q, qd, tau: (*, 2)``; constants ``k`` (:meth:`TwoLinkArm.closed_form_constants`)
    ``(*batch_shape,)`` -> ``(*, 2)``.
    """
    q1, q2 = q[..., 0], q[..., 1]
    c2, s2 = torch.cos(q2), torch.sin(q2)
    m11, m12, m22 = two_link_inertia(c2, k)
    cor1, cor2 = two_link_coriolis(s2, qd, k)
    g1, g2 = two_link_gravity(c2 if paper_gravity else torch.cos(q1), torch.cos(q1 + q2), k)
    rhs1 = tau[..., 0] - cor1 - g1
    rhs2 = tau[..., 1] - cor2 - g2
    det = m11 * m22 - m12 * m12
    return torch.stack(((m22 * rhs1 - m12 * rhs2) / det, (m11 * rhs2 - m12 * rhs1) / det), -1)


# --------------------------------------------------------------------------- modules


class PlanarArm(nn.Module):
    """Planar n-link arm of point masses (paper notes §1 "r-form"), eq. (1).

    Point mass ``m_k`` sits at the tip of segment ``k`` (length ``r_k``); joint
    ``k+1`` sits there too. Rotor inertias ``J_k`` add to the diagonal of ``M``.
    Joint angles are relative; ``q_1`` is measured from the plane's x axis and
    gravity is ``−g0`` along y. For ``n = 2`` this is ``TwoLinkArm("physical")``.

    Args:
        n: number of joints.
        masses, lengths, armature: ``m_k > 0``, ``r_k > 0``, ``J_k > 0``; anything
            broadcastable to ``(*batch_shape, n)``.
        gravity: ``g0 ≥ 0``, broadcastable to ``batch_shape``.
        disturbance: ``None``, a ``DISTURBANCES`` name, or a callable ``d(q, qd, t)``.
        batch_shape: leading dims of the parameter buffers (``(B,)`` for B robots).

    Shape: ``q, qd, u: (*, n)`` broadcasting against ``batch_shape``; ``M, C: (*, n, n)``.

    Examples:
        >>> arm = neurofuzzy.PlanarArm(3, masses=1.0, lengths=0.5, armature=0.1, dtype=torch.float64)
        >>> q = torch.tensor([0.3, -0.2, 0.1], dtype=torch.float64)
        >>> M = arm.inertia(q)
        >>> M.shape, torch.allclose(M, M.T), bool((torch.linalg.eigvalsh(M) > 0).all())
        (torch.Size([3, 3]), True, True)
    """

    PARAMETERS = ("masses", "lengths", "armature", "gravity")

    def __init__(self, n: int, masses, lengths, armature, gravity=9.81, disturbance=None,
                 batch_shape=(), device=None, dtype=None):
        super().__init__()
        if isinstance(n, bool) or not isinstance(n, int) or n < 1:
            raise ConfigError(f"n (number of joints) must be a positive int, got {n!r}")
        self._setup(n, batch_shape, disturbance, device, dtype)
        self.set_parameters(masses=masses, lengths=lengths, armature=armature, gravity=gravity)

    _BUFFERS = ("masses", "lengths", "armature")

    def _setup(self, n, batch_shape, disturbance, device, dtype) -> None:
        """Allocate the ``(*batch_shape, n)`` parameter buffers and ``g0: (*batch_shape,)``."""
        self.n = n
        self.batch_shape = torch.Size(batch_shape)
        factory = dict(device=device, dtype=dtype if dtype is not None else torch.get_default_dtype())
        for name in self._BUFFERS:
            self.register_buffer(name, torch.zeros(*self.batch_shape, n, **factory))  # (*batch, n)
        self.register_buffer("g0", torch.zeros(self.batch_shape, **factory))  # (*batch,)
        self.disturbance = make_disturbance(disturbance, **factory)

    # -- parameters -----------------------------------------------------------------

    def _slot(self, key: str):
        """``(buffer, index, must_be_positive)`` for a parameter name."""
        if key == "gravity":
            return self.g0, None, False
        if key in ("masses", "lengths", "armature"):
            return getattr(self, key), None, True
        raise ConfigError(f"unknown parameter {key!r} for {type(self).__name__}; known: {list(self.PARAMETERS)}")

    @torch.no_grad()
    def set_parameters(self, **values) -> "PlanarArm":
        """Write parameters in place (e.g. a payload change mid run); validated first.

        Keys: ``PARAMETERS``. Each value broadcasts to its buffer's shape
        (``(*batch_shape, n)``; ``(*batch_shape,)`` for ``gravity`` and scalar names).
        Returns ``self``.
        """
        for key, value in values.items():
            buf, idx, positive = self._slot(key)
            target = buf if idx is None else buf[..., idx]
            v = torch.as_tensor(value, dtype=buf.dtype, device=buf.device)
            try:
                ok = torch.broadcast_shapes(v.shape, target.shape) == target.shape
            except RuntimeError:
                ok = False
            if not ok:
                raise ShapeError(f"{key} must broadcast to shape {tuple(target.shape)}, got {tuple(v.shape)}")
            if not bool(torch.isfinite(v).all()):
                raise ConfigError(f"{key} must be finite, got {v.tolist()}")
            if positive and not bool((v > 0).all()):
                raise ConfigError(f"{key} must be positive, got {v.tolist()}")
            if not positive and not bool((v >= 0).all()):
                raise ConfigError(f"{key} must be non-negative, got {v.tolist()}")
            target.copy_(v.expand_as(target))
        return self

    def parameters_dict(self) -> dict[str, torch.Tensor]:
        """Current parameters (clones) keyed by ``PARAMETERS``."""
        out = {}
        for key in self.PARAMETERS:
            buf, idx, _ = self._slot(key)
            out[key] = (buf if idx is None else buf[..., idx]).clone()
        return out

    @torch.no_grad()
    def sample_uncertain(self, B: int, rel: float = 0.2, generator: torch.Generator | None = None):
        """``B`` copies of this robot with inertial-parameter error: every mass and
        rotor inertia multiplied by an independent factor uniform in ``[1 − rel, 1 + rel]``.

        Returns a new robot with ``batch_shape = (B, *self.batch_shape)``; lengths,
        gravity and the disturbance are copied unchanged.
        """
        if not 0 <= rel < 1:
            raise ConfigError(f"rel must be in [0, 1), got {rel}")
        new = copy.deepcopy(self)
        new.batch_shape = torch.Size((B, *self.batch_shape))
        for name in (*self._BUFFERS, "g0"):
            new._buffers[name] = new._buffers[name].expand(B, *new._buffers[name].shape).clone()
        for name in ("masses", "armature"):
            buf = new._buffers[name]
            noise = torch.rand(buf.shape, generator=generator, dtype=buf.dtype)
            buf.mul_((1 + rel * (2 * noise - 1)).to(buf.device))
        return new

    # -- dynamics -----------------------------------------------------------------------

    def inertia(self, q: torch.Tensor) -> torch.Tensor:
        """``M(q)`` of eq. (1), symmetric positive definite.  Shape: ``(*, n) -> (*, n, n)``."""
        return planar_inertia(q, self.masses, self.lengths, self.armature)

    def coriolis_matrix(self, q: torch.Tensor, qd: torch.Tensor) -> torch.Tensor:
        """Christoffel ``C(q, q̇)`` (``Ṁ − 2C`` skew).  Shape: ``(*, n) -> (*, n, n)``."""
        return planar_coriolis_matrix(q, qd, self.masses, self.lengths)

    def coriolis(self, q: torch.Tensor, qd: torch.Tensor) -> torch.Tensor:
        """``c(q, q̇) = C q̇`` of eq. (1).  Shape: ``(*, n) -> (*, n)``."""
        return planar_coriolis(q, qd, self.masses, self.lengths)

    def gravity(self, q: torch.Tensor) -> torch.Tensor:
        """``g(q)`` of eq. (1).  Shape: ``(*, n) -> (*, n)``."""
        return planar_gravity(q, self.masses, self.lengths, self.g0)

    def potential(self, q: torch.Tensor) -> torch.Tensor:
        """Potential energy with ``g = ∂V/∂q``.  Shape: ``(*, n) -> (*)``."""
        return planar_potential(q, self.masses, self.lengths, self.g0)

    def energy(self, q: torch.Tensor, qd: torch.Tensor) -> torch.Tensor:
        """Total energy ``½ q̇ᵀ M q̇ + V(q)``; conserved when ``u = d = 0``.

        Shape: ``q, qd: (*, n)`` -> ``(*)``.
        """
        kinetic = 0.5 * (qd[..., None, :] @ self.inertia(q) @ qd[..., :, None])[..., 0, 0]
        return kinetic + self.potential(q)

    def forward_dynamics(self, q: torch.Tensor, qd: torch.Tensor, u: torch.Tensor, t) -> torch.Tensor:
        """``q̈ = M⁻¹(u + d − c − g) = f + G u + v`` (eqs. 1–2), no host syncs.

        Shape: ``q, qd, u: (*, n)``; ``t`` scalar or broadcasting against ``*`` -> ``(*, n)``.
        """
        rhs = u + self.disturbance(q, qd, t) - self.coriolis(q, qd) - self.gravity(q)
        return solve_inertia(self.inertia(q), rhs)

    def forward(self, q, qd, u, t):
        """Alias of ``forward_dynamics``."""
        return self.forward_dynamics(q, qd, u, t)

    def extra_repr(self) -> str:
        return f"n={self.n}, batch_shape={tuple(self.batch_shape)}"


class TwoLinkArm(PlanarArm):
    """Two-link arm of Sec. 6 in closed form (paper notes §1):

    ``M11 = (m1+m2) r1² + m2 r2² + 2 m2 r1 r2 cos q2 + J1``,
    ``M12 = m2 r2² + m2 r1 r2 cos q2``, ``M22 = m2 r2² + J2``,
    ``c1 = −m2 r1 r2 sin q2 (2 q̇1 q̇2 + q̇2²)``, ``c2 = m2 r1 r2 sin q2 q̇1²``.

    Gravity presets (``PRESETS``):

    - ``"paper"``: as printed, ``g1 = (m1+m2) l1 cos q2 + m2 l2 cos(q1+q2)``,
      ``g2 = m2 l2 cos(q1+q2)``; no ``g0``, not derivable from a potential
      (``energy`` raises).
    - ``"physical"``: ``g1 = g0[(m1+m2) r1 cos q1 + m2 r2 cos(q1+q2)]``,
      ``g2 = g0 m2 r2 cos(q1+q2)``, ``g0 = 9.81``; equals ``PlanarArm(2, …)`` with
      lengths ``(r1, r2)``.

    Args:
        preset: ``"paper"`` or ``"physical"``.
        params: overrides of ``true_parameters()`` (keys ``m1 m2 l1 l2 r1 r2 J1 J2``;
            a given ``l_i`` without ``r_i`` sets ``r_i = l_i / 2``).
        disturbance: default ``"paper"`` (Sec. 6's friction + torque); ``None`` for none.

    Shape: as ``PlanarArm`` with ``n = 2``.

    Examples:
        >>> robot = neurofuzzy.TwoLinkArm("paper", dtype=torch.float64)
        >>> q, qd = torch.tensor([0.1, -0.2], dtype=torch.float64), torch.zeros(2, dtype=torch.float64)
        >>> M = robot.inertia(q)
        >>> torch.allclose(M, M.T), bool((torch.linalg.eigvalsh(M) > 0).all())
        (True, True)
        >>> qdd = robot.forward_dynamics(q, qd, torch.zeros(2, dtype=torch.float64), torch.tensor(0.0))
        >>> qdd.shape
        torch.Size([2])
    """

    PRESETS = ("paper", "physical")
    _BUFFERS = ("masses", "lengths", "link_lengths", "armature")
    PARAMETERS = ("m1", "m2", "l1", "l2", "r1", "r2", "J1", "J2", "masses", "lengths",
                  "link_lengths", "armature", "gravity")
    _SCALARS = {"m1": ("masses", 0), "m2": ("masses", 1), "r1": ("lengths", 0), "r2": ("lengths", 1),
                "l1": ("link_lengths", 0), "l2": ("link_lengths", 1), "J1": ("armature", 0),
                "J2": ("armature", 1)}

    def __init__(self, preset: str = "paper", params: dict | None = None, disturbance="paper",
                 batch_shape=(), device=None, dtype=None):
        if preset not in self.PRESETS:
            raise ConfigError(f"unknown TwoLinkArm preset {preset!r}; choose one of {list(self.PRESETS)}")
        p = self.true_parameters()
        params = dict(params or {})
        unknown = set(params) - set(p)
        if unknown:
            raise ConfigError(f"unknown TwoLinkArm parameters {sorted(unknown)}; known: {sorted(p)}")
        for i in ("1", "2"):
            if "l" + i in params and "r" + i not in params:
                params["r" + i] = params["l" + i] / 2
        p.update(params)
        nn.Module.__init__(self)
        self.preset = preset
        self._setup(2, batch_shape, disturbance, device, dtype)
        self.set_parameters(**{k: p[k] for k in self._SCALARS})
        if preset == "physical":
            self.set_parameters(gravity=9.81)

    @staticmethod
    def true_parameters() -> dict[str, float]:
        """Sec. 6 true parameters: ``l1=2, l2=1.6, r_i=l_i/2, J1=J2=5, m1=0.5, m2=6.35``."""
        return dict(m1=0.5, m2=6.35, l1=2.0, l2=1.6, r1=1.0, r2=0.8, J1=5.0, J2=5.0)

    @staticmethod
    def nominal_parameters() -> dict[str, float]:
        """Sec. 6 nominal parameters: ``J1⁰=4.8, J2⁰=5.1, m1⁰=0.48, m2⁰=6.30`` (lengths true)."""
        return dict(m1=0.48, m2=6.30, l1=2.0, l2=1.6, r1=1.0, r2=0.8, J1=4.8, J2=5.1)

    @classmethod
    def paper_true(cls, preset: str = "paper", **kw) -> "TwoLinkArm":
        """The Sec. 6 plant: true parameters, paper disturbance (unless ``disturbance=`` given)."""
        return cls(preset, params=cls.true_parameters(), **kw)

    @classmethod
    def paper_nominal(cls, preset: str = "paper", **kw) -> "TwoLinkArm":
        """The Sec. 6 nominal model ``M0, c0, g0`` (no disturbance unless given)."""
        kw.setdefault("disturbance", None)
        return cls(preset, params=cls.nominal_parameters(), **kw)

    def _slot(self, key: str):
        if key in self._SCALARS:
            name, idx = self._SCALARS[key]
            return getattr(self, name), idx, True
        if key == "link_lengths":
            return self.link_lengths, None, True
        if key == "gravity" and self.preset == "paper":
            raise ConfigError("the 'paper' preset has no gravity constant g0 (gravity as printed)")
        # masses/lengths/armature/gravity as for PlanarArm; scalar names e.g.
        # set_parameters(m2=2 * arm.masses[..., 1]) for a payload change.
        return super()._slot(key)

    def parameters_dict(self) -> dict[str, torch.Tensor]:
        return {k: getattr(self, n)[..., i].clone() for k, (n, i) in self._SCALARS.items()}

    def closed_form_constants(self) -> dict[str, torch.Tensor]:
        """Per-robot constants of the closed form (hoisted out of a hot loop): ``a = m2 r1 r2``,
        ``a2 = 2a``, ``b = m2 r2²``, ``m11c = (m1+m2) r1² + b``, ``J1``, ``m22 = b + J2`` and the
        gravity coefficients ``g1c``, ``g2c`` of the preset, so that ``M11 = m11c + a2 cos q2 + J1``,
        ``M12 = b + a cos q2``, ``g2 = g2c cos(q1+q2)``, ``g1 = g1c γ + g2``.

        Shape: each ``(*batch_shape,)``.
        """
        m1, m2 = self.masses[..., 0], self.masses[..., 1]
        r1, r2 = self.lengths[..., 0], self.lengths[..., 1]
        a = m2 * r1 * r2
        b = m2 * r2 * r2
        k = {"a": a, "a2": 2 * a, "b": b, "m11c": (m1 + m2) * r1 * r1 + b, "J1": self.armature[..., 0],
             "m22": b + self.armature[..., 1]}
        if self.preset == "paper":
            k["g2c"] = m2 * self.link_lengths[..., 1]
            k["g1c"] = (m1 + m2) * self.link_lengths[..., 0]
        else:
            k["g2c"] = self.g0 * m2 * r2
            k["g1c"] = self.g0 * (m1 + m2) * r1
        return k

    def inertia(self, q):
        m11, m12, m22 = two_link_inertia(torch.cos(q[..., 1]), self.closed_form_constants())
        m11, m12, m22 = torch.broadcast_tensors(m11, m12, m22)
        return torch.stack((torch.stack((m11, m12), -1), torch.stack((m12, m22), -1)), -2)

    def _h(self, q):
        """``h = −m2 r1 r2 sin q2``.  Shape: ``(*, 2) -> (*)``."""
        return -self.closed_form_constants()["a"] * torch.sin(q[..., 1])

    def coriolis_matrix(self, q, qd):
        h = self._h(q)
        qd1, qd2 = qd[..., 0], qd[..., 1]
        return torch.stack((torch.stack((h * qd2, h * (qd1 + qd2)), -1),
                            torch.stack((-h * qd1, torch.zeros_like(h * qd1)), -1)), -2)

    def coriolis(self, q, qd):
        return torch.stack(two_link_coriolis(torch.sin(q[..., 1]), qd, self.closed_form_constants()), -1)

    def gravity(self, q):
        k = self.closed_form_constants()
        gamma = torch.cos(q[..., 1] if self.preset == "paper" else q[..., 0])
        return torch.stack(torch.broadcast_tensors(*two_link_gravity(gamma, torch.cos(q[..., 0] + q[..., 1]), k)), -1)

    def forward_dynamics(self, q, qd, u, t):
        """``q̈ = M⁻¹(u + d − c − g)`` (eqs. 1–2): :func:`two_link_acceleration` of this robot's
        constants with ``τ = u + d`` (the simulation hot path).

        Shape: ``q, qd, u: (*, 2)`` -> ``(*, 2)``.
        """
        tau = u + self.disturbance(q, qd, t)
        return two_link_acceleration(q, qd, tau, self.closed_form_constants(), self.preset == "paper")

    def potential(self, q):
        if self.preset == "paper":
            raise ConfigError("the 'paper' gravity is not derivable from a potential; use preset='physical'")
        return super().potential(q)

    def extra_repr(self) -> str:
        return f"preset={self.preset!r}, batch_shape={tuple(self.batch_shape)}"


def _three_link(**kw) -> PlanarArm:
    """Illustrative 3-link arm: Sec. 6's first two segments plus a light third one."""
    return PlanarArm(3, masses=(0.5, 6.35, 1.0), lengths=(1.0, 0.8, 0.6), armature=(5.0, 5.0, 5.0), **kw)


ROBOTS = {
    "paper": lambda **kw: TwoLinkArm.paper_true("paper", **kw),
    "physical": lambda **kw: TwoLinkArm.paper_true("physical", **kw),
    "planar3": _three_link,
}


def make_robot(name: str, **kw) -> PlanarArm:
    """Build a preset from ``ROBOTS``; unknown names raise ``ConfigError`` listing them.

    Examples:
        >>> robot = neurofuzzy.make_robot("planar3", dtype=torch.float64)
        >>> type(robot).__name__, robot.n
        ('PlanarArm', 3)
        >>> try:
        ...     neurofuzzy.make_robot("scara")
        ... except neurofuzzy.ConfigError as err:
        ...     print(err)
        unknown robot preset 'scara'; choose one of ['paper', 'physical', 'planar3']
    """
    if name not in ROBOTS:
        raise ConfigError(f"unknown robot preset {name!r}; choose one of {sorted(ROBOTS)}")
    return ROBOTS[name](**kw)
