"""The one-object TSK / ANFIS model: antecedent + consequent, with input/output scaling.

``y = y_scale · TSK((x - x_offset) / x_scale) + y_offset``: the labels live on the
standardised inputs ``z`` (so one set of defaults suits any data), the model
maps original units to original units. :func:`tsk_from_data` builds one from
data (labels by :mod:`neurofuzzy.fuzzy.tsk.init`), :class:`TSKConfig` describes it
(what :mod:`neurofuzzy.fuzzy.tsk.io` saves next to the weights).

``batch_shape=(B,)`` holds ``B`` independent models (own labels, own
consequents), evaluated in one call: ``x: (N, d)`` (shared inputs) or
``(N, *batch_shape, d)`` gives ``y: (N, *batch_shape, o)``.

Input types (the dtype rule): a ``torch.Tensor`` is used as it is; anything else
(a NumPy array, a list) is converted once, by :meth:`TSK.as_tensor`, to the
model's dtype and device, whatever its own dtype. :func:`tsk_from_data` keeps a
float32 or float64 input's dtype (NumPy or torch) and makes any other NumPy
input float64. :meth:`TSK.predict` answers a NumPy array for non-tensor input.

Shape symbols: ``N`` samples, ``d`` inputs, ``L`` labels, ``R`` rules, ``o`` outputs, ``B`` models.
"""
from __future__ import annotations

import dataclasses
from typing import Optional, Sequence

import torch
from torch import nn

from ..._checks import check_trailing
from ...errors import ConfigError
from .. import membership as M
from .antecedent import FIRING_DOMAINS, Antecedent, Firing
from .consequents import Consequent
from .init import cluster_labels, grid_labels, make_family
from .rules import RULE_BASES, ClusterRules, GridRules, RuleList

__all__ = ["TSKConfig", "TSK", "tsk_from_data", "build_tsk", "consequents_in_original_units"]

_DTYPES = {"float32": torch.float32, "float64": torch.float64}


@dataclasses.dataclass
class TSKConfig:
    """Everything that fixes a TSK model's structure (its parameters are in ``state_dict``).

    Examples:
        >>> config = neurofuzzy.TSKConfig(d=2, num_labels=3)
        >>> config.rules, config.torch_dtype
        ('grid', torch.float64)
        >>> neurofuzzy.TSKConfig.from_dict(config.to_dict()) == config
        True
    """

    d: int
    """Inputs."""
    o: int = 1
    """Outputs."""
    rules: str = "grid"
    """Rule base: ``"grid"`` (``L**d`` rules), ``"cluster"`` (one per cluster) or ``"list"``."""
    num_labels: int = 2
    """Labels per input (``grid``, ``list``); the rule count for ``cluster``."""
    rule_table: Optional[list] = None
    """``(R, d)`` label indices for ``rules="list"`` (``-1``: input absent)."""
    membership: str = "gaussian"
    """Membership family (:data:`neurofuzzy.fuzzy.membership.MEMBERSHIPS` key)."""
    tnorm: str = "product"
    """``"product"``, ``"min"`` or ``"geometric"`` (HTSK)."""
    firing: str = "auto"
    """``"linear"``, ``"log"`` or ``"auto"`` (:mod:`neurofuzzy.fuzzy.tsk.antecedent`)."""
    order: int = 1
    """Consequent order: 0 (constants) or 1 (linear in the inputs)."""
    spread: bool = False
    """Add eq. (12)'s spread-credit term to the consequents."""
    batch_shape: tuple = ()
    """Independent models held at once."""
    dtype: str = "float64"
    """``"float32"`` or ``"float64"``."""

    def __post_init__(self) -> None:
        if self.d < 1 or self.o < 1 or self.num_labels < 1:
            raise ConfigError(f"d, o, num_labels must be >= 1, got {self.d}, {self.o}, {self.num_labels}")
        if self.rules not in RULE_BASES:
            raise ConfigError(f"rules must be one of {sorted(RULE_BASES)}, got {self.rules!r}")
        if (self.rules == "list") != (self.rule_table is not None):
            raise ConfigError("rule_table is required with rules='list' and allowed only there")
        if self.firing not in FIRING_DOMAINS:
            raise ConfigError(f"firing must be one of {FIRING_DOMAINS}, got {self.firing!r}")
        if self.dtype not in _DTYPES:
            raise ConfigError(f"dtype must be one of {sorted(_DTYPES)}, got {self.dtype!r}")
        self.batch_shape = tuple(int(b) for b in self.batch_shape)

    @property
    def torch_dtype(self) -> torch.dtype:
        return _DTYPES[self.dtype]

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, data: dict) -> "TSKConfig":
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = set(data) - names
        if unknown:
            raise ConfigError(f"unknown TSKConfig keys {sorted(unknown)}; allowed: {sorted(names)}")
        return cls(**data)


class TSK(nn.Module):
    """A TSK fuzzy model (ANFIS with first-order consequents): ``y = Σ_j ĝ_j(z) c_j(z)``.

    Args:
        antecedent: :class:`~neurofuzzy.fuzzy.tsk.Antecedent` (memberships, rule base, t-norm, firing).
        consequent: :class:`~neurofuzzy.fuzzy.tsk.Consequent` with the same rule count.
        x_offset, x_scale: ``(d,)`` input standardisation (buffers; default 0, 1).
        y_offset, y_scale: ``(o,)`` output scaling (buffers; default 0, 1).
        config: the :class:`TSKConfig` it was built from, kept for saving.

    Shape:
        x: ``(N, d)`` or ``(N, *batch_shape, d)`` -> y: ``(N, *batch_shape, o)``.

    Examples:
        Two Gaussian labels with constant consequents -1 and +1 give ``y = tanh(2x)``:

        >>> labels = neurofuzzy.Gaussian(1, centres=[-1.0, 1.0], dtype=torch.float64)
        >>> antecedent = neurofuzzy.Antecedent(labels)
        >>> consequent = neurofuzzy.Consequent(1, 1, antecedent.num_rules, order=0, dtype=torch.float64)
        >>> with torch.no_grad():
        ...     _ = consequent.theta.copy_(torch.tensor([[-1.0, 1.0]]))
        >>> model = neurofuzzy.TSK(antecedent, consequent)
        >>> x = torch.tensor([[-0.5], [0.0], [0.25]], dtype=torch.float64)
        >>> y = model(x)
        >>> y.shape, torch.allclose(y, torch.tanh(2 * x))
        (torch.Size([3, 1]), True)
    """

    def __init__(self, antecedent: Antecedent, consequent: Consequent, *, x_offset=None, x_scale=None,
                 y_offset=None, y_scale=None, config: Optional[TSKConfig] = None) -> None:
        super().__init__()
        if antecedent.num_rules != consequent.num_rules:
            raise ConfigError(f"antecedent has {antecedent.num_rules} rules, consequent {consequent.num_rules}")
        self.antecedent, self.consequent, self.config = antecedent, consequent, config
        self.d, self.o = consequent.d, consequent.o
        self.batch_shape = consequent.batch_shape
        fk = {"dtype": consequent.theta.dtype, "device": consequent.theta.device}

        def buf(v, default, size):
            t = torch.full((size,), default, **fk) if v is None else torch.as_tensor(v, **fk)
            return torch.broadcast_to(t, (size,)).clone()

        self.register_buffer("x_offset", buf(x_offset, 0.0, self.d))
        self.register_buffer("x_scale", buf(x_scale, 1.0, self.d))
        self.register_buffer("y_offset", buf(y_offset, 0.0, self.o))
        self.register_buffer("y_scale", buf(y_scale, 1.0, self.o))

    @property
    def num_rules(self) -> int:
        return self.antecedent.num_rules

    def as_tensor(self, x) -> torch.Tensor:
        """``x`` as a tensor: a tensor unchanged; a NumPy array or list converted once to the model's dtype/device."""
        if isinstance(x, torch.Tensor):
            return x
        try:
            return torch.as_tensor(x, dtype=self.x_offset.dtype, device=self.x_offset.device)
        except (TypeError, ValueError, RuntimeError) as exc:
            raise ConfigError(f"TSK input must be a tensor or an array of numbers, got {type(x).__name__}: "
                              f"{exc}") from None

    @torch.no_grad()
    def predict(self, x):
        """The outputs without gradient tracking: a tensor for a tensor, a NumPy array for anything else.

        Shape: ``(N, d)`` or ``(N, *batch_shape, d)`` -> ``(N, *batch_shape, o)``.
        """
        y = self(x)
        return y if isinstance(x, torch.Tensor) else y.cpu().numpy()

    def premise_parameters(self) -> list:
        """The membership parameters (what hybrid learning trains by gradient)."""
        return list(self.antecedent.parameters())

    def standardize(self, x: torch.Tensor) -> torch.Tensor:
        """``z = (x - x_offset) / x_scale``, batch dims inserted. Shape: ``(N, [*batch,] d) -> (N, *batch, d)``."""
        x = self.as_tensor(x)
        check_trailing("x", x, (self.d,), "(N, d) or (N, *batch_shape, d)")
        if x.dim() == 2 and len(self.batch_shape):
            x = x.reshape(x.shape[0], *(1,) * len(self.batch_shape), self.d)
        return (x - self.x_offset) / self.x_scale

    def fire(self, x: torch.Tensor) -> Firing:
        """Firing of the standardised ``x`` with diagnostics. ``g: (N, *batch, R)``."""
        return self.antecedent.fire(self.standardize(x))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        z = self.standardize(x)  # (N, *batch or 1s, d)
        y = self.consequent(self.antecedent(z), z)  # (N, *batch, o)
        return y * self.y_scale + self.y_offset

    def regressor(self, x: torch.Tensor) -> tuple[torch.Tensor, Firing]:
        """Design matrix of the (scaled) output, linear in the consequents, and the firing.

        Shape: ``(N, *batch, P)`` (shared ``x`` broadcast over the batch).
        """
        z = self.standardize(x)
        f = self.antecedent.fire(z)
        phi = self.consequent.regressor(f.g, z.expand(*f.g.shape[:-1], self.d))
        return phi, f


def consequents_in_original_units(model: "TSK") -> torch.Tensor:
    """Rule coefficients on the original inputs and outputs, the standardisation folded in.

    With ``z = (x - x_offset) / x_scale`` and ``y = y_offset + y_scale · u``, a rule's
    ``u = Σ_k θ_k z_k + θ_0`` is ``y = Σ_k a_k x_k + a_0`` with ``a_k = y_scale θ_k / x_scale_k``
    and ``a_0 = y_scale (θ_0 - Σ_k θ_k x_offset_k / x_scale_k) + y_offset`` (zero-order:
    ``a_k = 0``). Shape: ``-> (*batch_shape, o, R, d + 1)``, the last entry the constant.
    """
    th = model.consequent.theta.detach()
    xo, xs, yo, ys = (b.detach() for b in (model.x_offset, model.x_scale, model.y_offset, model.y_scale))
    if model.consequent.order == 0:
        th = torch.cat([torch.zeros(*th.shape, model.d, dtype=th.dtype, device=th.device), th.unsqueeze(-1)], -1)
    a = th[..., :-1] / xs  # (*batch, o, R, d)
    const = th[..., -1] - (a * xo).sum(-1)
    return torch.cat([a * ys[:, None, None], (const * ys[:, None] + yo[:, None]).unsqueeze(-1)], -1)


def build_tsk(config: TSKConfig, centres: Optional[torch.Tensor] = None, s: Optional[torch.Tensor] = None, *,
              device=None, max_bytes: Optional[int] = None, **scaling) -> TSK:
    """A :class:`TSK` with the structure of ``config``; labels from ``centres``, ``s`` (:mod:`.init`).

    Without ``centres`` the labels are placeholders (evenly spaced on ``[-1, 1]``),
    to be overwritten by ``load_state_dict``; only then may ``config.membership`` be
    ``"sigmoid"`` (labels from a FIS file or a saved model: a sigmoid has no
    initialisation from data, :data:`~neurofuzzy.fuzzy.tsk.init.DATA_FAMILIES`; the
    placeholders open to the right and the ``sign`` buffer comes with the state).

    Shape:
        centres, s: ``(d, L)`` or ``(*batch_shape, d, L)`` (``L = R`` for cluster rules).
    """
    c = config
    dtype = c.torch_dtype
    placeholders = centres is None
    if placeholders:
        t = torch.linspace(-1.0, 1.0, c.num_labels, dtype=dtype) if c.num_labels > 1 else torch.zeros(1, dtype=dtype)
        centres = t.expand(c.d, c.num_labels)
        s = torch.ones_like(centres)
    if c.membership == "sigmoid" and placeholders:  # labels set afterwards (load_fis, load_model)
        fam = M.Sigmoid(c.d, centres.to(dtype), torch.ones_like(centres, dtype=dtype), batch_shape=c.batch_shape,
                        dtype=dtype, device=device)
    else:
        fam = make_family(c.membership, c.d, centres.to(dtype), s.to(dtype), batch_shape=c.batch_shape,
                          dtype=dtype, device=device)
    rules = {"grid": GridRules, "cluster": ClusterRules}.get(c.rules)
    rules = RuleList(c.rule_table) if rules is None else rules()
    ante = Antecedent(fam, rules, tnorm=c.tnorm, firing=c.firing, max_bytes=max_bytes)
    cons = Consequent(c.d, c.o, ante.num_rules, c.order, c.spread, c.batch_shape, device=device, dtype=dtype,
                      max_bytes=max_bytes)
    return TSK(ante, cons, config=c, **scaling)


def tsk_from_data(x: torch.Tensor, y: torch.Tensor, *, rules: str = "grid", num_labels: int = 2,
                  num_rules: Optional[int] = None, rule_table=None, membership: str = "gaussian",
                  tnorm: str = "product", firing: str = "auto", order: int = 1, spread: bool = False,
                  batch_shape: Sequence[int] = (), cluster: str = "kmeans", seed: int = 0,
                  standardize: bool = True, standardize_targets: bool = True,
                  max_bytes: Optional[int] = None) -> TSK:
    """A TSK model initialised from data ``x``, ``y`` (consequents 0: train it next).

    ``rules="cluster"`` makes ``num_rules`` rules from ``cluster`` (``"kmeans"`` or
    ``"fcm"``) seeded with ``seed``; each of the ``batch_shape`` models gets its
    own draw. The grid and rule lists use ``num_labels`` evenly spaced labels.
    ``standardize`` scales inputs and (unless ``standardize_targets=False``, as for
    class logits) outputs to zero mean and unit deviation.
    The dtype is ``x``'s (module docstring: NumPy input other than float32 becomes float64).

    Shape:
        x: ``(N, d)``; y: ``(N,)`` or ``(N, o)``.

    Examples:
        >>> g = torch.Generator().manual_seed(0)
        >>> x = torch.rand(200, 2, generator=g, dtype=torch.float64) * 2 - 1
        >>> y = torch.sin(2 * x[:, 0]) * x[:, 1]
        >>> model = neurofuzzy.tsk_from_data(x, y, num_labels=3)  # a grid of 3 x 3 rules
        >>> model.num_rules, model(x).shape
        (9, torch.Size([200, 1]))
    """
    if not isinstance(x, torch.Tensor):
        x = torch.as_tensor(x)
        x = x if x.dtype in _DTYPES.values() else x.to(torch.float64)
    y = torch.as_tensor(y, dtype=x.dtype, device=x.device)
    if x.dim() != 2 or not x.is_floating_point() or x.dtype not in _DTYPES.values():
        raise ConfigError(f"x must be a float32/float64 (N, d) tensor, got {tuple(x.shape)} {x.dtype}")
    y2 = y.reshape(y.shape[0], -1)
    if y2.shape[0] != x.shape[0]:
        raise ConfigError(f"x and y must have the same number of samples, got {x.shape[0]} and {y2.shape[0]}")
    dtype_name = {v: k for k, v in _DTYPES.items()}[x.dtype]
    tiny = torch.finfo(x.dtype).eps
    xo, xs = (x.mean(0), x.std(0).clamp_min(tiny)) if standardize and x.shape[0] > 1 else (None, None)
    scale_y = standardize and standardize_targets and x.shape[0] > 1
    yo, ys = (y2.mean(0), y2.std(0).clamp_min(tiny)) if scale_y else (None, None)
    z = x if xo is None else (x - xo) / xs
    if rules == "cluster":
        if num_rules is None:
            raise ConfigError("rules='cluster' needs num_rules")
        centres, s = cluster_labels(z, num_rules, batch_shape=batch_shape, method=cluster, seed=seed)
        num_labels = num_rules
    else:
        centres, s = grid_labels(z, num_labels)
    config = TSKConfig(d=x.shape[1], o=y2.shape[1], rules=rules, num_labels=num_labels, rule_table=rule_table,
                       membership=membership, tnorm=tnorm, firing=firing, order=order, spread=spread,
                       batch_shape=tuple(batch_shape), dtype=dtype_name)
    return build_tsk(config, centres, s, device=x.device, max_bytes=max_bytes, x_offset=xo, x_scale=xs,
                     y_offset=yo, y_scale=ys)
