"""The CPU engine (``simulate(..., engine="numba")``): robot-major numba kernels.

The torch engines advance all ``B`` robots one control period at a time, so every period
streams each robot's adapted parameters (1536 numbers for the paper's 256 rules) through
memory several times. Robots are independent, so the loops can be swapped:
:mod:`neurofuzzy.sim.engines.kernels` runs a whole segment of control periods for one robot
before it moves to the next, and the robot's parameters stay in cache. Robots are spread
over numba's threads (``prange``; at most ``torch.get_num_threads()`` threads, at most one per
robot, and at most one per ``MIN_ROBOT_STEPS_PER_THREAD`` robot-steps of a segment). The
kernels are compiled on first use and cached on disk by numba (``cache=True``;
``NUMBA_CACHE_DIR`` moves the cache).

Scope (:meth:`NumbaEngine.unsupported_reason` names what is outside it):

- controllers: :class:`~neurofuzzy.AdaptiveFuzzyController` (one error rule per joint,
  Sigmoid/Gaussian labels, product or min t-norm, ``on_singular="nan"``),
  :class:`~neurofuzzy.PDController`, :class:`~neurofuzzy.PIDController`,
  :class:`~neurofuzzy.ComputedTorqueController` (model a ``TwoLinkArm`` or ``PlanarArm``),
  :class:`~neurofuzzy.SlotineLiController`, a :class:`~neurofuzzy.ControllerBank` of them, and
  any controller that declares one of their kinds (below); of the membership families of
  ``MEMBERSHIPS``, ``Sigmoid`` and ``Gaussian`` run here (alone or in a ``LabelSet``), the others
  are refused by name;
- plants: :class:`~neurofuzzy.TwoLinkArm` (both presets) and :class:`~neurofuzzy.PlanarArm`
  of any n, with no disturbance or a :class:`~neurofuzzy.FrictionDisturbance` (the paper's
  among them);
- every integrator; float32 and float64; a reference shared by all robots; the CPU;
- the per-period statistics (``stats_period``), the measurement model (``measurement``) and
  torque saturation (``u_max``), switched at run time in the same compiled kernels (``extras``
  only says whether their arrays are passed; placeholders otherwise).

The fast path's interface: a controller, or a membership family, tells the engine what it
needs by one method, ``numba_spec()``, which returns a
:class:`~neurofuzzy.fuzzy.fast_path.FastPathSpec` (``kind``, ``arrays``, ``options``,
``state``, or ``reason`` when it cannot run here). The engine never switches on a class:
:func:`controller_spec` asks the controller, :func:`controller_unsupported_reason` checks the
declaration, :meth:`KernelCall._controller_arrays` builds the kernel's arrays from it, and
:func:`label_arrays` does the same for the labels. A class without the method is refused with
a reason naming it. The kinds the kernels know (:data:`CONTROLLER_KINDS`, :data:`LABEL_KINDS`):

==================  =============================================================================
kind                what the declaration holds (``arrays``; ``options``; ``state``)
==================  =============================================================================
``adaptive_fuzzy``  ``theta_c, alpha, omega, gains, bias, P, r_inv, x_scale, d0``; ``n, m,
                    batch_shape, membership, labels`` (the membership's own declaration),
                    ``tnorm, normalize, norm_eps, error_rules, symmetric, radius, eps_star,
                    rcond``; state ``theta_c, alpha, omega``
``pid``             ``kp, kv`` and optionally ``ki, integral`` ``(n,)`` or ``(B, n)``; state
                    ``integral`` when there is one
``computed_torque`` as ``pid``; option ``model`` (a ``TwoLinkArm`` or ``PlanarArm``)
``slotine_li``      ``a_hat (*, 6), lam, kd (*, 1), gamma (*, 6)``; option ``preset``; state ``a_hat``
``bank``            option ``members``: ``(rows, controller)`` pairs, each declaring its own
``sigmoid``         a family: ``centre``, signed ``slope`` ``(*batch, d, L)``
``gaussian``        a family: ``centre``, ``width`` ``(*batch, d, L)``
``label_set``       ``order``; options ``families`` (each family's declaration), ``modules``
==================  =============================================================================

How to add a controller to the fast path: if it computes what a known kind computes (a PD
law, say), give it ``numba_spec()`` returning that kind with its own tensors (the kernels
update the ``state`` tensors in place, so pass the module's storage, not copies). A new
kind needs a kernel: a code in :mod:`.kernels` (next to ``ADAPTIVE`` …), its torque in a
stage of ``robot_segment`` (``_baseline_torque``) and its state update (``_baseline_update``),
its arrays in ``KernelCall`` (``_controller_arrays``, the ``ctl`` group and ``kernels.PACK`` for
``ControlStep``), its checks in :func:`controller_unsupported_reason`, and its name in
:data:`CONTROLLER_KINDS`. How to add a membership family: declare a known label kind, or
refuse with a reason naming the family (the default of ``membership._Family``); a new label
kind needs its formula in ``kernels.firing`` (a code in ``is_sig``, its parameters in the
label arrays), :func:`_family_labels` and :data:`LABEL_KINDS`. A subclass whose ``forward``
differs from its parent's must override ``numba_spec()``. ``tests/test_fast_path.py`` holds
every declaration to the eager engine.

Agreement: float64 runs agree with the eager engine to ~1e-12 (the summation order differs,
and ``ĝ`` is normalised by the product of the per-input label sums).

Shape symbols: ``B`` robots, ``n`` joints, ``d = 2n``, ``L`` labels, ``m`` rules, ``T``
recorded samples, ``S`` control periods in a segment.
"""
from __future__ import annotations

import contextlib
import math

import numba
import numpy as np
import torch

from ...errors import ConfigError
from ...fuzzy.fast_path import FastPathSpec
from ...plants.arms import PlanarArm, TwoLinkArm
from ...plants.disturbances import FrictionDisturbance, NoDisturbance
from ..metrics import period_index
from ..period_stats import PeriodStats
from ..trajectories import QuinticTrajectory, SinusoidTrajectory
from .base import RECORD, Engine, Problem, SimulationResult, finish, fire_due
from .jit import LazyModule

K = LazyModule("kernels")  # the numba kernels, loaded when a run first needs them

__all__ = ["NumbaEngine", "KernelCall", "DIAGNOSTICS", "controller_unsupported_reason"]

#: Control periods per kernel call: at most SEGMENT, and about SEGMENT_ROBOT_STEPS robot-steps
#: (a second or two here), since Ctrl-C and progress are seen only between calls. Each segment
#: costs a fixed share of Python and torch work (the trajectory's evaluation, the kernel's
#: argument unboxing) that long segments spread over more steps at small B
#: (``benchmarks/overhead_split.py`` shows the split; the design notes' "Segments of 16384
#: control steps" measure the length); results do not depend on it.
SEGMENT = 16384
SEGMENT_ROBOT_STEPS = 4_000_000
#: A segment's robot-steps (all its robots' together) per numba thread, at least. Opening the
#: parallel region costs little (on the 2-core AVX2 AMD EPYC two threads were a wash from 20 to 160
#: robot-steps in all and gained from about 800: docs/design-notes.md); 1024 per thread leaves
#: a margin for a second core that is busy with other work.
MIN_ROBOT_STEPS_PER_THREAD = 1024
DIAGNOSTICS = ("in_dead_zone", "projecting", "s_norm", "theta_norm")  # the adaptive law's, (T, B)
MAX_LABELS = 64
#: The controller's arrays in the order of ``kernels.robot_segment``'s group ``ctl``.
CTL_ARRAYS = ("xs", "cen", "slo", "wid", "is_sig", "gains", "bias", "P1", "ri", "thc", "al", "om", "kgain", "integ",
              "model", "a_hat")


def _np(x: torch.Tensor) -> np.ndarray:
    """A NumPy view of a CPU tensor (shares memory: in-place kernel writes reach the tensor)."""
    x = x.detach()
    if x.dtype == torch.bool:
        x = x.view(torch.uint8)
    return x.numpy()


def _rows(x: torch.Tensor, item_dims: int) -> tuple[np.ndarray, int]:
    """``(1 | B, *item)`` contiguous copy and whether it is per robot."""
    batched = x.dim() > item_dims
    x = x.detach().cpu().contiguous()
    return np.ascontiguousarray(x.reshape(-1, *x.shape[x.dim() - item_dims:]).numpy()), int(batched)


def plant_constants(robot, dtype) -> tuple[int, np.ndarray, int]:
    """``(kind, constants (1 | B, W), batched)`` of a plant or a model robot."""
    if type(robot) is TwoLinkArm:
        k = robot.closed_form_constants()
        consts = [k[name] for name in K.TWO_LINK_KEYS]
        kind = K.TWO_LINK
    else:
        consts = [x for name in ("masses", "lengths", "armature") for x in getattr(robot, name).unbind(-1)]
        consts.append(robot.g0)
        kind = K.CHAIN
    arr = torch.stack(torch.broadcast_tensors(*[torch.as_tensor(c) for c in consts]), -1).to(dtype)
    batched = int(arr.dim() == 2)
    return kind, np.ascontiguousarray(arr.reshape(-1, arr.shape[-1]).numpy()), batched


def _robot_reason(robot, what="robot") -> str | None:
    if type(robot) not in (TwoLinkArm, PlanarArm):
        return f"{what} must be a TwoLinkArm or a PlanarArm, got {type(robot).__name__}"
    return None


def _disturbance_reason(robot) -> str | None:
    dist = robot.disturbance
    if type(dist) is NoDisturbance:
        return None
    if isinstance(dist, FrictionDisturbance):
        if dist.time_gain.shape != (robot.n,) or dist.velocity_gain.dim() != 2:
            return f"the disturbance's gains must be shared, (n, n) and (n,), for n = {robot.n}"
        return None
    return f"disturbance must be none or a FrictionDisturbance (the paper's is one), got {type(dist).__name__}"


#: The controller kinds a :class:`~neurofuzzy.fuzzy.fast_path.FastPathSpec` may name, and the
#: kernels' code of each (``kernels.ADAPTIVE`` …; the module docstring says what each needs).
CONTROLLER_KINDS = {"adaptive_fuzzy": "ADAPTIVE", "pid": "PID", "computed_torque": "COMPUTED_TORQUE",
                    "slotine_li": "SLOTINE_LI"}
#: The label kinds the kernels evaluate, and their ``is_sig`` code (``kernels.firing``).
LABEL_KINDS = {"sigmoid": 1, "gaussian": 0}


def controller_spec(c) -> FastPathSpec:
    """``c.numba_spec()``, or a refusal naming ``c``'s class when it declares none."""
    name = type(c).__name__
    if not callable(getattr(c, "numba_spec", None)):
        return FastPathSpec.refuse(
            f"controller must be one of the package's controllers or declare numba_spec() (the fast-path "
            f"interface, see neurofuzzy.sim.engines.numba_engine); {name} declares none")
    spec = c.numba_spec()
    if not isinstance(spec, FastPathSpec):
        return FastPathSpec.refuse(f"{name}.numba_spec() must return a FastPathSpec, got {type(spec).__name__}")
    return spec


def _members(controller) -> list[tuple[slice, object]]:
    spec = controller_spec(controller)
    if spec.kind == "bank":
        return list(spec.options["members"])
    return [(slice(None), controller)]


def _family_labels(f, spec) -> tuple | str:
    """``(centre, slope, width, is_sigmoid)`` of one family from its declaration, or why not."""
    name = type(f).__name__
    if spec is None:
        return f"membership family {name} declares no numba_spec() (the fast-path interface)"
    if spec.kind is None:
        return spec.reason or f"{name} labels cannot run on the numba fast path"
    if spec.kind not in LABEL_KINDS:
        return f"{name} declares label kind {spec.kind!r}; the kernels evaluate {sorted(LABEL_KINDS)}"
    centre = spec.arrays["centre"]
    one = torch.ones_like(centre)
    sig = torch.full_like(centre, bool(LABEL_KINDS[spec.kind]), dtype=torch.bool)
    if spec.kind == "sigmoid":
        return centre, spec.arrays["slope"], one, sig
    return centre, one, spec.arrays["width"], sig


def label_arrays(membership, spec=None) -> tuple | str:
    """``(centre, slope, width, is_sigmoid)`` over the output labels of ``membership`` (a family or
    a ``LabelSet`` of them, from their ``numba_spec()``; ``spec``: the one already asked for), or
    the reason, naming the family, why the kernels cannot evaluate it. Shapes ``(*batch, d, L)``."""
    if spec is None and callable(getattr(membership, "numba_spec", None)):
        spec = membership.numba_spec()
    if spec is not None and spec.kind == "label_set":
        parts = [_family_labels(f, fs) for f, fs in zip(spec.options["modules"], spec.options["families"])]
        bad = next((p for p in parts if isinstance(p, str)), None)
        if bad is not None:
            return bad
        cat = [torch.cat(x, -1).index_select(-1, spec.arrays["order"]) for x in zip(*parts)]
    else:
        cat = _family_labels(membership, spec)
        if isinstance(cat, str):
            return cat
    return tuple(x.detach().contiguous() for x in cat)


def controller_unsupported_reason(c, B: int, adapt: bool, n: int, dtype) -> str | None:
    """Why the kernels cannot run controller ``c`` for ``B`` robots of ``n`` joints (``None`` when
    they can), from its declaration (:func:`controller_spec`)."""
    spec, name = controller_spec(c), type(c).__name__
    if spec.kind is None:
        return spec.reason or f"{name} cannot run on the numba fast path"
    if spec.kind == "bank":
        return f"{name} (a bank) runs only as the whole controller of simulate, not as a member or here"
    if spec.kind not in CONTROLLER_KINDS:
        return f"{name} declares kind {spec.kind!r}; the kernels know {sorted(CONTROLLER_KINDS)}"
    if spec.kind == "adaptive_fuzzy":
        return _adaptive_reason(spec, B, adapt, n, dtype)
    return _baseline_reason(spec, name, B, adapt, n, dtype)


def _adaptive_reason(spec, B, adapt, n, dtype) -> str | None:
    o, a = spec.options, spec.arrays
    if o["error_rules"] != 1:
        return "only one error rule per joint (m_e = 1)"
    if o["n"] != n:
        return f"controller has n = {o['n']} joints, robot n = {n}"
    bs = tuple(o["batch_shape"])
    if bs not in ((), (B,)) or (adapt and bs != (B,)):
        return f"controller batch_shape must be (B,) = ({B},){'' if adapt else ' or ()'}, got {bs}"
    labels = label_arrays(o["membership"], o["labels"])
    if isinstance(labels, str):
        return labels
    if tuple(labels[0].shape[:-2]) not in ((), (B,)):
        return f"membership batch_shape must be () or (B,), got {tuple(labels[0].shape[:-2])}"
    if not 1 <= labels[0].shape[-1] <= MAX_LABELS:
        return f"needs 1 to {MAX_LABELS} labels per input, got {labels[0].shape[-1]}"
    if o["tnorm"] not in ("product", "min"):
        return f"t-norm must be 'product' or 'min', got {o['tnorm']!r}"
    for key in spec.state:
        x = a[key]
        if x.dtype != dtype or x.device.type != "cpu" or not x.is_contiguous():
            return f"controller parameter {key} must be a contiguous CPU {dtype} tensor"
    return None


def _baseline_reason(spec, name, B, adapt, n, dtype) -> str | None:
    if spec.kind == "computed_torque":
        model = spec.options["model"]
        why = _robot_reason(model, "the computed-torque model")
        if why is not None:
            return why
        if model.n != n or tuple(model.batch_shape) not in ((), (B,)):
            return f"the computed-torque model must have n = {n} and batch_shape () or (B,) = ({B},)"
    if spec.kind == "slotine_li" and n != 2:
        return "the Slotine–Li regressor is two-link only"
    a = spec.arrays
    integrates = spec.kind != "slotine_li" and "ki" in a and bool((a["ki"] != 0).any())
    for key, x in a.items():
        if x.dtype != dtype or x.device.type != "cpu":
            return f"{name}.{key} must be a CPU {dtype} tensor"
        lead = tuple(x.shape[:-1])
        if lead not in ((), (B,)):
            return f"{name}.{key} must have shape (n,) or (B, n) = ({B}, {n}), got {tuple(x.shape)}"
        if adapt and key in spec.state and lead != (B,) and (spec.kind == "slotine_li" or integrates):
            return f"adapting {name} needs one state row per robot: batch_shape (B,) = ({B},)"
    return None


class KernelCall:
    """The kernel arguments of one controller over its robots: built once, then
    :meth:`run` advances a segment. Used by :class:`NumbaEngine` (one per member of a bank)
    and by :class:`~neurofuzzy.sim.control_step.ControlStep`.

    Shape: the state arrays ``q, qd: (B, n)``, ``frozen: (B,)`` uint8, ``reason, step_of: (B,)``
    int64 and the records ``rec: (B, 7, T, n)``, ``diag: (B, 4, T | 1)`` are NumPy views of
    the caller's storage, rows of this controller only; so are the statistics
    ``stats = (pidx (S,) int64, sf (B, 5, P, n) float64, si (B, 3, P, n), sc (B, 3, P) int64)``
    (``extras`` only; ``kernels.SF_*``, ``SI_*``, ``SC_*`` name the rows), and
    ``loop = (mkeys (B,) int64, msig (3, n) float64, dline (B, max(k, 1), 2, n), umax (1 | B, n))``
    of the measurement model and the torque limits (``extras`` only; see ``kernels.robot_segment``).
    """

    def __init__(self, controller, robot, *, n: int, dtype: torch.dtype, integrator: str, dt: float,
                 control_period: float, n_sub: int, adapt: bool, q_limit: float, qd_limit: float,
                 rows: slice = slice(None), extras: bool = False):
        self.controller, self.dtype, self.adapt, self.rows = controller, dtype, bool(adapt), rows
        self.np_dtype = np.float32 if dtype == torch.float32 else np.float64
        real = self.np_dtype
        self.dbl = dict.fromkeys(K.DBLS, 0.0)
        self.dbl.update(dt=dt, cp=control_period, q_limit=q_limit, qd_limit=qd_limit, tiny=torch.finfo(dtype).tiny,
                        zero=0.0, half=0.5, one=1.0, two=2.0, six=6.0, nan=math.nan)
        self.ints = dict.fromkeys(K.INTS, 0)
        self.ints.update(n=n, nsub=n_sub, integrator=K.INTEGRATOR_CODES[integrator], adapt=int(adapt),
                         rec_every=1, rec_fields=K.ALL_FIELDS, rec_diag=1)
        self.stages = K.STAGES[integrator]
        one = np.zeros((1, 1), real)
        # every kernel argument exists (of its type); unused ones are 1-row placeholders
        self.arrays = dict(xs=np.ones(2 * n, real), cen=np.zeros((1, 1, 1), real), slo=np.zeros((1, 1, 1), real),
                           wid=np.ones((1, 1, 1), real), is_sig=np.zeros((1, 1), np.uint8),
                           gains=np.zeros((1, n, 2), real), bias=np.zeros((1, n, n), real),
                           P1=np.zeros((1, n, 2), real), ri=np.zeros((1, n, 2 + n), real),
                           thc=np.zeros((1, 1, 1), real), al=np.zeros((1, 1, 1), real),
                           om=np.zeros((1, 1, 1, 1), real), kgain=np.zeros((1, 3, n), real),
                           integ=np.zeros((1, n), real), model=one, a_hat=np.zeros((1, 6), real))
        self._controller_arrays(controller)
        self.set_robot(robot)
        self.variant_L = K.variant_labels(self.ints["kind"], self.ints["L"])
        self.kernels = K.segment_kernels(n, self.variant_L, self.np_dtype)
        # placeholders of the statistics when they are off (never written)
        self.no_stats = (np.zeros(1, np.int64), np.zeros((1, 5, 1, n)), np.zeros((1, 3, 1, n), np.int64),
                         np.zeros((1, 3, 1), np.int64))
        self.no_loop = (np.zeros(1, np.int64), np.zeros((3, n)), np.zeros((1, 1, 2, n), self.np_dtype),
                        np.zeros((1, n), self.np_dtype))

    def _controller_arrays(self, c) -> None:
        """The kernel's arrays of controller ``c``, from its declaration (``numba_spec()``)."""
        spec = controller_spec(c)
        if spec.kind == "adaptive_fuzzy":
            self._adaptive_arrays(spec)
        elif spec.kind == "slotine_li":
            self._slotine_arrays(spec)
        else:
            self._pid_arrays(spec)

    def _adaptive_arrays(self, spec) -> None:
        a, i, d, real = self.arrays, self.ints, self.dbl, self.dtype
        s, o = spec.arrays, spec.options
        n, m = o["n"], o["m"]
        centre, slope, width, is_sig = label_arrays(o["membership"], o["labels"])
        a["cen"], i["labels_batched"] = _rows(centre.to(real), 2)
        a["slo"], _ = _rows(slope.to(real), 2)
        a["wid"], _ = _rows(width.to(real), 2)
        a["is_sig"] = np.ascontiguousarray(is_sig.reshape(-1, *is_sig.shape[-2:])[0].to(torch.uint8).numpy())
        a["xs"] = np.ascontiguousarray(torch.as_tensor(s["x_scale"]).to(real).expand(2 * n).numpy())
        a["gains"], i["ctrl_batched"] = _rows(s["gains"].detach()[..., 0, :].to(real), 2)
        a["bias"], _ = _rows(s["bias"].to(real), 2)
        a["P1"], _ = _rows(s["P"][..., 1, :].to(real), 2)
        a["ri"], _ = _rows(s["r_inv"].to(real), 2)
        # θ: the controller's own storage, updated in place
        a["thc"] = _np(s["theta_c"]).reshape(-1, n, m)
        a["al"] = _np(s["alpha"]).reshape(-1, n, m)
        a["om"] = _np(s["omega"]).reshape(-1, n, n, m)
        tnorm, normalize = o["tnorm"], bool(o["normalize"])
        i.update(kind=K.ADAPTIVE, L=centre.shape[-1], m=m, normalize=int(normalize), tnorm_min=int(tnorm == "min"),
                 prod_sums=int(tnorm == "product" and normalize), symmetric=int(bool(o["symmetric"])),
                 alpha_live=int(bool((s["r_inv"][..., 1] != 0).any()) or bool((s["alpha"] != 0).any())))
        eps = o["norm_eps"]
        d.update(radius=o["radius"], eps_star=o["eps_star"], cap=o["radius"] + o["eps_star"], rcond=o["rcond"],
                 norm_eps=float(eps if eps is not None else torch.finfo(real).tiny))
        # d0 (one number or one per element): d0² in kgain[·, 0, 0], one row per controller row
        d0 = torch.as_tensor(s["d0"], dtype=torch.float64).expand(o["batch_shape"])
        a["kgain"] = np.ascontiguousarray((d0 * d0).to(real).reshape(-1, 1, 1).expand(-1, 3, n).numpy())

    def _pid_arrays(self, spec) -> None:
        """Kinds ``"pid"`` and ``"computed_torque"``: gains ``(k_p, k_v, k_i)`` per row, the
        integral (the controller's own storage; zeros without one) and the model's constants."""
        a, i, real, s = self.arrays, self.ints, self.dtype, spec.arrays
        ki = s["ki"] if "ki" in s else torch.zeros_like(s["kp"])
        gains = torch.stack(torch.broadcast_tensors(s["kp"], s["kv"], ki), -2)  # (*, 3, n)
        a["kgain"], i["ctrl_batched"] = _rows(gains.to(real), 2)
        i["kind"] = K.PID
        a["integ"] = np.zeros((a["kgain"].shape[0], a["kgain"].shape[-1]), self.np_dtype)  # no integral: z = 0
        if "integral" in s:
            z = s["integral"]
            a["integ"] = _np(z).reshape(-1, z.shape[-1])
            i["ctrl_batched"] = int(z.dim() > 1 or i["ctrl_batched"])
            if z.dim() == 1 and self.adapt:  # shared z, k_i = 0 (checked): nothing to integrate
                i["adapt"] = 0
        if spec.kind == "computed_torque":
            model = spec.options["model"]
            i["kind"] = K.COMPUTED_TORQUE
            i["model_kind"], a["model"], i["model_batched"] = plant_constants(model, real)
            i["model_paper"] = int(getattr(model, "preset", None) == "paper")

    def _slotine_arrays(self, spec) -> None:
        """Kind ``"slotine_li"``: â is the controller's own buffer (updated in place); Λ and K_D
        per row in kgain[·, 0:2, 0], the diagonal Γ in kgain[·, 2, 0:6]."""
        a, i, s = self.arrays, self.ints, spec.arrays
        a["a_hat"] = _np(s["a_hat"]).reshape(-1, 6)
        i.update(kind=K.SLOTINE_LI, ctrl_batched=int(s["a_hat"].dim() > 1),
                 model_paper=int(spec.options["preset"] == "paper"))
        gains = torch.stack(torch.broadcast_tensors(s["lam"], s["kd"], s["gamma"]), -2)  # (*, 3, 6)
        gains = gains.expand(*s["a_hat"].shape[:-1], 3, 6).to(self.dtype).reshape(-1, 3, 6)
        a["kgain"] = np.ascontiguousarray(gains.numpy())

    def set_robot(self, robot) -> None:
        """(Re)read the plant's constants (rows ``self.rows`` of a batched plant): at set-up and
        after an event changed them. ``None``: no plant (``ControlStep``, ``n_sub = 0``)."""
        i, n = self.ints, self.ints["n"]
        if robot is None:
            i.update(plant_kind=K.CHAIN, plant_batched=0, paper=0, dist=0)
            self.plant = np.zeros((1, 3 * n + 1), self.np_dtype)
            self.dK, self.dkt = np.zeros((n, n), self.np_dtype), np.zeros(n, self.np_dtype)
            return
        why = _robot_reason(robot) or _disturbance_reason(robot)
        if why is not None:
            raise ConfigError(f"engine='numba' does not support the robot (after an event changed it?): {why}; "
                              f"use engine='eager'")
        i["plant_kind"], plant, i["plant_batched"] = plant_constants(robot, self.dtype)
        self.plant = np.ascontiguousarray(plant[self.rows]) if i["plant_batched"] else plant
        i["paper"] = int(getattr(robot, "preset", None) == "paper")
        dist = robot.disturbance
        i["dist"] = int(isinstance(dist, FrictionDisturbance))
        if i["dist"]:
            self.dK = np.ascontiguousarray(dist.velocity_gain.detach().to(self.dtype).numpy())
            self.dkt = np.ascontiguousarray(dist.time_gain.detach().to(self.dtype).numpy())
        else:
            self.dK, self.dkt = np.zeros((n, n), self.np_dtype), np.zeros(n, self.np_dtype)

    def written(self) -> list[torch.Tensor]:
        """The controller's tensors this call updates in place."""
        return written_by_kernel(self.controller)

    def iv_dv(self, **ints) -> tuple[np.ndarray, np.ndarray]:
        vals = dict(self.ints, **ints)
        return (np.array([vals[k] for k in K.INTS], np.int64),
                np.array([self.dbl[k] for k in K.DBLS], self.np_dtype))

    def run(self, iv, dv, state: tuple, ref, sint, rec, diag, threads: int | None = None,
            stats: tuple | None = None, loop: tuple | None = None) -> None:
        """Advance robots ``0 .. len(q) − 1`` of ``state = (q, qd, frozen, reason, step_of)``
        (``stats``, ``loop``: see the class docstring; ``None``: none).

        ``threads``: run the ``prange`` kernel on that many of numba's threads (the same
        compiled ``robot_segment`` for any split, so results do not depend on it); 1 or
        ``None``: the serial kernel on this thread."""
        a = self.arrays
        ctl = tuple(a[name] for name in CTL_ARRAYS)
        args = (iv, dv, tuple(state), (ref, sint, rec, diag), (self.plant, self.dK, self.dkt), ctl,
                tuple(stats or self.no_stats), tuple(loop or self.no_loop))
        B = state[0].shape[0]
        run_parallel, run_serial, _ = self.kernels
        if threads is not None and threads > 1:
            numba.set_num_threads(threads)
            run_parallel(0, B, *args)
        else:  # one thread: no parallel region to open
            run_serial(0, B, *args)

    def packed(self, B: int) -> tuple[tuple, dict]:
        """``ControlStep``'s leading arguments of ``kernels.run_packed`` for ``B`` robots, one
        control period and no plant: ``(args, views)``, ``args = (dv, tab)`` with the address
        table ``tab`` (``kernels.PACK``), ``views`` every array the table points at, by name
        (``q``, ``rec``, ``diag``, …; the caller keeps them alive). The controller's constants
        are copies; θ, the integral and the estimates its own storage."""
        a, i, n, real = self.arrays, self.ints, self.ints["n"], self.np_dtype
        L = self.variant_L
        iv, dv = self.iv_dv(k0=0, nsteps=1, rec_every=1, T_rec=1)
        views = {name: (x if name in ("thc", "al", "om", "integ", "a_hat") else x.copy()) for name, x in a.items()}
        views.update(iv=iv, plant=self.plant.copy(), dK=self.dK.copy(), dkt=self.dkt.copy(), q=np.zeros((B, n), real),
                     qd=np.zeros((B, n), real), ref=np.zeros((1, 3, n), real), sint=np.zeros((1, 1, 1), real),
                     rec=np.zeros((B, len(RECORD), 1, n), real), diag=np.zeros((B, len(DIAGNOSTICS), 1), real),
                     w=np.zeros(K.work_len(n, i["m"], L, i["kind"], i["alpha_live"]), real),
                     reason=np.zeros(B, np.int64), step_of=np.full(B, -1, np.int64), wi=np.zeros(n, np.int64),
                     pidx=self.no_stats[0], sf=self.no_stats[1], si=self.no_stats[2], sc=self.no_stats[3],
                     frozen=np.zeros(B, np.uint8), mkeys=self.no_loop[0], msig=self.no_loop[1], dline=self.no_loop[2],
                     umax=self.no_loop[3])
        dtypes = {"f": real, "d": np.float64, "i": np.int64, "u": np.uint8}
        tab = np.zeros((len(K.PACK), 5), np.int64)
        for k, (name, ndim, kind) in enumerate(K.PACK):
            x = views[name]
            if x.ndim != ndim or x.dtype != dtypes[kind] or not x.flags.c_contiguous:  # the kernel would misread it
                raise AssertionError(f"run_packed's {name}: got {x.dtype} {x.shape}, contiguous={x.flags.c_contiguous}")
            tab[k, 0], tab[k, 1:1 + ndim] = x.ctypes.data, x.shape
        views["tab"] = tab
        return (dv, tab), views


def _threads(B: int, steps: int) -> int:
    """numba threads for ``B`` robots in segments of ``steps`` control steps (see the module's docstring)."""
    return max(1, min(torch.get_num_threads(), numba.config.NUMBA_NUM_THREADS, B, B * steps // MIN_ROBOT_STEPS_PER_THREAD))


class NumbaEngine(Engine):
    name = "numba"
    element_exact = True
    summary = ("robot-major numba kernels: every controller and plant of the package, on the CPU; "
               "the fastest engine there")

    def unsupported_reason(self, p: Problem) -> str | None:
        if p.device.type != "cpu":
            return f"it runs on the CPU, the state is on {p.device}"
        if p.dtype not in (torch.float32, torch.float64):
            return f"dtype must be float32 or float64, got {p.dtype}"
        why = _robot_reason(p.robot) or _disturbance_reason(p.robot)
        if why is not None:
            return why
        for buf in p.robot.buffers():
            if buf.dtype != p.dtype:
                return f"robot buffers must be {p.dtype}"
        for s, c in _members(p.controller):
            B = len(range(p.B)[s])
            why = controller_unsupported_reason(c, B, p.adapt, p.n, p.dtype)
            if why is not None:
                return why
        try:
            ref = p.trajectory(torch.zeros((), dtype=p.dtype))
        except Exception as err:  # noqa: BLE001 - a trajectory that cannot be probed is out of scope
            return f"the trajectory could not be evaluated at t = 0 ({type(err).__name__})"
        if tuple(ref.q.shape) != (p.n,):
            return f"the reference must be shared by all robots (shape (n,)), got {tuple(ref.q.shape)}"
        return None

    def run(self, p: Problem) -> SimulationResult:
        B, n, T, cp, dtype = p.B, p.n, p.T, p.control_period, p.dtype
        real = dict(dtype=dtype)
        stats, m = p.new_stats(), p.measurement
        extras = stats is not None or m is not None or p.u_max is not None
        calls = [(s, KernelCall(c, p.robot, n=n, dtype=dtype, integrator=p.integrator, dt=p.dt,
                                control_period=cp, n_sub=p.n_sub, adapt=p.adapt, q_limit=p.q_limit,
                                qd_limit=p.qd_limit, rows=s, extras=extras)) for s, c in _members(p.controller)]
        loop_ints = {}
        if extras:  # the measurement model and the torque limits (placeholders where off)
            line = p.delay_line.clone() if m is not None else torch.zeros(B, 1, 2, n, **real)
            umax = p.u_max.cpu() if p.u_max is not None else torch.ones(1, n, **real)
            loop = (m.keys.numpy() if m is not None else np.zeros(B, np.int64),
                    m.sigma_table() if m is not None else np.zeros((3, n)), _np(line), _np(umax))
            loop_ints = dict(stats=int(stats is not None), meas=int(m is not None),
                             delay=m.delay if m is not None else 0, j0=p.step0, sat=int(p.u_max is not None),
                             umax_batched=int(umax.shape[0] > 1))
        adaptive = p.adapt and any(call.ints["kind"] == K.ADAPTIVE for _, call in calls)
        kept = [key for key in RECORD if key in p.record]  # the fields the kernel writes, in order
        loop_ints.update(rec_fields=sum(1 << RECORD.index(key) for key in kept), rec_diag=int("diagnostics" in p.record))
        adaptive = adaptive and "diagnostics" in p.record
        # robot-major storage; the result holds (T, B, ...) views of it
        rec = torch.empty(B, len(kept), T, n, **real)
        diag = torch.zeros(B, len(DIAGNOSTICS), T if adaptive else 1, **real)
        q, qd = p.q0.clone().contiguous(), p.qd0.clone().contiguous()
        frozen, reason, step_of = (x.clone().contiguous() for x in (p.frozen, p.reason, p.step_of))
        views = [(_np(q), _np(qd), _np(frozen), _np(reason), _np(step_of)), _np(rec), _np(diag)]
        if stats is not None:  # robot-major storage of the statistics; PeriodStats holds views of it
            P = stats.steps.shape[1]
            sf = torch.zeros(B, 5, P, n, dtype=torch.float64)
            si = torch.zeros(B, 3, P, n, dtype=torch.int64)
            sc = torch.zeros(B, 3, P, dtype=torch.int64)
            stat_views = (_np(sf), _np(si), _np(sc))
        t_py, k, times = p.t0, 0, []
        seg_len = min(SEGMENT, max(16, SEGMENT_ROBOT_STEPS // max(B, 1)))
        while k < p.n_steps:
            if fire_due(p.pending, t_py, cp, p.robot):
                for _, call in calls:
                    call.set_robot(p.robot)
            seg = segment_times(t_py, cp, min(seg_len, p.n_steps - k), p.pending[0][0] if p.pending else None)
            t_py, seg = float(seg[-1]), seg[:-1]
            times.append(seg[(-k) % p.record_every::p.record_every])  # steps with (k + i) % record_every == 0
            ref, sint = self._tables(p, seg, calls[0][1].stages)
            if stats is not None:
                pidx = (period_index(torch.from_numpy(seg), p.stats_period) - stats.first).numpy()
            for s, call in calls:
                iv, dv = call.iv_dv(k0=k, nsteps=len(seg), rec_every=p.record_every, T_rec=T, **loop_ints)
                state = tuple(x[s] for x in views[0])
                st = None if stats is None else (pidx, *(x[s] for x in stat_views))
                lp = None if not extras else (loop[0][s], loop[1], loop[2][s],
                                              loop[3][s] if umax.shape[0] > 1 else loop[3])
                nt = _threads(len(range(B)[s]), len(seg))
                call.run(iv, dv, state, ref, sint, views[1][s], views[2][s], nt, st, lp)
            k += len(seg)
            if p.progress is not None and k < p.n_steps:  # snapshots: the kernel updates q and frozen in place
                p.progress(k, p.n_steps, {"t": t_py, "q": q.clone(), "diverged": frozen.clone()})
        if p.progress is not None:
            p.progress(p.n_steps, p.n_steps, {"t": t_py, "q": q, "diverged": frozen})
        if p.adapt:
            _bump_versions(p.controller)
        fields = {key: rec[:, j].transpose(0, 1) for j, key in enumerate(kept)}
        diagnostics = {}
        if adaptive and T > 0:
            dd = diag.transpose(0, 2)  # (T, 4, B)
            diagnostics = {"in_dead_zone": dd[:, 0] != 0, "projecting": dd[:, 1] != 0, "s_norm": dd[:, 2],
                           "theta_norm": dd[:, 3]}
        if stats is not None:
            stats = PeriodStats(
                stats.period, stats.first, steps=sc[:, K.SC_STEPS], law_steps=sc[:, K.SC_LAW],
                dead_zone=sc[:, K.SC_DEAD_ZONE], e_sq=sf[:, K.SF_E_SQ], e_max=sf[:, K.SF_E_MAX], u_sq=sf[:, K.SF_U_SQ],
                u_peak=sf[:, K.SF_U_PEAK], theta_max=sf[:, K.SF_THETA], saturated=si[:, K.SI_SATURATED],
                projecting=si[:, K.SI_PROJECTING], rescaled=si[:, K.SI_RESCALED])
        times = torch.from_numpy(np.concatenate(times or [np.zeros(0)])).reshape(T)
        return finish(p, fields, times, q, qd, frozen, reason, step_of, t_py, diagnostics, stats,
                      line if m is not None else None)

    @staticmethod
    def _tables(p: Problem, times: np.ndarray, stages: int) -> tuple[np.ndarray, np.ndarray]:
        """Reference ``(S, 3, n)`` and the sines of the plant's stage times ``(S, n_sub, stages)``
        from the steps' start times ``times (S,)`` float64 (torch on one thread: see
        :func:`one_torch_thread`)."""
        dtype, S, n = p.dtype, len(times), p.n
        with one_torch_thread():
            t = torch.from_numpy(times)
            traj = p.trajectory
            if isinstance(traj, SinusoidTrajectory) and type(traj).forward is SinusoidTrajectory.forward:
                ref = traj.tabulate(t.to(dtype)).to(dtype)  # the bits of its forward, computed times-last
            elif isinstance(traj, (SinusoidTrajectory, QuinticTrajectory)):  # documented to take a vector of times
                ref = torch.stack([x.to(dtype).expand(S, n) for x in traj(t.to(dtype))], 1).contiguous()
            else:  # any other callable is called per step with a 0-dim time, as the torch engines do
                ref = torch.stack([torch.stack([x.to(dtype).reshape(n) for x in traj(tk)]) for tk in t.to(dtype)])
            tj = (t[:, None] + torch.arange(p.n_sub, dtype=torch.float64) * p.dt).to(dtype)  # (S, n_sub)
            h = 0.5 * p.dt
            st = [tj] if stages == 1 else [tj, tj + h, tj + p.dt]
            sint = torch.stack(st).sin_().permute(1, 2, 0).contiguous()  # the sines of contiguous rows: one loop
        return ref.numpy(), sint.numpy()


def segment_times(t0: float, cp: float, steps: int, due: float | None) -> np.ndarray:
    """The start times of a segment's control steps, then the next segment's start: ``(S + 1,)``
    float64, from ``t0`` adding ``cp`` one step at a time (``np.add.accumulate`` adds in order, as
    the other engines' Python loop does: the same bits). At most ``steps`` steps, and none at or
    past an event due at time ``due`` (``None``: none pending): the first later step it is due at
    (``due ≤ t + cp / 2``, as :func:`~.base.fire_due`) starts the next segment."""
    inc = np.full(steps + 1, cp, dtype=np.float64)
    inc[0] = t0
    seg = np.add.accumulate(inc)
    if due is not None:
        hits = np.flatnonzero(due <= seg[1:] + cp / 2)
        if hits.size:
            seg = seg[:hits[0] + 2]
    return seg


def written_by_kernel(c) -> list[torch.Tensor]:
    """The tensors of controller ``c`` that the kernels update in place (its declaration's ``state``)."""
    spec = controller_spec(c)
    return [spec.arrays[name] for name in spec.state]


@contextlib.contextmanager
def one_torch_thread():
    """torch's operations on one thread inside the block (the thread count restored after).

    The per-segment tables are torch operations on a few thousand elements, which torch
    spreads over its OpenMP threads; on a machine whose other cores are busy each of them
    waits for a descheduled thread. Measured on the 2-core development machine with one core
    busy: ``torch.sin`` of 2500 float32 values took 6 µs on one thread and 1.2 to 7 ms on two,
    which made a one-robot ``simulate`` cost 18 µs per step of which the kernel took 1.3.
    """
    n = torch.get_num_threads()
    if n == 1:
        yield
        return
    torch.set_num_threads(1)
    try:
        yield
    finally:
        torch.set_num_threads(n)


def _bump_versions(controller) -> None:
    """The kernels wrote θ, integrals or estimates behind autograd's back: let it see the change."""
    for _, c in _members(controller):
        for x in written_by_kernel(c):
            torch.autograd.graph.increment_version(x)
