"""Training a TSK model: Adam on every parameter, or Jang's hybrid learning.

Hybrid learning (Jang 1993): each epoch, the forward pass fixes the premises
and solves the consequents by least squares (the output is linear in them,
:meth:`TSK.regressor`); the backward pass then takes one gradient step on the
premises (the membership parameters) with the consequents fixed. One more
least-squares solve follows the last epoch. The premise step is either

- ``premise="adam"`` (default): an Adam step of size ``lr``; or
- ``premise="jang"``: Jang's steepest descent ``Δα = -k ∇E / |∇E|`` (a step of
  length ``k`` in parameter space, ``k = lr`` at the start), with his step-size
  heuristic on the epoch's training error ``E``: ``k`` grows by 10 % when the
  last four changes of ``E`` were all decreases, and shrinks by 10 % when they
  alternated (up, down, up, down or the reverse). The window slides: while
  ``E`` keeps falling, ``k`` grows every epoch. Each model of a batch has its
  own ``k`` and its own gradient norm.

Both methods train the ``batch_shape`` independent models of one
:class:`~neurofuzzy.fuzzy.tsk.TSK` in one program: the loss is the sum of the
models' mean squared errors, so each model gets its own gradient (Adam's
moments are elementwise) and its own least-squares solve. The models are
processed in groups of ``models_per_chunk`` (default :func:`models_per_chunk`:
as many as keep the widest per-group tensor near :data:`CHUNK_BYTES`), so a
large batch runs at cache speed instead of streaming ``(N, B, ·)`` tensors
through memory; the result does not depend on the grouping.

Every epoch records each model's training RMSE, optionally a validation RMSE,
the wall time so far and the number of samples that fire no rule (the
:class:`~neurofuzzy.fuzzy.tsk.guards.ZeroFiringWarning` is raised once at the end if
any did).

Shape symbols: ``N`` samples, ``d`` inputs, ``L`` labels, ``R`` rules, ``o``
outputs, ``P`` consequent coefficients per output, ``B`` models (``batch_shape``
flattened).
"""
from __future__ import annotations

import dataclasses
import math
import operator
import time
from typing import Callable, Iterator, Optional

import torch
from torch import nn
from torch.func import functional_call

from ...errors import ConfigError
from .guards import check_pass_memory, warn_overparameterized, warn_zero_firing
from .model import TSK
from .ridge import gcv_solve

__all__ = ["CHUNK_BYTES", "History", "LOSSES", "PREMISE_STEPS", "check_batch_size", "check_ridge",
           "check_training_memory", "fit_adam", "fit_hybrid", "jang_step_factor", "least_squares_",
           "models_per_chunk", "rmse", "scaled_targets"]

#: Target size of the widest tensor of one group of models: 2 MiB, the L2 cache of one core of
#: the 2-core development VM. One Friedman model (d = 10, 20 cluster rules, N = 1000, float64)
#: already fills it (groups of 1; one group of 64 ran at half the speed of 64 single fits),
#: Mackey-Glass models (d = 4, 16 rules, N = 500) go 6 to a group (``benchmarks/tsk_benchmark.py``).
CHUNK_BYTES = 2 * 2 ** 20

PREMISE_STEPS = ("adam", "jang")


@dataclasses.dataclass
class History:
    """Per-epoch record of a fit (tensors ``(epochs, *batch_shape)``; ``step_size`` only with ``premise="jang"``)."""

    train_rmse: list = dataclasses.field(default_factory=list)
    val_rmse: list = dataclasses.field(default_factory=list)
    train_loss: list = dataclasses.field(default_factory=list)
    """Training loss of a ``loss="cross_entropy"`` fit (which records no RMSE)."""
    val_loss: list = dataclasses.field(default_factory=list)
    wall_s: list = dataclasses.field(default_factory=list)
    no_rule_samples: list = dataclasses.field(default_factory=list)
    step_size: list = dataclasses.field(default_factory=list)

    def stacked(self, name: str) -> torch.Tensor:
        return torch.stack([torch.as_tensor(v) for v in getattr(self, name)])


def _inputs(model: TSK, *arrays):
    """Each of ``arrays`` as a tensor (:meth:`TSK.as_tensor`: NumPy converted once); None stays None."""
    return tuple(None if a is None else model.as_tensor(a) for a in arrays)


def _targets(model: TSK, x: torch.Tensor, y: torch.Tensor) -> torch.Tensor:
    """``y`` as ``(N, *batch, o)`` (broadcast over the models)."""
    y = y.reshape(y.shape[0], *y.shape[1:]) if y.dim() > 1 else y.unsqueeze(-1)
    if y.dim() == 2 and len(model.batch_shape):
        y = y.reshape(y.shape[0], *(1,) * len(model.batch_shape), y.shape[-1])
    if y.shape[0] != x.shape[0] or y.shape[-1] != model.o:
        raise ConfigError(f"y must have shape (N, o) = ({x.shape[0]}, {model.o}) or (N, *batch_shape, o), "
                          f"got {tuple(y.shape)}")
    return y.to(model.consequent.theta.dtype)


def _widest_row(model: TSK, regressor: bool = True) -> int:
    """``w``, the widest per-sample row of one pass: the label degrees ``d L``, the rules' own
    degrees ``d R`` (cluster rules and rule lists), the rule outputs ``o R`` and (with
    ``regressor``) the regressor ``P``."""
    a, c = model.antecedent, model.consequent
    d, L, R = a.membership.d, a.membership.num_labels, model.num_rules
    return max(d * L, R * (1 if a.rules.kind == "grid" else d), c.o * R, c.num_coefficients if regressor else 0)


def models_per_chunk(model: TSK, n_samples: int) -> int:
    """Models per group: the widest per-model tensor of one pass, ``N × w`` numbers
    (:func:`_widest_row`), times the group size stays near :data:`CHUNK_BYTES` (at least 1,
    at most the batch).
    """
    B = math.prod(model.batch_shape)
    per_model = max(1, n_samples * _widest_row(model) * model.consequent.theta.dtype.itemsize)
    return int(min(max(B, 1), max(1, CHUNK_BYTES // per_model)))


_FEWER_RULES = "use one rule per cluster (rules='cluster', n_rules / num_rules) or fewer labels per input"


def check_training_memory(model: TSK, n_samples: int, models: int, *, least_squares: bool,
                          max_bytes: Optional[int] = None) -> int:
    """Refuse, before anything is allocated, a pass whose widest tensors exceed the limit.

    The tensors of one group of ``models`` models on ``n_samples`` samples: the
    firing and rule outputs (``N × w``, :func:`_widest_row` without ``P``), and with
    ``least_squares`` the design matrix ``Φ`` (``N × P``) and the normal equations
    ``ΦᵀΦ`` (``P × P``) of hybrid learning. The limit is ``max_bytes``, else the
    model's (``tsk_from_data(..., max_bytes=)``), else
    :data:`~neurofuzzy.fuzzy.tsk.guards.DEFAULT_MAX_BYTES`. Returns the largest size.
    Raises :class:`~neurofuzzy.errors.RuleBaseTooLargeError` with the sizes and the ways out.
    """
    item, N, R = model.consequent.theta.dtype.itemsize, int(n_samples), model.num_rules
    P, w = model.consequent.num_coefficients, _widest_row(model, regressor=False)
    group = f"{models} model{'s' if models > 1 else ''} per group"
    sizes = {f"firing and rule outputs ({N} samples × {w}, {group})": N * w * item * models}
    advice = _FEWER_RULES.capitalize()
    if least_squares:
        sizes[f"least-squares design matrix Φ ({N} × {P}, {group})"] = N * P * item * models
        sizes[f"normal equations ΦᵀΦ ({P} × {P}, {group})"] = P * P * item * models
        advice += ", or train by gradient alone (method='adam', fit_adam: no least squares)"
    limit = model.antecedent.max_bytes if max_bytes is None else max_bytes
    return check_pass_memory(sizes, R, what="hybrid learning" if least_squares else "training",
                             advice=advice, max_bytes=limit)


def _warn_size(model: TSK, n_samples: int) -> None:
    """:func:`~neurofuzzy.fuzzy.tsk.guards.warn_overparameterized` with one model's parameter count."""
    per = max(1, math.prod(model.batch_shape))
    warn_overparameterized(sum(p.numel() for p in model.parameters()) // per, n_samples, model.num_rules,
                           stacklevel=4)


def check_batch_size(batch_size, n_samples: int) -> int:
    """``batch_size`` as an int (None: ``n_samples``), refused unless a positive integer."""
    if batch_size is None:
        return n_samples
    try:
        bs = operator.index(batch_size)
    except TypeError:
        bs = 0
    if isinstance(batch_size, bool) or bs < 1:
        raise ConfigError(f"batch_size must be a positive integer or None (the full batch), got {batch_size!r}")
    return bs


def check_ridge(ridge):
    """``ridge`` as a float, refused unless finite and ``>= 0``; or ``"gcv"`` (:mod:`.ridge`)."""
    if ridge == "gcv":
        return ridge
    try:
        r = float(ridge)
    except (TypeError, ValueError):
        raise ConfigError(f"ridge must be a finite number >= 0 or 'gcv', got {ridge!r}") from None
    if not math.isfinite(r) or r < 0:
        raise ConfigError(f"ridge must be a finite number >= 0 (the least-squares penalty) or 'gcv', got {ridge!r}")
    return r


class _Method(nn.Module):
    """``model.<name>(*args)`` as a forward, so :func:`torch.func.functional_call` can reach it."""

    def __init__(self, model: TSK, name: str) -> None:
        super().__init__()
        self.model, self.name = model, name

    def forward(self, *args):
        return getattr(self.model, self.name)(*args)


class _Groups:
    """The models of a batch in groups: the group's slice of every parameter, input and target.

    ``batch_shape = ()`` is one group, the model itself. Otherwise the batch dims
    are flattened to ``B``; group ``[s, s + c)`` evaluates the model with its
    parameters' rows ``s .. s + c`` (views, so gradients reach the full leaves).
    """

    def __init__(self, model: TSK, x: torch.Tensor, chunk: Optional[int]) -> None:
        self.model, self.nb = model, len(model.batch_shape)
        self.B = math.prod(model.batch_shape) if self.nb else 1
        self.c = self.B if not self.nb else (models_per_chunk(model, x.shape[0]) if chunk is None else int(chunk))
        if self.c < 1:
            raise ConfigError(f"models_per_chunk must be >= 1, got {chunk}")
        self.c = min(self.c, self.B)
        self.params = dict(model.named_parameters())
        for k, v in self.params.items():
            if self.nb and tuple(v.shape[:self.nb]) != tuple(model.batch_shape):
                raise ConfigError(f"parameter {k} of shape {tuple(v.shape)} lacks the batch dims "
                                  f"{tuple(model.batch_shape)}")

    def __iter__(self) -> Iterator[tuple[int, int]]:
        return iter([(s, min(s + self.c, self.B)) for s in range(0, self.B, self.c)])

    @property
    def whole(self) -> bool:
        return self.c >= self.B

    def _slice(self, t: torch.Tensor, s: int, e: int, dim: int) -> torch.Tensor:
        return t.flatten(dim, dim + self.nb - 1).narrow(dim, s, e - s)

    def data(self, x: torch.Tensor, yt: torch.Tensor, s: int, e: int):
        """The group's inputs (shared ``(N, d)`` stay shared) and targets ``(N, c, o)``."""
        if self.whole:
            return x, yt
        xs = x if x.dim() == 2 else self._slice(x, s, e, 1)
        return xs, self._slice(yt.expand(yt.shape[0], *self.model.batch_shape, yt.shape[-1]), s, e, 1)

    def call(self, name: str, x: torch.Tensor, s: int, e: int):
        """``model.<name>(x)`` for the group's models; batch dims of the result flattened to ``c``."""
        if self.whole:
            return getattr(self.model, name)(x)
        sub = {f"model.{k}": self._slice(v, s, e, 0) for k, v in self.params.items()}
        out = functional_call(_Method(self.model, name), sub, (x,))
        if name == "regressor":
            phi, f = out
            return phi.reshape(phi.shape[0], e - s, phi.shape[-1]), f
        return out.reshape(out.shape[0], e - s, out.shape[-1])

    def join(self, parts: list) -> torch.Tensor:
        """Per-group results ``(c, ...)`` -> ``(*batch_shape, ...)``."""
        if self.whole:
            return parts[0]
        t = torch.cat(parts, 0)
        return t.reshape(*self.model.batch_shape, *t.shape[1:])


def _mse(out: torch.Tensor, yt: torch.Tensor) -> torch.Tensor:
    """Mean squared error of each model. Shape: ``(N, *b, o), (N, *b, o) -> (*b,)``."""
    return (out - yt).square().mean(-1).mean(0)


def _cross_entropy(out: torch.Tensor, yt: torch.Tensor) -> torch.Tensor:
    """Cross-entropy of each model's logits, ``-(1/N) Σ_n Σ_k t_nk log softmax(out_n)_k``.

    ``t`` is the one-hot class row times the sample's class weight (so the weights
    scale each sample's term; they are not renormalised).
    Shape: ``(N, *b, K), (N, *b, K) -> (*b,)``.
    """
    return -(yt * torch.log_softmax(out, -1)).sum(-1).mean(0)


#: The losses of :func:`fit_adam`.
LOSSES = {"mse": _mse, "cross_entropy": _cross_entropy}


def _grouped_loss(groups: _Groups, x: torch.Tensor, yt: torch.Tensor, backward: bool, loss=_mse) -> torch.Tensor:
    """Each model's loss (default MSE) ``(*batch_shape,)``, detached; with ``backward`` its gradient accumulated."""
    parts = []
    for s, e in groups:
        xs, ys = groups.data(x, yt, s, e)
        err = loss(groups.call("forward", xs, s, e), ys)
        if backward:
            err.sum().backward()
        parts.append(err.detach())
    return groups.join(parts)


def rmse(model: TSK, x: torch.Tensor, y: torch.Tensor, *, models_per_chunk: Optional[int] = None) -> torch.Tensor:
    """Root mean squared error of each model. Shape: ``-> (*batch_shape,)``."""
    x, y = _inputs(model, x, y)
    with torch.no_grad():
        return _grouped_loss(_Groups(model, x, models_per_chunk), x, _targets(model, x, y), False).sqrt()


def _solve(A: torch.Tensor, Y: torch.Tensor, ridge) -> torch.Tensor:
    """``argmin |A c - Y|² + ridge |c|²`` (``ridge="gcv"``: :func:`.ridge.gcv_solve`).

    Shape: ``A (*, N, P), Y (*, N, o) -> (*, P, o)``.
    """
    if ridge == "gcv":
        return gcv_solve(A, Y)[0]
    P = A.shape[-1]
    eye = torch.eye(P, dtype=A.dtype, device=A.device)
    At = A.mT
    G = At @ A + ridge * eye  # (*, P, P)
    L, info = torch.linalg.cholesky_ex(G)
    if bool((info == 0).all()):
        coef = torch.cholesky_solve(At @ Y, L)  # (*, P, o)
        for _ in range(2):  # refinement with the residual of the original system (semi-normal equations)
            coef = coef + torch.cholesky_solve(At @ (Y - A @ coef) - ridge * coef, L)
        return coef
    # rank-deficient without ridge: LAPACK's least squares on the augmented system
    Aa = torch.cat([A, (ridge ** 0.5 * eye).expand(*A.shape[:-2], P, P)], -2)
    Ya = torch.cat([Y, torch.zeros(*Y.shape[:-2], P, Y.shape[-1], dtype=Y.dtype, device=Y.device)], -2)
    return torch.linalg.lstsq(Aa, Ya, driver="gelsd" if A.device.type == "cpu" else None).solution


def _lsq_group(model: TSK, groups: "_Groups", x, yts, s: int, e: int, ridge: float):
    """One group's least squares: ``(φ, coef, f, targets)``, ``φ`` with its graph if grad is enabled.

    Shape: φ ``(N, *b, P)``, coef ``(*b, P, o)``, targets ``(N, *b, o)`` (``*b``: the group's models).
    """
    xs, ys = groups.data(x, yts, s, e)
    phi, f = groups.call("regressor", xs, s, e)  # (N, *b, P)
    A = phi.detach().movedim(0, -2).contiguous()  # (*b, N, P)
    Y = ys.expand(*phi.shape[:-1], model.o).movedim(0, -2)  # (*b, N, o)
    return phi, _solve(A, Y, ridge), f, ys


def scaled_targets(model: TSK, x: torch.Tensor, y: torch.Tensor) -> torch.Tensor:
    """``(y - y_offset) / y_scale`` as ``(N, *batch, o)``: what the consequents' least squares fits."""
    return (_targets(model, x, y) - model.y_offset) / model.y_scale  # (N, *batch, o)


@torch.no_grad()
def least_squares_(model: TSK, x: torch.Tensor, y: torch.Tensor, ridge: float = 1e-9, *,
                   models_per_chunk: Optional[int] = None, max_bytes: Optional[int] = None) -> int:
    """Set the consequents to the least-squares fit for the current premises (per model).

    Solves ``min |Φ c - (y - y_offset)/y_scale|² + ridge |c|²`` by a Cholesky
    factor of ``ΦᵀΦ + ridge I`` with two refinement steps on the residual of
    the original system (semi-normal equations; about 3× faster than QR on the
    CPU, batched or not, and as accurate here); where the factorisation fails
    (rank-deficient without ridge), by LAPACK's SVD-based ``gelsd``. The models
    of a batch are solved in groups (module docstring). Returns the number of
    samples that fire no rule (summed over models). ``ridge`` must be finite and
    ``>= 0``, or ``"gcv"``: each model's penalty chosen by generalised
    cross-validation at every solve (:mod:`~neurofuzzy.fuzzy.tsk.ridge`, one SVD);
    the sizes are checked first (:func:`check_training_memory`).
    """
    ridge = check_ridge(ridge)
    x, y = _inputs(model, x, y)
    groups = _Groups(model, x, models_per_chunk)
    check_training_memory(model, x.shape[0], groups.c, least_squares=True, max_bytes=max_bytes)
    yts = scaled_targets(model, x, y)
    parts, no_rule = [], 0
    for s, e in groups:
        _, coef, f, _ = _lsq_group(model, groups, x, yts, s, e, ridge)
        parts.append(coef)
        no_rule += int(f.no_rule.sum())
    model.consequent.set_coefficients_(groups.join(parts).transpose(-1, -2))
    return no_rule


def _hybrid_epoch(model: TSK, groups: "_Groups", x, yts, ridge: float) -> tuple[torch.Tensor, int]:
    """One epoch of hybrid learning up to the premise step: the least squares (written into the
    consequents) and the premise gradient of each model's MSE at those consequents, from one
    antecedent pass (the output is ``φ · coef``). Returns ``(E (*batch,), no-rule count)``.
    """
    parts, errs, no_rule = [], [], 0
    w = model.y_scale.square()  # (o,): MSE in the original units
    for s, e in groups:
        phi, coef, f, ys = _lsq_group(model, groups, x, yts, s, e, ridge)
        out = torch.einsum("n...p,...po->n...o", phi, coef)  # (N, *b, o)
        err = ((out - ys).square() * w).mean(-1).mean(0)  # (*b,)
        err.sum().backward()
        parts.append(coef)
        errs.append(err.detach())
        no_rule += int(f.no_rule.sum())
    model.consequent.set_coefficients_(groups.join(parts).transpose(-1, -2))
    return groups.join(errs), no_rule


def jang_step_factor(errors: torch.Tensor) -> torch.Tensor:
    """Jang's step-size heuristic: the factor for ``k`` after the errors ``E_{t-4} .. E_t``.

    1.1 where the four changes were all decreases, 0.9 where they alternated in
    sign (``+ - + -`` or ``- + - +``), else 1.

    Shape:
        errors: ``(5, *b)`` (oldest first) -> ``(*b,)``.
    """
    if errors.shape[0] != 5:
        raise ConfigError(f"jang_step_factor needs the last 5 errors, got {errors.shape[0]}")
    s = torch.sign(errors.diff(dim=0))  # (4, *b)
    down = (s < 0).all(0)
    alternating = (s[0] != 0) & (s[1] == -s[0]) & (s[2] == s[0]) & (s[3] == -s[0])
    one = torch.ones_like(errors[0])
    return torch.where(down, 1.1 * one, torch.where(alternating, 0.9 * one, one))


class _JangStep:
    """Steepest descent with Jang's step-size heuristic (module docstring), one ``k`` per model."""

    def __init__(self, params: list, batch_shape, k0: float, like: torch.Tensor) -> None:
        self.params, self.nb = params, len(batch_shape)
        self.k = torch.full(tuple(batch_shape), float(k0), dtype=like.dtype, device=like.device)
        self.errors: list = []

    @torch.no_grad()
    def step(self, err: torch.Tensor) -> None:
        """One step on the gradients in ``.grad``, then the heuristic with this epoch's error ``err (*batch,)``."""
        sq = sum(p.grad.square().flatten(self.nb).sum(-1) for p in self.params if p.grad is not None)
        scale = self.k / torch.where(sq > 0, sq.sqrt(), torch.ones_like(sq))  # (*batch,)
        for p in self.params:
            if p.grad is not None:
                p.sub_(scale.reshape(*scale.shape, *(1,) * (p.dim() - self.nb)) * p.grad)
        self.errors = (self.errors + [err])[-5:]
        if len(self.errors) == 5:
            self.k = self.k * jang_step_factor(torch.stack(self.errors))

    def zero_grad(self) -> None:
        for p in self.params:
            p.grad = None


def _loss(model: TSK, x, y, loss: str, chunk) -> torch.Tensor:
    """Each model's ``loss`` (a :data:`LOSSES` key) on ``x``, ``y``. Shape: ``-> (*batch_shape,)``."""
    with torch.no_grad():
        return _grouped_loss(_Groups(model, x, chunk), x, _targets(model, x, y), False, LOSSES[loss])


def _record(h: History, model, x, y, x_val, y_val, t0, no_rule, chunk, k=None, loss: str = "mse") -> None:
    if loss == "mse":
        h.train_rmse.append(rmse(model, x, y, models_per_chunk=chunk))
        if x_val is not None:
            h.val_rmse.append(rmse(model, x_val, y_val, models_per_chunk=chunk))
    else:
        h.train_loss.append(_loss(model, x, y, loss, chunk))
        if x_val is not None:
            h.val_loss.append(_loss(model, x_val, y_val, loss, chunk))
    h.wall_s.append(time.perf_counter() - t0)
    h.no_rule_samples.append(no_rule)
    if k is not None:
        h.step_size.append(k.clone())


def fit_hybrid(model: TSK, x: torch.Tensor, y: torch.Tensor, *, epochs: int = 100, lr: float = 0.01,
               premise: str = "adam", ridge: float = 1e-9, x_val: Optional[torch.Tensor] = None,
               y_val: Optional[torch.Tensor] = None, callback: Optional[Callable[[int, History], bool]] = None,
               log_every: int = 1, models_per_chunk: Optional[int] = None,
               max_bytes: Optional[int] = None) -> History:
    """Jang's hybrid learning (module docstring). ``callback(epoch, history)`` returning True stops early.

    ``premise``: ``"adam"`` (step ``lr``) or ``"jang"`` (initial step length ``k = lr``).
    The history is recorded every ``log_every`` epochs (0: only after the last
    one; the callback runs when a record is made) and after the final solve.
    Before any pass, the sizes of the design matrix and normal equations are
    checked against ``max_bytes`` (:func:`check_training_memory`), and an
    :class:`~neurofuzzy.errors.OverparameterizedWarning` is issued where one model
    has more parameters than samples.

    Shape: x ``(N, d)``; y ``(N,)``, ``(N, o)`` or ``(N, *batch, o)``.

    Examples:
        >>> g = torch.Generator().manual_seed(0)
        >>> x = torch.rand(200, 2, generator=g, dtype=torch.float64) * 2 - 1
        >>> y = torch.sin(2 * x[:, 0]) * x[:, 1]
        >>> model = neurofuzzy.tsk_from_data(x, y, num_labels=3)
        >>> history = neurofuzzy.fit_hybrid(model, x, y, epochs=5)
        >>> len(history.train_rmse), bool(history.train_rmse[-1] < 0.01)
        (6, True)
    """
    if epochs < 0:
        raise ConfigError(f"epochs must be >= 0, got {epochs}")
    if premise not in PREMISE_STEPS:
        raise ConfigError(f"premise must be one of {PREMISE_STEPS}, got {premise!r}")
    ridge = check_ridge(ridge)
    x, y, x_val, y_val = _inputs(model, x, y, x_val, y_val)
    groups = _Groups(model, x, models_per_chunk)
    for n in (x.shape[0],) if x_val is None else (x.shape[0], x_val.shape[0]):
        check_training_memory(model, n, groups.c, least_squares=True, max_bytes=max_bytes)
    _warn_size(model, x.shape[0])
    yts = scaled_targets(model, x, y)
    params = model.premise_parameters()
    opt = torch.optim.Adam(params, lr=lr) if premise == "adam" else \
        _JangStep(params, model.batch_shape, lr, model.consequent.theta)
    k = getattr(opt, "k", None)
    h, t0 = History(), time.perf_counter()
    for epoch in range(epochs):
        opt.zero_grad()
        err, no_rule = _hybrid_epoch(model, groups, x, yts, ridge)  # E: (*batch,)
        if premise == "adam":
            opt.step()
        else:
            opt.step(err)
            k = opt.k
        if log_every and (epoch + 1) % log_every == 0:
            _record(h, model, x, y, x_val, y_val, t0, no_rule, groups.c, k)
            if callback is not None and callback(epoch, h):
                break
    no_rule = least_squares_(model, x, y, ridge, models_per_chunk=groups.c, max_bytes=max_bytes)
    _record(h, model, x, y, x_val, y_val, t0, no_rule, groups.c, k)
    warn_zero_firing(no_rule, x.shape[0] * max(1, int(torch.Size(model.batch_shape).numel())),
                     model.consequent.theta.dtype)
    return h


def fit_adam(model: TSK, x: torch.Tensor, y: torch.Tensor, *, epochs: int = 100, lr: float = 0.01,
             batch_size: Optional[int] = None, seed: int = 0, x_val: Optional[torch.Tensor] = None,
             y_val: Optional[torch.Tensor] = None, callback: Optional[Callable[[int, History], bool]] = None,
             log_every: int = 1, models_per_chunk: Optional[int] = None,
             max_bytes: Optional[int] = None, loss: str = "mse") -> History:
    """Adam on every parameter (premises and consequents), full batch or mini-batches of ``batch_size``.

    ``loss``: ``"mse"`` (each model's mean squared error; the history records RMSE) or
    ``"cross_entropy"`` (the outputs are class logits and ``y`` holds one-hot rows,
    optionally scaled by class weights; the history records the loss in ``train_loss``).

    The history is recorded every ``log_every`` epochs and after the last (0: only after the last).
    ``batch_size`` must be a positive integer (None: the full batch). Before any
    pass the sizes of one pass over all ``N`` samples (the recorded training RMSE)
    are checked against ``max_bytes`` (:func:`check_training_memory`); more
    parameters per model than samples warns (``OverparameterizedWarning``).

    Mini-batches are drawn by a generator seeded with ``seed`` (the same
    permutation for every model of the batch).

    Examples:
        >>> g = torch.Generator().manual_seed(0)
        >>> x = torch.rand(200, 2, generator=g, dtype=torch.float64) * 2 - 1
        >>> y = torch.sin(2 * x[:, 0]) * x[:, 1]
        >>> model = neurofuzzy.tsk_from_data(x, y, num_labels=3)
        >>> history = neurofuzzy.fit_adam(model, x, y, epochs=30, lr=0.05)
        >>> len(history.train_rmse), bool(history.train_rmse[-1] < history.train_rmse[0])
        (30, True)
    """
    if epochs < 0:
        raise ConfigError(f"epochs must be >= 0, got {epochs}")
    if loss not in LOSSES:
        raise ConfigError(f"loss must be one of {sorted(LOSSES)}, got {loss!r}")
    x, y, x_val, y_val = _inputs(model, x, y, x_val, y_val)
    N = x.shape[0]
    bs = check_batch_size(batch_size, N)
    groups = _Groups(model, x[:bs], models_per_chunk)
    for n in (N,) if x_val is None else (N, x_val.shape[0]):
        check_training_memory(model, n, groups.c, least_squares=False, max_bytes=max_bytes)
    _warn_size(model, N)
    yt = _targets(model, x, y)
    opt = torch.optim.Adam(model.parameters(), lr=lr)
    gen = torch.Generator().manual_seed(int(seed))
    h, t0 = History(), time.perf_counter()
    for epoch in range(epochs):
        perm = torch.randperm(N, generator=gen).to(x.device) if bs < N else None
        for i in range(0, N, bs):
            idx = None if perm is None else perm[i:i + bs]
            xb, yb = (x, yt) if idx is None else (x[idx], yt[idx])
            opt.zero_grad()
            _grouped_loss(groups, xb, yb, True, LOSSES[loss])
            opt.step()
        last = epoch == epochs - 1
        if last or (log_every and (epoch + 1) % log_every == 0):
            with torch.no_grad():
                no_rule = int(model.fire(x).no_rule.sum())
            _record(h, model, x, y, x_val, y_val, t0, no_rule, groups.c, loss=loss)
            if callback is not None and callback(epoch, h):
                break
    if h.no_rule_samples:
        warn_zero_firing(h.no_rule_samples[-1], N * max(1, int(torch.Size(model.batch_shape).numel())),
                         model.consequent.theta.dtype)
    return h
