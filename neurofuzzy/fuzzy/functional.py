"""The math of the network of Fig. 3 as pure functions (paper Sec. 3, paper notes §2).

Modules in :mod:`neurofuzzy.fuzzy.membership` and :mod:`neurofuzzy.fuzzy.layers` are thin
wrappers around these functions. Every function broadcasts over leading
dimensions; parameters with leading ``batch_shape`` dims (one controller per
batch element) broadcast against inputs with the same leading dims.

The same functions are the generic neuro-fuzzy blocks of :mod:`neurofuzzy.fuzzy.tsk`
(TSK/ANFIS models): there the symbols are ``N`` samples, ``d`` inputs, ``L``
labels per input, ``R`` rules (``R = m`` for the grid), ``o`` outputs (``n`` for
the controller). One definition of each piece of math serves both.

Shape symbols (fixed project-wide): ``B`` batch of independent controllers,
``n`` joints, ``d = 2n`` rule inputs, ``L`` labels per input, ``m = L**d``
rules, ``m_e`` error rules per joint. ``*`` is any number of leading dims.
"""
from __future__ import annotations

from typing import Optional

import torch

from ..errors import ConfigError, SingularGainError

__all__ = [
    "sigmoid_membership",
    "gaussian_membership",
    "generalized_bell_membership",
    "partition_bell_membership",
    "trapezoidal_membership",
    "triangular_membership",
    "s_membership",
    "z_membership",
    "pi_membership",
    "log_sigmoid_membership",
    "log_gaussian_membership",
    "log_generalized_bell_membership",
    "log_partition_bell_membership",
    "safe_log",
    "rule_firing",
    "log_rule_firing",
    "reduce_tnorm",
    "log_reduce_tnorm",
    "select_antecedents",
    "normalize_firing",
    "normalize_log_firing",
    "linear_consequents",
    "tsk_regressor",
    "spread_regressor",
    "consequent_regressor",
    "singleton_consequents",
    "takagi_sugeno",
    "takagi_sugeno_output",
    "centre_average",
    "gain_matrix",
    "consequent_sum",
    "solve_gain",
    "TNORMS",
    "LOG_TNORMS",
]


# ----------------------------------------------------------------------------
# Membership functions (eq. 8, eq. 9, Sec. 6)
# ----------------------------------------------------------------------------

def sigmoid_membership(x: torch.Tensor, centre: torch.Tensor, slope: torch.Tensor) -> torch.Tensor:
    """Sigmoid labels ``mu = 1 / (1 + exp(-s (r - c)))`` (Sec. 6, NB and PB).

    Shape:
        x: ``(*, d)``; centre, slope: ``(*batch, d, L)`` (signed slope ``s``);
        returns ``(*, d, L)``.
    """
    return torch.sigmoid(slope * (x.unsqueeze(-1) - centre))  # (*, d, L)


def gaussian_membership(x: torch.Tensor, centre: torch.Tensor, width: torch.Tensor) -> torch.Tensor:
    """Gaussian labels ``mu = exp(-((r - c)/sigma)^2)`` (eq. 8 has ``sigma = 1``).

    Shape:
        x: ``(*, d)``; centre, width: ``(*batch, d, L)``; returns ``(*, d, L)``.
    """
    z = (x.unsqueeze(-1) - centre) / width  # (*, d, L)
    return torch.exp(-z * z)


def generalized_bell_membership(
    x: torch.Tensor, centre: torch.Tensor, width: torch.Tensor, shape: torch.Tensor
) -> torch.Tensor:
    """Generalised bell ``mu = 1 / (1 + |(r - c)/a|^(2b))``.

    Computed as ``1 / (1 + (z^2)^b)``; the gradient with respect to ``b`` is
    undefined exactly at ``r = c`` (``0 * log 0``), as for the formula itself.

    Shape:
        x: ``(*, d)``; centre, width (``a``), shape (``b``): ``(*batch, d, L)``;
        returns ``(*, d, L)``.
    """
    z = (x.unsqueeze(-1) - centre) / width  # (*, d, L)
    return 1.0 / (1.0 + (z * z).pow(shape))


def partition_bell_membership(x: torch.Tensor, centre: torch.Tensor, width: torch.Tensor) -> torch.Tensor:
    """Normalised Gaussians over the labels, a bell family satisfying eq. (9).

    ``mu_l(r) = exp(-((r - c_l)/sigma_l)^2) / sum_l' exp(-((r - c_l')/sigma_l')^2)``,
    computed as a softmax over the label axis, so ``sum_l mu_l(r) = 1`` for every
    ``r`` (no underflow to 0/0 far from all centres).

    Shape:
        x: ``(*, d)``; centre, width: ``(*batch, d, L)``; returns ``(*, d, L)``.
    """
    z = (x.unsqueeze(-1) - centre) / width  # (*, d, L)
    return torch.softmax(-z * z, dim=-1)


def trapezoidal_membership(
    x: torch.Tensor, centre: torch.Tensor, core: torch.Tensor, left: torch.Tensor, right: torch.Tensor
) -> torch.Tensor:
    """Trapezoid: 1 on the core ``[c - h, c + h]``, linear to 0 over ``left``/``right``.

    ``mu = clip(min((r - (c - h - s_l)) / s_l, ((c + h + s_r) - r) / s_r), 0, 1)``
    with half-core ``h >= 0`` and spreads ``s_l, s_r > 0`` (the feet are at
    ``c - h - s_l`` and ``c + h + s_r``). Zero outside the feet (no support).

    Shape:
        x: ``(*, d)``; centre, core, left, right: ``(*batch, d, L)``; returns ``(*, d, L)``.
    """
    r = x.unsqueeze(-1)  # (*, d, 1)
    rise = (r - (centre - core - left)) / left
    fall = ((centre + core + right) - r) / right
    return torch.minimum(rise, fall).clamp(0.0, 1.0)  # (*, d, L)


def triangular_membership(
    x: torch.Tensor, centre: torch.Tensor, left: torch.Tensor, right: torch.Tensor
) -> torch.Tensor:
    """Triangle with apex 1 at ``c`` and feet at ``c - s_l``, ``c + s_r``: a trapezoid with ``h = 0``.

    Shape:
        x: ``(*, d)``; centre, left, right: ``(*batch, d, L)``; returns ``(*, d, L)``.
    """
    return trapezoidal_membership(x, centre, torch.zeros_like(centre), left, right)


def _s_curve(t: torch.Tensor) -> torch.Tensor:
    """Zadeh's quadratic S spline on ``t``: 0 for ``t <= -1``, ``½(1+t)²`` on ``[-1, 0]``,
    ``1 - ½(1-t)²`` on ``[0, 1]``, 1 for ``t >= 1`` (continuous with its derivative)."""
    u = t.clamp(-1.0, 1.0)
    return torch.where(u < 0, 0.5 * (1.0 + u) ** 2, 1.0 - 0.5 * (1.0 - u) ** 2)


def s_membership(x: torch.Tensor, centre: torch.Tensor, width: torch.Tensor) -> torch.Tensor:
    """S-shaped label: rises from 0 at ``c - w`` through ½ at ``c`` to 1 at ``c + w``.

    ``mu = S((r - c)/w)`` with Zadeh's quadratic spline (MATLAB ``smf(r, [c-w, c+w])``).

    Shape:
        x: ``(*, d)``; centre, width: ``(*batch, d, L)``; returns ``(*, d, L)``.
    """
    return _s_curve((x.unsqueeze(-1) - centre) / width)


def z_membership(x: torch.Tensor, centre: torch.Tensor, width: torch.Tensor) -> torch.Tensor:
    """Z-shaped label, the mirror of :func:`s_membership`: ``mu = S(-(r - c)/w)``.

    Shape:
        x: ``(*, d)``; centre, width: ``(*batch, d, L)``; returns ``(*, d, L)``.
    """
    return _s_curve((centre - x.unsqueeze(-1)) / width)


def pi_membership(
    x: torch.Tensor, centre: torch.Tensor, core: torch.Tensor, left: torch.Tensor, right: torch.Tensor
) -> torch.Tensor:
    """Pi-shaped label: an S rise over ``[c - h - s_l, c - h]``, 1 on the core, a Z fall
    over ``[c + h, c + h + s_r]`` (MATLAB ``pimf``). The two curves never overlap
    below 1, so their product is the label.

    Shape:
        x: ``(*, d)``; centre, core (``h >= 0``), left, right (``> 0``): ``(*batch, d, L)``;
        returns ``(*, d, L)``.
    """
    r = x.unsqueeze(-1)  # (*, d, 1)
    rise = _s_curve((r - (centre - core - 0.5 * left)) / (0.5 * left))
    fall = _s_curve(((centre + core + 0.5 * right) - r) / (0.5 * right))
    return rise * fall


# ----------------------------------------------------------------------------
# Log-domain memberships (for log-domain firing; see normalize_log_firing)
# ----------------------------------------------------------------------------

def safe_log(mu: torch.Tensor) -> torch.Tensor:
    """``log mu`` with ``log 0 = -inf`` and a zero (never NaN) gradient there.

    Shape: any -> same.
    """
    pos = mu > 0
    return torch.where(pos, torch.log(torch.where(pos, mu, torch.ones_like(mu))),
                       torch.full_like(mu, float("-inf")))


def log_sigmoid_membership(x: torch.Tensor, centre: torch.Tensor, slope: torch.Tensor) -> torch.Tensor:
    """``log`` of :func:`sigmoid_membership`, ``logsigmoid(s (r - c))`` (no underflow).

    Shape: as :func:`sigmoid_membership`.
    """
    return torch.nn.functional.logsigmoid(slope * (x.unsqueeze(-1) - centre))


def log_gaussian_membership(x: torch.Tensor, centre: torch.Tensor, width: torch.Tensor) -> torch.Tensor:
    """``log`` of :func:`gaussian_membership`, ``-((r - c)/σ)²``.

    Shape: as :func:`gaussian_membership`.
    """
    z = (x.unsqueeze(-1) - centre) / width  # (*, d, L)
    return -z * z


def log_generalized_bell_membership(
    x: torch.Tensor, centre: torch.Tensor, width: torch.Tensor, shape: torch.Tensor
) -> torch.Tensor:
    """``log`` of :func:`generalized_bell_membership`, ``-log1p((z²)^b)``.

    Shape: as :func:`generalized_bell_membership`.
    """
    z = (x.unsqueeze(-1) - centre) / width  # (*, d, L)
    return -torch.log1p((z * z).pow(shape))


def log_partition_bell_membership(x: torch.Tensor, centre: torch.Tensor, width: torch.Tensor) -> torch.Tensor:
    """``log`` of :func:`partition_bell_membership` (a log-softmax over the labels).

    Shape: as :func:`partition_bell_membership`.
    """
    z = (x.unsqueeze(-1) - centre) / width  # (*, d, L)
    return torch.log_softmax(-z * z, dim=-1)


# ----------------------------------------------------------------------------
# Rule matching (eq. 3, eq. 4 matching degree): t-norms, grid and rule lists
# ----------------------------------------------------------------------------

#: T-norms by name: the binary operation that combines two inputs' degrees.
#: ``"geometric"`` is the product followed by the ``d``-th root (HTSK's mean of
#: log-degrees, Cui et al. 2021), which keeps the firing of many inputs away from 0.
TNORMS = {"product": torch.mul, "min": torch.minimum, "geometric": torch.mul}
#: The same t-norms on log-degrees.
LOG_TNORMS = {"product": torch.add, "min": torch.minimum, "geometric": torch.add}


def _tnorm_op(tnorm: str, table: dict):
    try:
        return table[tnorm]
    except KeyError:
        raise ConfigError(f"tnorm must be one of {sorted(table)}, got {tnorm!r}") from None


def rule_firing(mu: torch.Tensor, tnorm: str = "product") -> torch.Tensor:
    """Matching degrees ``ĝ^j = A_1^j(s_1) * ... * A_d^j(s_d)`` of a grid partition.

    Rule ``j`` takes label ``l_k`` for input ``k``; ``l_1`` is the most
    significant digit (row-major): ``j = sum_k l_k L^(d-1-k)``. Built by ``d-1``
    successive broadcast outer products with the T-norm (see :data:`TNORMS`;
    ``"geometric"`` takes the ``d``-th root at the end).

    Shape:
        mu: ``(*, d, L)``; returns ``(*, m)`` with ``m = L**d``.
    """
    t = _tnorm_op(tnorm, TNORMS)
    g = mu[..., 0, :]  # (*, L)
    for k in range(1, mu.shape[-2]):
        g = t(g.unsqueeze(-1), mu[..., k, :].unsqueeze(-2)).flatten(-2)  # (*, L**(k+1))
    return g.pow(1.0 / mu.shape[-2]) if tnorm == "geometric" else g


def log_rule_firing(log_mu: torch.Tensor, tnorm: str = "product") -> torch.Tensor:
    """:func:`rule_firing` on log-degrees: ``log ĝ^j`` of the grid, same rule order.

    Shape:
        log_mu: ``(*, d, L)``; returns ``(*, m)``.
    """
    t = _tnorm_op(tnorm, LOG_TNORMS)
    lg = log_mu[..., 0, :]  # (*, L)
    for k in range(1, log_mu.shape[-2]):
        lg = t(lg.unsqueeze(-1), log_mu[..., k, :].unsqueeze(-2)).flatten(-2)  # (*, L**(k+1))
    return lg / log_mu.shape[-2] if tnorm == "geometric" else lg


def gaussian_cluster_log_firing(x: torch.Tensor, centre: torch.Tensor, width: torch.Tensor,
                                tnorm: str = "product") -> torch.Tensor:
    """``log ĝ^j`` of one-rule-per-cluster Gaussian labels, as matrix products.

    Rule ``j`` takes label ``j`` of every input, so with the product t-norm
    ``log ĝ^j = -Σ_k ((x_k - c_kj)/σ_kj)²`` (eq. 3 with :func:`gaussian_membership`;
    ``"geometric"``: the mean over ``k``). The square is expanded,
    ``Σ_k a_kj x_k² - 2 Σ_k a_kj c_kj x_k + Σ_k a_kj c_kj²`` with ``a = σ^-2``, so the
    sums over the inputs are two matrix products with the inputs shared by
    every model of a batch (the ``(*, d, R)`` degrees are never formed). The
    expansion costs absolute accuracy ``~ eps · Σ_k a_kj (x_k² + c_kj²)`` (as in
    ``torch.cdist``'s matrix-product path): about 1e-14 in float64 on
    standardised inputs, 1e-5 in float32.

    Shape:
        x: ``(*, d)``; centre, width: ``(*batch, d, R)``; returns ``(*, R)``.
    """
    if tnorm not in ("product", "geometric"):
        raise ConfigError(f"gaussian_cluster_log_firing needs tnorm 'product' or 'geometric', got {tnorm!r}")
    a = width.pow(-2)  # (*batch, d, R)
    ac = a * centre
    q = (torch.einsum("...k,...kj->...j", x * x, a) - 2.0 * torch.einsum("...k,...kj->...j", x, ac)
         + (ac * centre).sum(-2))  # (*, R)
    return -q / x.shape[-1] if tnorm == "geometric" else -q


def select_antecedents(mu: torch.Tensor, antecedents: torch.Tensor, fill: float = 1.0) -> torch.Tensor:
    """Degrees of each rule's own labels: ``out[..., k, j] = mu[..., k, antecedents[j, k]]``.

    ``antecedents[j, k] = -1`` means input ``k`` does not appear in rule ``j``
    (its degree is ``fill``: 1 for degrees, 0 for log-degrees).

    Shape:
        mu: ``(*, d, L)``; antecedents: ``(R, d)`` long; returns ``(*, d, R)``.
    """
    idx = antecedents.clamp_min(0).T  # (d, R)
    out = mu.gather(-1, idx.expand(*mu.shape[:-1], idx.shape[-1]))  # (*, d, R)
    missing = (antecedents < 0).T  # (d, R)
    return torch.where(missing, torch.full_like(out, fill), out) if bool(missing.any()) else out


def reduce_tnorm(mu_rules: torch.Tensor, tnorm: str = "product") -> torch.Tensor:
    """Matching degrees of rules given each rule's label degree per input (eq. 3).

    Shape:
        mu_rules: ``(*, d, R)``; returns ``(*, R)``.
    """
    _tnorm_op(tnorm, TNORMS)
    if tnorm == "min":
        return mu_rules.amin(-2)
    g = mu_rules.prod(-2)  # (*, R)
    return g.pow(1.0 / mu_rules.shape[-2]) if tnorm == "geometric" else g


def log_reduce_tnorm(log_mu_rules: torch.Tensor, tnorm: str = "product") -> torch.Tensor:
    """:func:`reduce_tnorm` on log-degrees (sum, min or mean over the inputs).

    Shape:
        log_mu_rules: ``(*, d, R)``; returns ``(*, R)``.
    """
    _tnorm_op(tnorm, LOG_TNORMS)
    if tnorm == "min":
        return log_mu_rules.amin(-2)
    return log_mu_rules.mean(-2) if tnorm == "geometric" else log_mu_rules.sum(-2)


def normalize_firing(g: torch.Tensor, eps: Optional[float] = None) -> torch.Tensor:
    """Fuzzy basis functions ``ĝ^j / sum_j' ĝ^j'``.

    Where the total firing is ``<= eps`` (default: the dtype's smallest normal
    number) no rule fires and the result is all zeros (no rule contributes:
    eq. 12 then gives ``D = C`` and ``F = 0``); its gradient there is zero, never NaN.

    Shape:
        g: ``(*, m)``; returns ``(*, m)``.
    """
    if eps is None:
        eps = torch.finfo(g.dtype).tiny
    s = g.sum(-1, keepdim=True)  # (*, 1)
    fires = s > eps
    s_safe = torch.where(fires, s, torch.ones_like(s))
    return torch.where(fires, g / s_safe, torch.zeros_like(g))


def normalize_log_firing(log_g: torch.Tensor) -> torch.Tensor:
    """Fuzzy basis functions from log-firing: ``exp(log ĝ^j - logsumexp_j' log ĝ^j')``.

    Equal to :func:`normalize_firing` of ``exp(log ĝ)`` wherever that is finite,
    and also where every ``ĝ^j`` underflows in the working dtype (the largest
    log-firing is subtracted first). Where no rule fires at all (every
    ``log ĝ^j = -inf``, e.g. outside the support of triangular labels) the
    result is all zeros with zero gradient, as in :func:`normalize_firing`.

    Shape:
        log_g: ``(*, R)``; returns ``(*, R)``.
    """
    top = log_g.detach().amax(-1, keepdim=True)  # (*, 1); the softmax does not depend on it
    fires = torch.isfinite(top)
    z = torch.exp(log_g - torch.where(fires, top, torch.zeros_like(top)))  # (*, R), max 1 where fires
    s = z.sum(-1, keepdim=True)
    return torch.where(fires, z / torch.where(fires, s, torch.ones_like(s)), torch.zeros_like(z))


# ----------------------------------------------------------------------------
# Implication (eqs. 10, 11) and the computed-torque form (eq. 12)
# ----------------------------------------------------------------------------

def spread_regressor(g: torch.Tensor) -> torch.Tensor:
    """Spread regressor ``f~^j = ĝ^j ((ĝ^j)^-1 - 1)^(1/2) = sqrt(ĝ^j (1 - ĝ^j))`` (eq. 12).

    Safe at ``ĝ in {0, 1}`` (and outside ``[0, 1]``): there ``ĝ (1 - ĝ) <= 0``
    and the value is exactly 0 with gradient 0 (the one-sided derivative is
    infinite; we take the zero subgradient so no NaN/inf reaches an optimiser).

    Shape:
        g: ``(*, m)``; returns ``(*, m)``.
    """
    v = g * (1.0 - g)
    pos = v > 0
    v_safe = torch.where(pos, v, torch.ones_like(v))
    return torch.where(pos, torch.sqrt(v_safe), torch.zeros_like(v))


def consequent_regressor(g: torch.Tensor) -> torch.Tensor:
    """Regressor ``f̂ = (-ĝ, f~)`` of eq. (12), so ``F_i = -θ_i^{(ca)T} f̂``.

    Shape:
        g: ``(*, m)``; returns ``(*, 2m)``.
    """
    return torch.cat([-g, spread_regressor(g)], dim=-1)  # (*, 2m)


def singleton_consequents(
    c_u: torch.Tensor, alpha: torch.Tensor, beta: torch.Tensor, g: torch.Tensor
) -> torch.Tensor:
    """Singleton locations, eq. (10): ``c̄ = c_u - ½ β α ((ĝ)^-1 - 1)^(1/2)``.

    ``α = α_L - α_R`` is the spread difference, ``β`` the stage-I credit. ĝ is
    clamped below at the dtype's smallest normal number so the result stays
    finite; a rule with ``ĝ = 0`` has no weight in eq. (6) anyway.

    Shape:
        c_u, alpha, beta: ``(*, n, m)``; g: ``(*, m)``; returns ``(*, n, m)``.
    """
    gi = g.clamp_min(torch.finfo(g.dtype).tiny).unsqueeze(-2)  # (*, 1, m)
    root = torch.sqrt((1.0 / gi - 1.0).clamp_min(0.0))
    return c_u - 0.5 * beta * alpha * root


def takagi_sugeno(e: torch.Tensor, qdd_d: torch.Tensor, gains: torch.Tensor) -> torch.Tensor:
    """Takagi–Sugeno consequents of the error rules, eq. (11): ``c = q̈_d - a^T e``.

    Shape:
        e: ``(*, n, 2)``; qdd_d: ``(*, n)``; gains ``a = (k_p, k_v)``:
        ``(*, n, m_e, 2)``; returns ``(*, n, m_e)``.
    """
    return qdd_d.unsqueeze(-1) - (gains * e.unsqueeze(-2)).sum(-1)  # (*, n, m_e)


def takagi_sugeno_output(
    e: torch.Tensor, qdd_d: torch.Tensor, gains: torch.Tensor, g_e: Optional[torch.Tensor] = None
) -> torch.Tensor:
    """``h_i = Σ_j ĝ_{e,i}^j (q̈_id - a_i^{jT} e_i)`` (eqs. 9, 11; ``h`` of eq. 12).

    With eq. (9) (``Σ_j ĝ_{e,i}^j = 1``) and equal gains this is
    ``q̈_id - a_i^T e_i``. ``g_e=None`` is allowed only for ``m_e = 1``.

    Shape:
        e: ``(*, n, 2)``; qdd_d: ``(*, n)``; gains: ``(*, n, m_e, 2)``;
        g_e: ``(*, n, m_e)`` or None; returns ``(*, n)``.
    """
    c = takagi_sugeno(e, qdd_d, gains)  # (*, n, m_e)
    if g_e is None:
        if c.shape[-1] != 1:
            raise ConfigError(f"g_e of shape (*, n, m_e) is required when m_e = {c.shape[-1]} > 1")
        return c.squeeze(-1)
    return (g_e * c).sum(-1)


def gain_matrix(omega: torch.Tensor, g: torch.Tensor, bias: torch.Tensor) -> torch.Tensor:
    """``D_ik = ω_ik^T ĝ + c_ik`` (eq. 12; paper notes §2 reads the printed ``ĝ_1`` as ``ĝ_n``).

    Shape:
        omega: ``(*, n, n, m)``; g: ``(*, m)``; bias ``C``: ``(*, n, n)`` or a
        scalar tensor; returns ``(*, n, n)``.
    """
    # Broadcast multiply-and-sum: batched matmul with these broadcast shapes is
    # pathologically slow on CPU (float64 MKL bmm), and this form fuses under compile.
    return (omega * g[..., None, None, :]).sum(-1) + bias  # (*, n, n)


def consequent_sum(theta_c: torch.Tensor, alpha: Optional[torch.Tensor], g: torch.Tensor) -> torch.Tensor:
    """``F_i = -θ_i^{(ca)T} f̂ = Σ_j θ_{c,ij} ĝ_j - Σ_j α_ij f~_j`` (eq. 12).

    The TSK defuzzifier (normalised weighted sum of the rule outputs) for
    normalised firing ``ĝ``; ``α = None`` drops the spread-credit term (plain
    TSK). In the paper ``θ_c = ω_ii c_u`` are the credit-weighted consequent
    centres. With ``β = 1/ω`` the numerator of eq. (6) is
    ``Σ_j θ_{c,ij} ĝ_j - ½ Σ_j α^{(10)}_ij f~_j``, so this ``α`` is ½ of eq. (10)'s
    spread difference (a reparametrisation). In a TSK model ``θ_c`` are the rule
    outputs: constants (zero order) or :func:`linear_consequents` (first order).

    Shape:
        theta_c: ``(*, n, m)`` (TSK: ``(*, o, R)``); alpha: same or None;
        g: ``(*, m)``; returns ``(*, n)``.
    """
    if alpha is None:
        return (theta_c * g[..., None, :]).sum(-1)  # (*, o)
    ft = spread_regressor(g)  # (*, m)
    return (theta_c * g[..., None, :] - alpha * ft[..., None, :]).sum(-1)  # (*, n)


def linear_consequents(theta: torch.Tensor, x: torch.Tensor) -> torch.Tensor:
    """First-order (linear) rule outputs ``c_oj(x) = Σ_k θ_ojk x_k + θ_oj,d`` (TSK/ANFIS).

    The last entry of each rule's row is the constant term.

    Shape:
        theta: ``(*batch, o, R, d + 1)``; x: ``(*, d)`` (``*`` ending in ``*batch``);
        returns ``(*, o, R)``.
    """
    return torch.einsum("...ork,...k->...or", theta[..., :-1], x) + theta[..., -1]


def tsk_regressor(g: torch.Tensor, x: Optional[torch.Tensor] = None, spread: bool = False) -> torch.Tensor:
    """Design row of a TSK output, linear in the consequent parameters.

    Zero order (``x=None``): ``φ = ĝ``, so ``y_o = φ · θ_o`` with ``θ: (o, R)``.
    First order: ``φ = vec(ĝ_j [x, 1])`` (rule-major), so ``y_o = φ · vec(θ_o)``
    with ``θ: (o, R, d + 1)`` as in :func:`linear_consequents`. ``spread=True``
    appends ``-f~`` (eq. 12), whose coefficients are the spread credits ``α``.
    The least-squares step of hybrid learning solves for these coefficients.

    Shape:
        g: ``(*, R)``; x: ``(*, d)`` or None; returns ``(*, P)`` with
        ``P = R`` or ``R (d + 1)``, plus ``R`` with ``spread``.
    """
    if x is None:
        phi = g
    else:
        x1 = torch.cat([x, torch.ones_like(x[..., :1])], -1)  # (*, d + 1)
        phi = (g.unsqueeze(-1) * x1.unsqueeze(-2)).flatten(-2)  # (*, R (d + 1))
    return torch.cat([phi, -spread_regressor(g)], -1) if spread else phi


def centre_average(
    omega: torch.Tensor,
    g: torch.Tensor,
    cbar: torch.Tensor,
    *,
    rcond: float = 1e-8,
    on_singular: str = "raise",
) -> torch.Tensor:
    """Centre-average defuzzification with credits, eq. (6), literally:

    ``u = [Σ_j ω_ik^j ĝ^j]^-1 [Σ_j ω_ii^j ĝ^j c̄_i^j]`` (no bias matrix), solved
    by :func:`solve_gain`.

    Shape:
        omega: ``(*, n, n, m)``; g: ``(*, m)``; cbar: ``(*, n, m)``; returns ``(*, n)``.
    """
    den = gain_matrix(omega, g, torch.zeros((), dtype=g.dtype, device=g.device))  # (*, n, n)
    w_ii = torch.diagonal(omega, dim1=-3, dim2=-2).movedim(-1, -2)  # (*, n, m)
    num = (w_ii * g.unsqueeze(-2) * cbar).sum(-1)  # (*, n)
    return solve_gain(den, num, rcond=rcond, on_singular=on_singular)


_ON_SINGULAR = ("raise", "nan")


def solve_gain(
    D: torch.Tensor, rhs: torch.Tensor, *, rcond: float = 1e-8, on_singular: str = "raise"
) -> torch.Tensor:
    """Batched ``u = D^-1 rhs`` (eq. 12) with a conditioning check.

    A matrix counts as singular when it holds a non-finite entry or its
    reciprocal 2-norm condition number ``σ_min/σ_max`` (``torch.linalg.svdvals``,
    computed without gradient) is below ``rcond``.

    ``on_singular="raise"``: raise :class:`SingularGainError` naming the batch
    indices and their measured ``σ_min/σ_max`` (one host sync).
    ``on_singular="nan"``: those elements' ``u`` are NaN and their gradient is
    zero; the others are solved normally. No host sync in this mode.

    Shape:
        D: ``(*, n, n)``; rhs: ``(*, n)``; returns ``(*, n)`` (broadcast of both).
    """
    if on_singular not in _ON_SINGULAR:
        raise ConfigError(f"on_singular must be one of {_ON_SINGULAR}, got {on_singular!r}")
    with torch.no_grad():
        finite = torch.isfinite(D).all(-1).all(-1)  # (*,)
        eye = torch.eye(D.shape[-1], dtype=D.dtype, device=D.device)
        rc = _reciprocal_condition(torch.where(finite[..., None, None], D, eye))  # (*,)
        bad = ~finite | ~(rc >= rcond)  # (*,)
    if on_singular == "raise":
        if bool(bad.any()):
            idx = bad.nonzero().tolist()
            conds = rc[bad].tolist()
            shown = ", ".join(f"{tuple(i)}: {c:.3g}" for i, c in zip(idx[:8], conds[:8]))
            more = f" and {len(idx) - 8} more" if len(idx) > 8 else ""
            raise SingularGainError(
                f"gain matrix D (eq. 12) is singular or badly conditioned (sigma_min/sigma_max < "
                f"rcond={rcond:g}) at batch indices {shown}{more}"
            )
        return _solve(D, rhs)
    D_safe = torch.where(bad[..., None, None], eye, D)
    u = _solve(D_safe, rhs)  # (*, n)
    return torch.where(bad.unsqueeze(-1), torch.full_like(u, float("nan")), u)


def _reciprocal_condition(D: torch.Tensor) -> torch.Tensor:
    """``σ_min/σ_max`` of ``D``; closed form for ``n = 2`` (an SVD per step is slow).

    For 2×2: ``σ_max² + σ_min² = ‖D‖_F²`` and ``σ_max σ_min = |det D|``.

    Shape: ``(*, n, n) -> (*)``.
    """
    if D.shape[-1] != 2:
        sv = torch.linalg.svdvals(D)  # (*, n)
        return sv[..., -1] / sv[..., 0].clamp_min(torch.finfo(D.dtype).tiny)
    fro2 = D.square().sum((-1, -2))
    det = (D[..., 0, 0] * D[..., 1, 1] - D[..., 0, 1] * D[..., 1, 0]).abs()
    disc = (fro2 * fro2 - 4 * det * det).clamp_min(0).sqrt()
    smax2 = 0.5 * (fro2 + disc)
    return det / smax2.clamp_min(torch.finfo(D.dtype).tiny)  # σ_min/σ_max = |det|/σ_max²


def _solve(D: torch.Tensor, rhs: torch.Tensor) -> torch.Tensor:
    """``D⁻¹ rhs``; Cramer's rule for ``n = 2`` (far cheaper than LU for tiny systems).

    Shape: ``(*, n, n)``, ``(*, n) -> (*, n)``.
    """
    if D.shape[-1] != 2:
        return torch.linalg.solve(D, rhs.unsqueeze(-1)).squeeze(-1)
    a, b, c, d = D[..., 0, 0], D[..., 0, 1], D[..., 1, 0], D[..., 1, 1]
    r0, r1 = rhs[..., 0], rhs[..., 1]
    det = a * d - b * c
    return torch.stack(((d * r0 - b * r1) / det, (a * r1 - c * r0) / det), -1)
