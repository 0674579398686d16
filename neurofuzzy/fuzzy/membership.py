"""Membership-function families as modules (paper eq. 8, eq. 9, Sec. 6).

Each family holds ``L`` labels for each of ``d`` inputs and maps
``x: (*, d) -> mu: (*, d, L)``. Centres are free parameters; widths and
slopes are kept positive by a softplus of a raw parameter (never by clamping
``.data``), so gradient descent and in-place adaptation stay unconstrained.

Every family takes ``batch_shape``: its parameters then have shape
``(*batch_shape, d, L)`` and element ``b`` is controller ``b``
(inputs ``(B, ..., d)`` broadcast against them). ``validate=False`` skips the
input checks (shape, dtype, finiteness; the finiteness check syncs with the
host) in hot loops.

Every family also has ``log_forward(x) = log mu`` for log-domain firing: in
closed form where one exists (sigmoid, Gaussian, bells: no underflow), else the
log of the degrees with ``log 0 = -inf`` (triangular, trapezoidal, Pi, S, Z).

Init values broadcast to ``(d, L)``, or to ``(*batch_shape, d, L)`` to start
each batch element from its own labels (for example per-seed cluster centres).

Every family also declares what a compiled fast path needs to evaluate it,
``numba_spec()`` (a :class:`~neurofuzzy.fuzzy.fast_path.FastPathSpec`: a kind and its
parameter tensors, or the reason it cannot run there); :class:`LabelSet` declares its
families'. The numba engine's docstring lists the kinds it evaluates.

Shape symbols: ``B`` batch of controllers (or models), ``d`` rule inputs
(``2n`` in the controller), ``L`` labels.
"""
from __future__ import annotations

from typing import Optional, Sequence

import torch
from torch import nn

from .._checks import check_input
from ..errors import ConfigError
from . import functional as Fn
from .fast_path import FastPathSpec

__all__ = [
    "Sigmoid",
    "Gaussian",
    "GeneralizedBell",
    "PartitionBell",
    "Triangular",
    "Trapezoidal",
    "PiShaped",
    "SShaped",
    "ZShaped",
    "LabelSet",
    "paper_labels",
    "MEMBERSHIPS",
    "PAPER_LABEL_NAMES",
]

PAPER_LABEL_NAMES = ("NB", "NS", "PS", "PB")


def _inv_softplus(y: torch.Tensor) -> torch.Tensor:
    """``x`` with ``softplus(x) = y`` for ``y > 0`` (stable for large and small y)."""
    return y + torch.log(-torch.expm1(-y))


class _Family(nn.Module):
    """Common part of a membership family: sizes, init values, input checks.

    Init values (``(d, L)``) are non-persistent buffers: they follow ``.to()``
    and let ``reset_parameters()`` restore the constructor's state, but are not
    learned state and stay out of ``state_dict``.
    """

    def __init__(self, d: int, init: dict, batch_shape: Sequence[int], validate: bool,
                 device=None, dtype=None) -> None:
        super().__init__()
        if d < 1:
            raise ConfigError(f"d (number of rule inputs) must be >= 1, got {d}")
        fk = {"device": device, "dtype": dtype if dtype is not None else torch.get_default_dtype()}
        inits = {k: torch.as_tensor(v, **fk) for k, v in init.items()}
        L = max(t.shape[-1] if t.dim() else 1 for t in inits.values())
        self.d = d
        self.num_labels = L
        self.batch_shape = torch.Size(batch_shape)
        self.validate = validate
        self._shape = (*self.batch_shape, d, L)
        for k, v in inits.items():
            target = (d, L) if v.dim() <= 2 else self._shape
            try:
                v = torch.broadcast_to(v, target).clone()  # (d, L) or (*batch_shape, d, L)
            except RuntimeError:
                raise ConfigError(f"{k} must broadcast to (d, L) = ({d}, {L}) or (*batch_shape, d, L) = "
                                  f"{self._shape}, got {tuple(v.shape)}") from None
            self.register_buffer(f"_{k}0", v, persistent=False)

    def _param(self, **fk) -> nn.Parameter:
        return nn.Parameter(torch.empty(self._shape, **fk))

    def _check(self, x: torch.Tensor) -> None:
        if self.validate:
            check_input("x", x, (self.d,), "(*, d)")

    def _positive(self, name: str) -> None:
        if not bool((getattr(self, f"_{name}0") > 0).all()):
            raise ConfigError(f"{type(self).__name__} {name}s must be > 0 (kept positive by a softplus)")

    def log_forward(self, x: torch.Tensor) -> torch.Tensor:
        """``log mu``: ``(*, d) -> (*, d, L)``, ``-inf`` where a degree is exactly 0."""
        return Fn.safe_log(self(x))

    def extra_repr(self) -> str:
        return f"d={self.d}, num_labels={self.num_labels}, batch_shape={tuple(self.batch_shape)}"

    def numba_spec(self) -> FastPathSpec:
        """What the compiled fast path needs to evaluate these labels; by default none: a
        family with no kernel form refuses, naming itself."""
        return FastPathSpec.refuse(f"{type(self).__name__} labels have no kernel form on the numba fast path "
                                   f"(it evaluates Sigmoid and Gaussian labels)")


class Sigmoid(_Family):
    """Sigmoid labels ``mu(r) = 1 / (1 + exp(-s (r - c)))`` (Sec. 6: NB, PB).

    The signed slope is ``s = sign * softplus(raw_slope)``: the sign is a fixed
    buffer (a label opens to the left or right), the magnitude is learnable.

    Args:
        d: number of inputs.
        centres: ``c``, broadcastable to ``(d, L)``.
        slopes: signed ``s`` (non-zero), broadcastable to ``(d, L)``.

    Shape:
        x: ``(*, d)`` -> mu: ``(*, d, L)``; parameters ``(*batch_shape, d, L)``.

    Examples:
        >>> labels = neurofuzzy.Sigmoid(1, centres=[-1.0, 1.0], slopes=[-5.0, 5.0])  # NB and PB
        >>> mu = labels(torch.tensor([[-1.0], [0.0], [1.0]]))
        >>> mu.shape
        torch.Size([3, 1, 2])
        >>> [round(v, 3) for v in mu[:, 0, 1].tolist()]  # PB is 1/2 at its centre
        [0.0, 0.007, 0.5]
    """

    def __init__(self, d: int, centres, slopes, batch_shape: Sequence[int] = (), *,
                 validate: bool = True, device=None, dtype=None) -> None:
        super().__init__(d, {"centre": centres, "slope": slopes}, batch_shape, validate, device, dtype)
        if not bool((self._slope0 != 0).all()):
            raise ConfigError("Sigmoid slopes must be non-zero (their sign fixes the label's side)")
        fk = {"device": self._centre0.device, "dtype": self._centre0.dtype}
        self.register_buffer("sign", torch.sign(self._slope0))  # (d, L)
        self.centre = self._param(**fk)
        self.raw_slope = self._param(**fk)
        self.reset_parameters()

    def reset_parameters(self) -> None:
        with torch.no_grad():
            self.centre.copy_(self._centre0.expand(self._shape))
            self.raw_slope.copy_(_inv_softplus(self._slope0.abs()).expand(self._shape))

    @property
    def slope(self) -> torch.Tensor:
        """Signed slope ``s``: ``(*batch_shape, d, L)``."""
        return self.sign * nn.functional.softplus(self.raw_slope)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        self._check(x)
        return Fn.sigmoid_membership(x, self.centre, self.slope)

    def log_forward(self, x: torch.Tensor) -> torch.Tensor:
        self._check(x)
        return Fn.log_sigmoid_membership(x, self.centre, self.slope)

    def numba_spec(self) -> FastPathSpec:
        """Kind ``"sigmoid"``: ``centre`` and the signed ``slope``, ``(*batch_shape, d, L)``."""
        return FastPathSpec("sigmoid", arrays={"centre": self.centre, "slope": self.slope})


class Gaussian(_Family):
    """Gaussian labels ``mu(r) = exp(-((r - c)/σ)^2)`` (eq. 8 has ``σ = 1``).

    ``σ = softplus(raw_width)``.

    Shape:
        x: ``(*, d)`` -> mu: ``(*, d, L)``; parameters ``(*batch_shape, d, L)``.

    Examples:
        >>> labels = neurofuzzy.Gaussian(2, centres=[-0.6, 0.6], widths=1.0)
        >>> mu = labels(torch.zeros(4, 2))
        >>> mu.shape
        torch.Size([4, 2, 2])
        >>> round(mu[0, 0, 0].item(), 4)  # exp(-0.36)
        0.6977
    """

    def __init__(self, d: int, centres, widths=1.0, batch_shape: Sequence[int] = (), *,
                 validate: bool = True, device=None, dtype=None) -> None:
        super().__init__(d, {"centre": centres, "width": widths}, batch_shape, validate, device, dtype)
        fk = {"device": self._centre0.device, "dtype": self._centre0.dtype}
        self.centre = self._param(**fk)
        self.raw_width = self._param(**fk)
        self.reset_parameters()

    def reset_parameters(self) -> None:
        with torch.no_grad():
            self.centre.copy_(self._centre0.expand(self._shape))
            self.raw_width.copy_(_inv_softplus(self._width0).expand(self._shape))

    @property
    def width(self) -> torch.Tensor:
        """``σ``: ``(*batch_shape, d, L)``."""
        return nn.functional.softplus(self.raw_width)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        self._check(x)
        return Fn.gaussian_membership(x, self.centre, self.width)

    def log_forward(self, x: torch.Tensor) -> torch.Tensor:
        self._check(x)
        return Fn.log_gaussian_membership(x, self.centre, self.width)

    def numba_spec(self) -> FastPathSpec:
        """Kind ``"gaussian"``: ``centre`` and ``width`` σ, ``(*batch_shape, d, L)``."""
        return FastPathSpec("gaussian", arrays={"centre": self.centre, "width": self.width})


class GeneralizedBell(_Family):
    """Generalised bell ``mu(r) = 1 / (1 + |(r - c)/a|^(2b))``.

    ``a = softplus(raw_width)``, ``b = softplus(raw_shape)``.

    Shape:
        x: ``(*, d)`` -> mu: ``(*, d, L)``; parameters ``(*batch_shape, d, L)``.

    Examples:
        >>> labels = neurofuzzy.GeneralizedBell(1, centres=[0.0], widths=1.0, shapes=2.0)
        >>> mu = labels(torch.tensor([[0.0], [1.0], [2.0]]))
        >>> [round(v, 4) for v in mu.flatten().tolist()]  # 1 / (1 + |x|^4)
        [1.0, 0.5, 0.0588]
    """

    def __init__(self, d: int, centres, widths=1.0, shapes=1.0, batch_shape: Sequence[int] = (), *,
                 validate: bool = True, device=None, dtype=None) -> None:
        super().__init__(d, {"centre": centres, "width": widths, "shape": shapes},
                         batch_shape, validate, device, dtype)
        fk = {"device": self._centre0.device, "dtype": self._centre0.dtype}
        self.centre = self._param(**fk)
        self.raw_width = self._param(**fk)
        self.raw_shape = self._param(**fk)
        self.reset_parameters()

    def reset_parameters(self) -> None:
        with torch.no_grad():
            self.centre.copy_(self._centre0.expand(self._shape))
            self.raw_width.copy_(_inv_softplus(self._width0).expand(self._shape))
            self.raw_shape.copy_(_inv_softplus(self._shape0).expand(self._shape))

    @property
    def width(self) -> torch.Tensor:
        return nn.functional.softplus(self.raw_width)

    @property
    def shape(self) -> torch.Tensor:
        return nn.functional.softplus(self.raw_shape)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        self._check(x)
        return Fn.generalized_bell_membership(x, self.centre, self.width, self.shape)

    def log_forward(self, x: torch.Tensor) -> torch.Tensor:
        self._check(x)
        return Fn.log_generalized_bell_membership(x, self.centre, self.width, self.shape)


class PartitionBell(Gaussian):
    """Bell labels that form a partition of unity, eq. (9): ``Σ_l mu_l(r) = 1``.

    Normalised Gaussians over the labels (softmax of ``-((r - c_l)/σ_l)^2``),
    ``σ = softplus(raw_width)``; same parameters as :class:`Gaussian`. Meant
    for the error rules ``s = e``, whose Takagi–Sugeno output is then a convex
    combination of eq. (11)'s consequents.

    Shape:
        x: ``(*, d)`` -> mu: ``(*, d, L)``; parameters ``(*batch_shape, d, L)``.

    Examples:
        The labels sum to one at every input:

        >>> labels = neurofuzzy.PartitionBell(1, centres=[-1.0, 0.0, 1.0], widths=0.5)
        >>> mu = labels(torch.linspace(-2, 2, 5).unsqueeze(-1))
        >>> mu.shape
        torch.Size([5, 1, 3])
        >>> torch.allclose(mu.sum(-1), torch.ones(5, 1))
        True
    """

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        self._check(x)
        return Fn.partition_bell_membership(x, self.centre, self.width)

    def log_forward(self, x: torch.Tensor) -> torch.Tensor:
        self._check(x)
        return Fn.log_partition_bell_membership(x, self.centre, self.width)

    def numba_spec(self) -> FastPathSpec:
        """No kernel form: each degree is normalised over the family's labels (a softmax), which
        the kernel's per-label evaluation does not do."""
        return FastPathSpec.refuse("PartitionBell labels have no kernel form on the numba fast path "
                                   "(each degree is normalised over the family's labels)")


class _SpreadFamily(_Family):
    """A family with a free centre and positive spread parameters ``names`` (softplus)."""

    _spreads: tuple = ()

    def __init__(self, d: int, init: dict, batch_shape, validate, device, dtype) -> None:
        super().__init__(d, init, batch_shape, validate, device, dtype)
        fk = {"device": self._centre0.device, "dtype": self._centre0.dtype}
        for name in self._spreads:
            self._positive(name)
        self.centre = self._param(**fk)
        for name in self._spreads:
            setattr(self, f"raw_{name}", self._param(**fk))
        self.reset_parameters()

    def reset_parameters(self) -> None:
        with torch.no_grad():
            self.centre.copy_(self._centre0.expand(self._shape))
            for name in self._spreads:
                getattr(self, f"raw_{name}").copy_(_inv_softplus(getattr(self, f"_{name}0")).expand(self._shape))

    def _value(self, name: str) -> torch.Tensor:
        return nn.functional.softplus(getattr(self, f"raw_{name}"))


class Triangular(_SpreadFamily):
    """Triangular labels: apex 1 at ``c``, feet at ``c - s_l`` and ``c + s_r``.

    ``s_l = softplus(raw_left)``, ``s_r = softplus(raw_right)``; see
    :func:`neurofuzzy.fuzzy.functional.triangular_membership`.

    Shape:
        x: ``(*, d)`` -> mu: ``(*, d, L)``; parameters ``(*batch_shape, d, L)``.

    Examples:
        >>> labels = neurofuzzy.Triangular(1, centres=[0.0], left=1.0, right=2.0)
        >>> mu = labels(torch.tensor([[-0.5], [0.0], [1.0], [3.0]]))
        >>> [round(v, 3) for v in mu.flatten().tolist()]
        [0.5, 1.0, 0.5, 0.0]
    """

    _spreads = ("left", "right")

    def __init__(self, d: int, centres, left=1.0, right=None, batch_shape: Sequence[int] = (), *,
                 validate: bool = True, device=None, dtype=None) -> None:
        super().__init__(d, {"centre": centres, "left": left, "right": left if right is None else right},
                         batch_shape, validate, device, dtype)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        self._check(x)
        return Fn.triangular_membership(x, self.centre, self._value("left"), self._value("right"))


class Trapezoidal(_SpreadFamily):
    """Trapezoidal labels: 1 on ``[c - h, c + h]``, linear feet over ``s_l``, ``s_r``.

    ``h = softplus(raw_core)``; see :func:`neurofuzzy.fuzzy.functional.trapezoidal_membership`.

    Shape:
        x: ``(*, d)`` -> mu: ``(*, d, L)``; parameters ``(*batch_shape, d, L)``.

    Examples:
        >>> labels = neurofuzzy.Trapezoidal(1, centres=[0.0], core=0.5, left=1.0)
        >>> mu = labels(torch.tensor([[0.0], [0.5], [1.0], [2.0]]))
        >>> [round(v, 3) for v in mu.flatten().tolist()]  # flat top on [-0.5, 0.5], foot of width 1
        [1.0, 1.0, 0.5, 0.0]
    """

    _spreads = ("core", "left", "right")

    def __init__(self, d: int, centres, core=0.5, left=1.0, right=None, batch_shape: Sequence[int] = (), *,
                 validate: bool = True, device=None, dtype=None) -> None:
        super().__init__(d, {"centre": centres, "core": core, "left": left,
                             "right": left if right is None else right}, batch_shape, validate, device, dtype)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        self._check(x)
        return Fn.trapezoidal_membership(x, self.centre, self._value("core"), self._value("left"),
                                         self._value("right"))


class PiShaped(Trapezoidal):
    """Pi-shaped labels: the smooth (quadratic-spline) counterpart of :class:`Trapezoidal`.

    See :func:`neurofuzzy.fuzzy.functional.pi_membership`.

    Shape:
        x: ``(*, d)`` -> mu: ``(*, d, L)``; parameters ``(*batch_shape, d, L)``.

    Examples:
        >>> labels = neurofuzzy.PiShaped(1, centres=[0.0], core=0.5, left=1.0)
        >>> mu = labels(torch.tensor([[0.0], [1.0], [2.0]]))
        >>> [round(v, 3) for v in mu.flatten().tolist()]  # 1 on the core, 1/2 halfway down the foot
        [1.0, 0.5, 0.0]
    """

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        self._check(x)
        return Fn.pi_membership(x, self.centre, self._value("core"), self._value("left"), self._value("right"))


class SShaped(_SpreadFamily):
    """S-shaped labels: 0 below ``c - w``, ½ at ``c``, 1 above ``c + w``; ``w = softplus(raw_width)``.

    See :func:`neurofuzzy.fuzzy.functional.s_membership`.

    Shape:
        x: ``(*, d)`` -> mu: ``(*, d, L)``; parameters ``(*batch_shape, d, L)``.

    Examples:
        >>> labels = neurofuzzy.SShaped(1, centres=[0.0], widths=1.0)
        >>> mu = labels(torch.tensor([[-2.0], [0.0], [2.0]]))
        >>> [round(v, 3) for v in mu.flatten().tolist()]
        [0.0, 0.5, 1.0]
    """

    _spreads = ("width",)

    def __init__(self, d: int, centres, widths=1.0, batch_shape: Sequence[int] = (), *,
                 validate: bool = True, device=None, dtype=None) -> None:
        super().__init__(d, {"centre": centres, "width": widths}, batch_shape, validate, device, dtype)

    @property
    def width(self) -> torch.Tensor:
        return self._value("width")

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        self._check(x)
        return Fn.s_membership(x, self.centre, self.width)


class ZShaped(SShaped):
    """Z-shaped labels, the mirror image of :class:`SShaped` (1 below ``c - w``, 0 above ``c + w``).

    Shape:
        x: ``(*, d)`` -> mu: ``(*, d, L)``; parameters ``(*batch_shape, d, L)``.

    Examples:
        >>> labels = neurofuzzy.ZShaped(1, centres=[0.0], widths=1.0)
        >>> mu = labels(torch.tensor([[-2.0], [0.0], [2.0]]))
        >>> [round(v, 3) for v in mu.flatten().tolist()]
        [1.0, 0.5, 0.0]
    """

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        self._check(x)
        return Fn.z_membership(x, self.centre, self.width)


class LabelSet(nn.Module):
    """Several families concatenated along the label axis, then reordered.

    Args:
        families: membership modules with the same ``d`` and ``batch_shape``.
        order: a permutation of ``range(L)`` (``L`` = total labels): output label
            ``l`` is concatenated label ``order[l]``. Default: concatenation order.

    Shape:
        x: ``(*, d)`` -> mu: ``(*, d, L)``.

    Examples:
        A sigmoid at each end and two Gaussians between, reordered left to right:

        >>> ends = neurofuzzy.Sigmoid(1, centres=[-1.0, 1.0], slopes=[-5.0, 5.0])
        >>> middle = neurofuzzy.Gaussian(1, centres=[-0.3, 0.3])
        >>> labels = neurofuzzy.LabelSet([ends, middle], order=[0, 2, 3, 1])
        >>> labels.num_labels, labels(torch.zeros(7, 1)).shape
        (4, torch.Size([7, 1, 4]))
    """

    def __init__(self, families: Sequence[nn.Module], order: Optional[Sequence[int]] = None) -> None:
        super().__init__()
        if not families:
            raise ConfigError("LabelSet needs at least one family")
        ds = {f.d for f in families}
        bs = {tuple(f.batch_shape) for f in families}
        if len(ds) != 1 or len(bs) != 1:
            raise ConfigError(f"LabelSet families must share d and batch_shape, got d={ds}, batch_shape={bs}")
        self.families = nn.ModuleList(families)
        self.d = ds.pop()
        self.batch_shape = torch.Size(bs.pop())
        self.num_labels = sum(f.num_labels for f in families)
        order = list(range(self.num_labels)) if order is None else [int(i) for i in order]
        if sorted(order) != list(range(self.num_labels)):
            raise ConfigError(f"order must be a permutation of range({self.num_labels}), got {order}")
        self.register_buffer("order", torch.tensor(order, dtype=torch.long,
                                                   device=self.families[0]._centre0.device))

    def reset_parameters(self) -> None:
        for f in self.families:
            f.reset_parameters()

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        mu = torch.cat([f(x) for f in self.families], dim=-1)  # (*, d, L)
        return mu.index_select(-1, self.order)

    def log_forward(self, x: torch.Tensor) -> torch.Tensor:
        """``log mu`` of every family, same order. Shape: ``(*, d) -> (*, d, L)``."""
        lmu = torch.cat([f.log_forward(x) for f in self.families], dim=-1)  # (*, d, L)
        return lmu.index_select(-1, self.order)

    def extra_repr(self) -> str:
        return f"d={self.d}, num_labels={self.num_labels}, order={self.order.tolist()}"

    def numba_spec(self) -> FastPathSpec:
        """Kind ``"label_set"``: ``order`` (the output labels' permutation) and option
        ``families``, each family's own ``numba_spec()`` (``None`` for a module without one)."""
        specs = tuple(f.numba_spec() if hasattr(f, "numba_spec") else None for f in self.families)
        return FastPathSpec("label_set", arrays={"order": self.order},
                            options={"families": specs, "modules": tuple(self.families)})


def paper_labels(d: int, device=None, dtype=None, *, batch_shape: Sequence[int] = (),
                 validate: bool = True) -> LabelSet:
    """The four labels of Sec. 6 for each of ``d`` inputs, ordered NB, NS, PS, PB.

    ``NB(r) = 1/(1+exp(5(r+1)))``, ``NS(r) = exp(-(r+0.6)^2)``,
    ``PS(r) = exp(-(r-0.6)^2)``, ``PB(r) = 1/(1+exp(-5(r-1)))``. All centres,
    slopes and widths are learnable.

    Shape:
        x: ``(*, d)`` -> mu: ``(*, d, 4)``.

    Examples:
        >>> labels = neurofuzzy.paper_labels(4, batch_shape=(3,))  # 3 controllers, d = 2n = 4 inputs
        >>> mu = labels(torch.zeros(3, 4))
        >>> mu.shape
        torch.Size([3, 4, 4])
        >>> [round(v, 3) for v in mu[0, 0].tolist()]  # NB, NS, PS, PB at r = 0
        [0.007, 0.698, 0.698, 0.007]
    """
    kw = {"batch_shape": batch_shape, "validate": validate, "device": device, "dtype": dtype}
    sig = Sigmoid(d, centres=[-1.0, 1.0], slopes=[-5.0, 5.0], **kw)  # NB, PB
    gau = Gaussian(d, centres=[-0.6, 0.6], widths=1.0, **kw)  # NS, PS
    return LabelSet([sig, gau], order=[0, 2, 3, 1])


MEMBERSHIPS = {
    "sigmoid": Sigmoid,
    "gaussian": Gaussian,
    "generalized_bell": GeneralizedBell,
    "partition_bell": PartitionBell,
    "triangular": Triangular,
    "trapezoidal": Trapezoidal,
    "pi": PiShaped,
    "s": SShaped,
    "z": ZShaped,
}
