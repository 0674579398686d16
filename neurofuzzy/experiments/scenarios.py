"""Experiments: build robots, trajectories and controllers from an :class:`ExperimentConfig`,
run the paper's simulation (training) and the evaluation scenarios against the baselines.

Everything ``train/`` and ``eval/`` do is here, importable and testable:

* :func:`build_setup` — plant, nominal model, trajectory, initial state, events.
* :func:`build_fuzzy` — one batched :class:`~neurofuzzy.AdaptiveFuzzyController` whose
  elements are *variants* (ρ, adaptation weights, initialisation); the no-learning
  ablation is the variant with every ``R = ∞`` and ``θ_c = 0``.
* :func:`build_baselines` — PD, computed torque (nominal and true model), Slotine–Li in
  one :class:`~neurofuzzy.control.baselines.ControllerBank`.
* :data:`SCENARIOS` and :func:`evaluate` — the results tables (``docs/results.md``).

**Seeds.** ``cfg.batch`` is the number of seeds of every entry: element ``j`` of each
variant (and of each baseline) is seed ``cfg.seed + j``. One seed fixes every random draw of
its element — the plant's ±``uncertainty`` parameter errors (where the scenario samples
robots), the least-squares sample points of eq. (28), c_u(0) and the measurement noise —
each from its own generator (:func:`draw_generator`). The same seed gives the same draws in
every variant and baseline, so the rows of a table are paired. Evaluation uses seeds
``0 … 99 999`` (:data:`EVAL_SEED_LIMIT`); tuning uses seeds from 100 000 on, so the two never
share a draw. All seeds of an entry run as elements of one batched ``simulate`` call.
"""
from __future__ import annotations

import contextlib
import copy
import dataclasses
import functools
import math
from dataclasses import dataclass
from typing import Callable

import torch

from ..control.baselines import (
    ComputedTorqueController,
    ControllerBank,
    PDController,
    SlotineLiController,
)
from ..control.controller import (
    AdaptiveFuzzyController,
    paper_adaptation_weights,
    resolve_rho,
)
from ..errors import ConfigError
from ..plants.arms import PlanarArm, TwoLinkArm
from ..plants.mujoco import mujoco_integrator
from ..sim import sweep
from ..sim.engines.mujoco import simulate_mujoco
from ..sim.measurement import Measurement
from ..sim.metrics import period_index
from ..sim.period_stats import PeriodStats
from ..sim.simulation import SimulationResult
from ..sim.trajectories import PaperTrajectory, SinusoidTrajectory
from .config import ExperimentConfig, load_config

__all__ = [
    "Setup", "Variant", "Outcome", "build_setup", "build_fuzzy", "build_baselines", "run", "run_outcomes",
    "paper_variants", "SCENARIOS", "evaluate", "resolve_device", "draw_generator", "seeds_of", "EVAL_SEED_LIMIT",
    "one_thread", "baseline_seeds", "ROBOT_SPREAD", "SAMPLED",
]

PERIOD = PaperTrajectory.period  # s, the paper trajectory's (Sec. 6)
INF = float("inf")

#: Evaluation seeds are ``0 … EVAL_SEED_LIMIT − 1``; tuning draws from ``EVAL_SEED_LIMIT`` on.
EVAL_SEED_LIMIT = 100_000
#: The kinds of random draw of one seed (:func:`draw_generator`).
ROBOT, LSQ, CONSEQUENTS, MEASUREMENT = range(4)


def draw_generator(seed: int, purpose: int) -> torch.Generator:
    """The generator of draw kind ``purpose`` (:data:`ROBOT`, :data:`LSQ`, :data:`CONSEQUENTS`,
    :data:`MEASUREMENT`) of seed ``seed``: ``manual_seed(4 · seed + purpose)``, so that every
    (seed, kind) pair has its own stream and different seeds never share one."""
    if seed < 0:
        raise ConfigError(f"seeds must be >= 0, got {seed}")
    return torch.Generator().manual_seed(4 * int(seed) + purpose)


def seeds_of(cfg: ExperimentConfig) -> list[int]:
    """The seeds of a config's elements: ``cfg.seed, …, cfg.seed + cfg.batch − 1``."""
    return list(range(cfg.seed, cfg.seed + cfg.batch))


@contextlib.contextmanager
def one_thread():
    """One intra-op thread inside the block (small dense solves: on this shared 2-core machine a
    second thread made a 544×544 solve 50× slower)."""
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        yield
    finally:
        torch.set_num_threads(before)


def resolve_device(name: str) -> torch.device:
    """``"auto"`` → cuda where present, else cpu; ``"cuda"`` without CUDA is a ``ConfigError``."""
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    if name == "cuda" and not torch.cuda.is_available():
        raise ConfigError("device='cuda' was asked for but torch.cuda.is_available() is False")
    return torch.device(name)


@dataclass
class Setup:
    """What every controller of one experiment shares."""

    cfg: ExperimentConfig
    dtype: torch.dtype
    device: torch.device
    robot: torch.nn.Module  # the true plant, batch () or (B,)
    nominal: torch.nn.Module  # nominal model (LS init, computed torque)
    trajectory: torch.nn.Module
    q0: torch.Tensor  # (n,)
    t_end: float
    events: list

    @property
    def n(self) -> int:
        return self.robot.n

    def initial_state(self, B: int) -> tuple[torch.Tensor, torch.Tensor]:
        q0 = self.q0.expand(B, self.n).clone()
        return q0, torch.zeros_like(q0)


def _planar3_parameters(nominal: bool) -> dict:
    """The 3-link arm used for the n = 3 scenario: Sec. 6's links plus a light third one."""
    masses, armature = [0.5, 6.35, 1.0], [5.0, 5.0, 5.0]
    if nominal:  # the same relative errors as Sec. 6's nominal model
        masses, armature = [0.48, 6.30, 0.96], [4.8, 5.1, 4.9]
    return dict(masses=masses, lengths=[1.0, 0.8, 0.6], armature=armature)


def _trajectory(cfg: ExperimentConfig, factory) -> torch.nn.Module:
    pi = math.pi
    if cfg.robot == "planar3":  # three joints, period 8 s
        return SinusoidTrajectory(
            amplitude=[[pi / 12, 0.0], [0.4, 0.2], [0.3, 0.0]], omega=[[0.5 * pi, 0.25 * pi]] * 3,
            phase=[[0.0, 0.0], [pi / 2, pi / 2], [0.3, 0.0]], offset=[0.0, 0.6, 0.0], **factory,
        )
    if cfg.trajectory == "unseen":  # other amplitudes, frequencies and offsets; same 8 s period
        return SinusoidTrajectory(
            amplitude=[[0.35, 0.1], [0.3, 0.25]], omega=[[0.25 * pi, 0.75 * pi], [0.5 * pi, 0.75 * pi]],
            phase=[[0.0, 1.0], [0.5, 0.0]], offset=[0.2, 0.6], **factory,
        )
    return PaperTrajectory(**factory)


def build_setup(cfg: ExperimentConfig) -> Setup:
    """Plant (true, possibly sampled ±``uncertainty``), nominal model, trajectory, q(0), events."""
    dtype = getattr(torch, cfg.dtype)
    device = resolve_device(cfg.device)
    factory = {"dtype": dtype, "device": device}
    disturbance = "paper" if cfg.disturbance == "paper" else None
    if cfg.robot == "planar3":
        if disturbance is not None:
            raise ConfigError("the paper disturbance is defined for two links; use disturbance='none' with planar3")
        robot = PlanarArm(3, **_planar3_parameters(False), **factory)
        nominal = PlanarArm(3, **_planar3_parameters(True), **factory)
    else:
        robot = TwoLinkArm.paper_true(cfg.robot, disturbance=disturbance, **factory)
        nominal = TwoLinkArm.paper_nominal(cfg.robot, **factory)
    if cfg.uncertainty > 0:
        robot = _sample_robots(robot, seeds_of(cfg), cfg.uncertainty)
    trajectory = _trajectory(cfg, factory)
    q0 = trajectory(0.0).q if cfg.q0 is None else torch.tensor(cfg.q0, **factory)
    if q0.shape != (robot.n,):
        raise ConfigError(f"q0 must have {robot.n} entries for robot {cfg.robot!r}, got {cfg.q0!r}")
    t_end = cfg.periods * PERIOD
    events = []
    if cfg.payload_factor != 1.0:
        t_pay = t_end / 2 if cfg.payload_time is None else cfg.payload_time
        factor = cfg.payload_factor
        events.append((t_pay, lambda r: r.set_parameters(masses=r.masses * _last_mass_factor(r, factor))))
    return Setup(cfg, dtype, device, robot, nominal, trajectory, q0, t_end, events)


def _sample_robots(robot, seeds: list[int], rel: float):
    """One robot per seed with ±``rel`` parameter errors (each from its seed's ROBOT draws), batch ``(len(seeds),)``."""
    parts = [robot.sample_uncertain(1, rel=rel, generator=draw_generator(s, ROBOT)) for s in seeds]
    new = parts[0]
    for name in (*type(robot)._BUFFERS, "g0"):
        new._buffers[name] = torch.cat([p._buffers[name] for p in parts])
    new.batch_shape = torch.Size((len(seeds), *new.batch_shape[1:]))
    return new


def _last_mass_factor(robot, factor: float) -> torch.Tensor:
    """``(1, …, 1, factor)``: the payload sits on the last link (m2 for the two-link arm)."""
    f = torch.ones(robot.n, dtype=robot.masses.dtype, device=robot.masses.device)
    f[-1] = factor
    return f


@dataclass
class Variant:
    """One group of elements of the batched fuzzy controller."""

    label: str
    rho: float
    weights: list  # R, (n, 2 + n); all inf = no adaptation
    init: str = "random"  # "random" c_u(0) (Sec. 6), "prior" (θ_c from −f0) or "zero" (ablation)
    d0: float | None = None  # dead-zone size; None = cfg.d0 (variants with different d0: d0 per element, numba)


def paper_variants(cfg: ExperimentConfig, *, ablation: bool = False, prior: bool = False) -> list[Variant]:
    """Variants for the configured ρ list (Fig. 4), optionally the ablation and the prior-knowledge init."""
    n = cfg.n
    weights = cfg.adaptation_weights
    if weights is None:
        if n != 2:
            raise ConfigError("adaptation_weights must be given for robots with n != 2 (the paper gives R for n = 2)")
        weights = paper_adaptation_weights(n)
    weights = [[float(w) for w in row] for row in weights]
    kp, kv = cfg.gains
    out = []
    for rho in cfg.rhos:
        used = resolve_rho(float(rho), kp, kv, cfg.q_weight, infeasible=cfg.infeasible_rho)
        label = f"fuzzy ρ={rho:g}" + (f" (run at {used:.4g} = 1.05 γ*)" if used != rho else "")
        out.append(Variant(label, used, weights, "random"))
    if prior:
        out.append(Variant("fuzzy + prior f0", out[-1].rho, weights, "prior"))
    if ablation:
        out.append(Variant("no learning (LS D, F = 0)", out[-1].rho, [[INF] * (2 + n)] * n, "zero"))
    return out


def build_fuzzy(setup: Setup, variants: list[Variant], per_variant: int | None = None) -> AdaptiveFuzzyController:
    """One batched controller: ``per_variant`` (default ``cfg.batch``) elements for each variant, in order.

    Element ``j`` of every variant is seed ``cfg.seed + j`` (module docstring): its own
    least-squares sample points give its initial ``ω`` and ``C`` (eq. 28), and ``θ_c(0)`` is
    that seed's random ``c_u(0)`` (Sec. 6), the nominal ``−f0`` fit, or 0 (the ablation).
    """
    cfg = setup.cfg
    k = cfg.batch if per_variant is None else per_variant
    B = k * len(variants)
    rho = torch.tensor([v.rho for v in variants for _ in range(k)], dtype=torch.float64)
    weights = torch.tensor([v.weights for v in variants for _ in range(k)], dtype=torch.float64)
    d0s = sorted({cfg.d0 if v.d0 is None else float(v.d0) for v in variants})
    d0 = d0s[0] if len(d0s) == 1 else torch.tensor(  # one number where all agree, else one per element
        [cfg.d0 if v.d0 is None else v.d0 for v in variants for _ in range(k)], dtype=torch.float64)
    common = dict(normalize=cfg.normalize, gains=tuple(cfg.gains), q_weight=cfg.q_weight,
                  radius=cfg.radius, eps_star=cfg.eps_star, symmetric=cfg.symmetric, validate=False,
                  dtype=setup.dtype, device=setup.device)
    c = AdaptiveFuzzyController(setup.n, batch_shape=(B,), rho=rho, adaptation_weights=weights, d0=d0, **common)
    one = AdaptiveFuzzyController(setup.n, rho=variants[0].rho, adaptation_weights=weights[0], d0=d0s[0], **common)
    fit_f = any(v.init == "prior" for v in variants)
    r = cfg.consequent_range  # c_u(0) uniform in (−r, r), as randomize_consequents_ draws it
    omega, bias, prior, draw = [], [], [], []
    for j in range(k):
        seed = cfg.seed + j
        with one_thread():
            one.initialize_least_squares_(
                setup.nominal, setup.trajectory, period=PERIOD, trajectory_samples=cfg.trajectory_samples,
                region_samples=cfg.region_samples, bias=cfg.bias, ridge=cfg.ridge, fit_f=fit_f,
                generator=draw_generator(seed, LSQ))
        omega.append(one.defuzzification.omega.detach().clone())
        bias.append(one.defuzzification.bias.detach().clone())
        prior.append(one.implication.theta_c.detach().clone())
        u = torch.rand((setup.n, c.m), generator=draw_generator(seed, CONSEQUENTS), dtype=torch.float64)
        draw.append((-r + 2 * r * u).to(setup.dtype))
    omega, bias, prior = torch.stack(omega), torch.stack(bias), torch.stack(prior)
    draw = torch.stack(draw).to(setup.device)
    with torch.no_grad():
        tc = c.implication.theta_c
        for i, v in enumerate(variants):
            s = slice(i * k, (i + 1) * k)
            c.defuzzification.omega[s] = omega
            c.defuzzification.bias[s] = bias
            if v.init == "random":
                tc[s] = draw
            elif v.init == "zero":
                tc[s] = 0.0
            elif v.init == "prior":
                tc[s] = prior
            else:
                raise ConfigError(f"unknown variant init {v.init!r}; choose 'random', 'prior' or 'zero'")
    return c


def build_baselines(setup: Setup, names=("pd", "ct_nominal", "ct_true", "slotine_li"), *,
                    batched: bool = False) -> ControllerBank:
    """The baselines side by side, ``cfg.batch`` elements each (see :mod:`neurofuzzy.control.baselines`).

    ``batched``: every member gets ``batch_shape (cfg.batch,)`` (``ControlStep``, the MuJoCo engine's
    path, needs one element per robot); otherwise PD and computed torque are one controller that
    broadcasts over the elements."""
    cfg = setup.cfg
    kp, kv = cfg.gains
    k = cfg.batch
    bs = {"batch_shape": (k,)} if batched else {}
    makers: dict[str, Callable[[], torch.nn.Module]] = {
        "pd": lambda: PDController(setup.n, dtype=setup.dtype, device=setup.device, **bs),
        "ct_nominal": lambda: ComputedTorqueController(setup.nominal, kp, kv, **bs),
        # A copy: the controller knows the true parameters at t = 0, not a later payload change.
        "ct_true": lambda: ComputedTorqueController(copy.deepcopy(setup.robot), kp, kv, **bs),
        "slotine_li": lambda: SlotineLiController(setup.nominal, batch_shape=(k,)),
    }
    labels = {"pd": "PD (no model)", "ct_nominal": "computed torque, nominal model",
              "ct_true": "computed torque, true model", "slotine_li": "Slotine–Li adaptive"}
    unknown = [n for n in names if n not in makers]
    if unknown:
        raise ConfigError(f"unknown baseline(s) {unknown}; choose from {sorted(makers)}")
    if setup.n != 2:
        names = [n for n in names if n != "slotine_li"]  # its regressor is two-link only
    return ControllerBank({labels[n]: makers[n]() for n in names}, [k] * len(names))


def run(setup: Setup, controller, *, B: int, adapt: bool = True, t0: float = 0.0, t_end: float | None = None,
        state=None, progress=None, robot=None, engine: str | None = None) -> SimulationResult:
    """Simulate ``B`` elements of ``controller`` on (a copy of) the setup's plant.

    ``engine`` defaults to ``cfg.engine`` for the fuzzy controller and to ``"auto"`` for anything
    else (the baseline bank: the numba engine on the CPU).

    ``robot`` defaults to a fresh deep copy of ``setup.robot`` (so payload events of one
    run do not leak into another); a sampled plant of batch ``cfg.batch`` is tiled to ``B``.
    """
    cfg = setup.cfg
    if robot is None:
        robot = _tile_robot(setup.robot, B)
    q0, qd0 = setup.initial_state(B)
    kw = dict(q0=q0, qd0=qd0, t0=t0) if state is None else state
    engine = engine or (cfg.engine if isinstance(controller, AdaptiveFuzzyController) else "auto")
    with few_threads(B, setup.device, engine):
        return sweep.simulate(  # sharded where a sweep is active (neurofuzzy.sim.sweep.using)
            robot, controller, setup.trajectory, t_end=setup.t_end if t_end is None else t_end, dt=cfg.dt,
            control_period=cfg.control_period, integrator=cfg.integrator, adapt=adapt,
            record_every=cfg.record_every, events=setup.events, progress=progress, engine=engine, **kw,
        )


@contextlib.contextmanager
def few_threads(B: int, device: torch.device, engine: str, small: int = 64):
    """One intra-op CPU thread while ``engine`` simulates ``B ≤ small`` elements, then restore.

    With a handful of robots every tensor is tiny and a torch engine's step is bound by per-op
    overhead; a second thread only adds synchronisation (measured ~1.2× slower here).
    ``engine="numba"`` is left alone: it spreads the robots over threads by the work of each
    segment (at most torch's thread count: ``numba_engine.MIN_ROBOT_STEPS_PER_THREAD``).
    """
    if device.type != "cpu" or B > small or engine == "numba":
        yield
        return
    with one_thread():
        yield


def _tile_robot(robot, B: int):
    new = copy.deepcopy(robot)
    bs = tuple(getattr(robot, "batch_shape", ()))
    if bs and bs[0] != B:
        reps = B // bs[0]
        if reps * bs[0] != B:
            raise ConfigError(f"cannot tile a plant batch of {bs[0]} to {B} elements")
        for name, buf in list(new._buffers.items()):
            if buf is not None and buf.dim() >= 1 and buf.shape[0] == bs[0]:
                new._buffers[name] = buf.repeat(reps, *([1] * (buf.dim() - 1)))
        new.batch_shape = torch.Size((B, *bs[1:]))
    return new


@dataclass
class Outcome:
    """One entry of a scenario's table: a controller over its seeds, from every control step.

    Shape: ``S`` seeds; ``stats``: :class:`~neurofuzzy.sim.period_stats.PeriodStats` of ``S``
    elements, periods of ``stats.period`` seconds; ``diverged``, ``diverged_step`` (control
    step from t = 0, −1 if never), ``diverged_reason``: ``(S,)``; ``record``: ``{"t": (T,),
    "e", "ed", "u": (T, S, n)}`` of the first ``keep_until`` seconds, every ``keep_every``-th
    control step (figures), or None; ``extra``: scenario-specific measurements (JSON values);
    ``perturbed``: the same entry rerun with θ(0) perturbed (``run_outcomes(perturb=…)``), its
    ``extra["perturb"]`` the relative size, or None.
    """

    seeds: list
    stats: PeriodStats
    diverged: torch.Tensor
    diverged_step: torch.Tensor
    diverged_reason: torch.Tensor
    record: dict | None = None
    extra: dict = dataclasses.field(default_factory=dict)
    perturbed: "Outcome | None" = None

    def select(self, s: slice, seed0: int) -> "Outcome":
        """Elements ``s``, as seeds ``seed0, seed0 + 1, …``."""
        rec = None if self.record is None else {k: (v if k == "t" else v[:, s]) for k, v in self.record.items()}
        twin = None if self.perturbed is None else self.perturbed.select(s, seed0)
        return Outcome(list(range(seed0, seed0 + (s.stop - s.start))), self.stats.rows(s), self.diverged[s],
                       self.diverged_step[s], self.diverged_reason[s], rec, dict(self.extra), twin)


#: Bytes of recording one simulate call of :func:`run_outcomes` may hold while it keeps rows for figures.
RECORD_BYTES = 192 * 2 ** 20


def run_outcomes(setup: Setup, controller, groups: dict[str, slice], *, window: float = PERIOD,
                 t_end: float | None = None, keep_until: float = 0.0, keep_every: int = 10, robot=None,
                 observe_at: tuple = (), observe=None, adapt: bool = True, sensing: dict | None = None,
                 u_max=None, perturb: float = 0.0) -> dict[str, Outcome]:
    """Simulate every element of ``controller`` as one batch and return one :class:`Outcome` per
    group of elements (``label → slice``; element ``j`` of a group is seed ``cfg.seed + j``).

    The statistics are ``simulate``'s own, from every control step (``stats_period=window``;
    the ``"auto"`` engine, numba on the CPU). The run is cut into calls (resumed, so the same
    run as one call) only where it must be: at ``keep_until`` (rows kept for figures before it,
    in calls of at most :data:`RECORD_BYTES`), and at each time of ``observe_at``, where
    ``observe(t)`` is called (e.g. to copy the adapted parameters).

    ``sensing`` (``q_sigma``, ``qd_sigma``, ``q_step``, ``delay``: see
    :class:`~neurofuzzy.sim.measurement.Measurement`) gives the controller a measured state; element
    ``j`` of each group draws its noise from seed ``cfg.seed + j`` (``Measurement.from_seed``), so
    the same seed sees the same noise in every entry. ``u_max`` saturates the torque (N m).

    ``perturb > 0``: a copy of the controller taken before the run, its θ(0) perturbed by
    ``perturb`` relative (:func:`neurofuzzy.experiments.perturbation.perturb_theta_`, element ``j``
    of a group from seed ``cfg.seed + j``), runs the same run again on a fresh plant (no record,
    no ``observe``); each group with an adaptive element gets it as :attr:`Outcome.perturbed`.
    """
    cfg = setup.cfg
    B = max(g.stop for g in groups.values())
    fresh = robot
    robot = _tile_robot(setup.robot, B) if robot is None else robot
    seeds = [0] * B
    for g in groups.values():
        seeds[g] = [cfg.seed + j for j in range(g.stop - g.start)]
    twin = twin_robot = None
    if perturb:
        from .perturbation import perturb_theta_

        twin = copy.deepcopy(controller)
        mask = perturb_theta_(twin, seeds, perturb)
        twin_robot = _tile_robot(setup.robot, B) if fresh is None else copy.deepcopy(fresh)
    extra = {} if u_max is None else {"u_max": u_max}
    if sensing:
        keys = torch.cat([Measurement.from_seed(sd, 1).keys for sd in seeds])
        extra["measurement"] = Measurement(keys, **sensing)
    run_kw = dict(B=B, t_end=setup.t_end if t_end is None else t_end, window=window, adapt=adapt, extra=extra)
    whole = _simulate_outcome(setup, controller, robot, keep_until=keep_until, keep_every=keep_every,
                              observe_at=observe_at, observe=observe, **run_kw)
    if twin is not None and bool(mask.any()):
        whole.perturbed = _simulate_outcome(setup, twin, twin_robot, **run_kw)
        whole.perturbed.extra["perturb"] = perturb
    out = {}
    for label, g in groups.items():
        o = whole.select(g, cfg.seed)
        if o.perturbed is not None and not bool(mask[g].any()):
            o.perturbed = None
        out[label] = o
    return out


def _simulate_outcome(setup: Setup, controller, robot, *, B: int, t_end: float, window: float, adapt: bool, extra: dict,
                      keep_until: float = 0.0, keep_every: int = 10, observe_at: tuple = (),
                      observe=None) -> Outcome:
    """One run of :func:`run_outcomes` (its docstring): every element, as one :class:`Outcome` (seeds unset)."""
    cfg = setup.cfg
    cp = cfg.control_period
    total = math.floor(t_end / cp + 1e-9)
    itemsize = torch.finfo(setup.dtype).bits // 8
    rec_steps = max(keep_every, RECORD_BYTES // (B * (7 * setup.n + 4) * itemsize) * keep_every)
    cuts = {round(t / cp) for t in observe_at if 0 < t < t_end}
    keep_steps = min(total, round(keep_until / cp))
    cuts |= set(range(rec_steps, keep_steps, rec_steps)) | ({keep_steps} if 0 < keep_steps < total else set())
    bounds = [0, *sorted(c for c in cuts if 0 < c < total), total]
    q0, qd0 = setup.initial_state(B)
    state, stats, kept = dict(q0=q0, qd0=qd0, t0=0.0), None, []
    div_step = torch.full((B,), -1, dtype=torch.int64)
    reason = torch.zeros(B, dtype=torch.int64)
    for a, b in zip(bounds[:-1], bounds[1:]):
        recording = a < keep_steps
        every = keep_every if recording else max(1, b - a)
        t1 = t_end if b == total else b * cp
        with few_threads(B, setup.device, "auto"):
            res = sweep.simulate(robot, controller, setup.trajectory, t_end=t1, dt=cfg.dt, control_period=cp,
                                 integrator=cfg.integrator, adapt=adapt, events=setup.events, engine="auto",
                                 record_every=every, stats_period=window, **extra, **state)
        stats = res.stats if stats is None else stats.combine(res.stats)
        if recording:
            kept.append({"t": res.t, **{k: getattr(res, k).cpu() for k in ("e", "ed", "u")}})
        new = res.diverged.cpu() & (div_step < 0)
        div_step = torch.where(new, res.diverged_step.cpu() + a, div_step)
        reason = torch.where(new, res.diverged_reason.cpu(), reason)  # later calls say FROZEN_ON_ENTRY
        state = res.resume_kwargs()
        if observe is not None and b in {round(t / cp) for t in observe_at}:
            observe(b * cp)
    record = None
    if kept:
        record = {k: torch.cat([p[k] for p in kept], 0) for k in kept[0]}
        keep = record["t"] < keep_until
        record = {k: v[keep] for k, v in record.items()}
    return Outcome([], stats.rows(slice(0, B)), res.diverged.cpu(), div_step, reason, record)


# ---------------------------------------------------------------------------- scenarios
def _fuzzy_groups(variants: list[Variant], k: int) -> dict[str, slice]:
    return {v.label: slice(i * k, (i + 1) * k) for i, v in enumerate(variants)}


def baseline_seeds(cfg: ExperimentConfig, sensing: dict | None = None) -> int:
    """Elements of each baseline: ``cfg.batch``, or 1 where no seed changes a baseline's run (the
    plant is not sampled and nothing is measured with noise): that entry is one run, not seeds."""
    noisy = bool(sensing) and any(sensing.get(key, 0) for key in ("q_sigma", "qd_sigma", "q_step"))
    return cfg.batch if cfg.uncertainty > 0 or noisy else 1


def _deterministic(runs: dict[str, Outcome], labels) -> dict[str, Outcome]:
    """Mark the one-run entries ``labels`` (``extra["deterministic"]``: the table says "1 run")."""
    for label in labels:
        runs[label].extra["deterministic"] = True
    return runs


def _groups(setup: Setup, variants: list[Variant], baselines=True, k=None, **options) -> dict[str, Outcome]:
    k = setup.cfg.batch if k is None else k
    fuzzy = build_fuzzy(setup, variants, k)
    runs = run_outcomes(setup, fuzzy, _fuzzy_groups(variants, k), **options)
    if baselines:
        kb = baseline_seeds(setup.cfg)
        cfg_b = dataclasses.replace(setup.cfg, batch=kb)
        bank = build_baselines(dataclasses.replace(setup, cfg=cfg_b), baselines if isinstance(baselines, tuple) else
                               ("pd", "ct_nominal", "ct_true", "slotine_li"))
        groups = {label: slice(i * kb, (i + 1) * kb) for i, label in enumerate(bank.labels)}
        runs.update(run_outcomes(setup, bank, groups, **options))
        if kb == 1 and k > 1:
            _deterministic(runs, bank.labels)
    return runs


def scenario_paper(cfg: ExperimentConfig, options: dict, **_) -> dict[str, Outcome]:
    """Sec. 6 as printed: paper gravity, the paper's R, ρ ∈ {0.01 (→ 1.05 γ*), 0.5}."""
    setup = build_setup(cfg)
    return _groups(setup, paper_variants(cfg, ablation=True), **options)


def _drift(theta: torch.Tensor, theta0: torch.Tensor) -> torch.Tensor:
    """``|θ − θ(0)| / |θ(0)|`` per element over every joint's block. Shape: ``(B, n, K, m)`` → ``(B,)``."""
    return (theta - theta0).flatten(1).norm(dim=1) / theta0.flatten(1).norm(dim=1)


def scenario_paper_long(cfg: ExperimentConfig, options: dict, **_) -> dict[str, Outcome]:
    """The paper scenario as a learning curve: both ρ and the ablation over ``cfg.periods`` (500).

    Each entry's ``extra`` records the two measurements behind "the ρ lines coincide":
    ``theta_drift`` — per seed, ``|θ − θ(0)| / |θ(0)|`` after period 10 and at the end — and
    ``bTP`` — ``bᵀP_i`` per joint, the row of ``P`` that turns the error into ``s``.
    """
    setup = build_setup(cfg)
    variants = paper_variants(cfg, ablation=True)
    k = cfg.batch
    fuzzy = build_fuzzy(setup, variants)
    theta0 = fuzzy.theta
    early = {}
    at = 10 * PERIOD  # the drift after period 10 (the docstring's first measurement)

    def observe(t):
        early["theta"] = fuzzy.theta

    runs = run_outcomes(setup, fuzzy, _fuzzy_groups(variants, k), observe_at=(at,), observe=observe, **options)
    end = _drift(fuzzy.theta, theta0)
    mid = _drift(early["theta"], theta0) if early else None
    for i, v in enumerate(variants):
        s = slice(i * k, (i + 1) * k)
        drift = {"end": end[s].tolist()}
        if mid is not None:
            drift["10"] = mid[s].tolist()
        runs[v.label].extra.update(theta_drift=drift, bTP=fuzzy.P[i * k, :, 1, :].tolist())
    return runs


def scenario_bias(cfg: ExperimentConfig, options: dict, **_) -> dict[str, Outcome]:
    """C = 1 (``bias="paper"``) against C = mean G0 (``bias="mean"``) on the paper and physical plants.

    The same seeds (LS points, c_u(0)) run with each bias; each ``C = 1`` entry's ``extra``
    records ``bias_difference``: per seed, ``max_t |e_{C=1}(t) − e_{mean}(t)|`` over joints and
    the same relative to ``max_t |e_{mean}(t)|``, from every control step.
    """
    runs = {}
    for robot, preset in (("paper", "paper"), ("physical", "physical")):
        base = dataclasses.replace(cfg, **{k: v for k, v in load_config(preset).to_dict().items()
                                           if k in ("robot", "adaptation_weights")})
        records = {}
        for bias in ("mean", "paper"):
            c = dataclasses.replace(base, bias=bias)
            setup = build_setup(c)
            variant = paper_variants(c)[-1]
            label = f"{robot} plant, {variant.label}, C = " + ("mean G0" if bias == "mean" else "1")
            fuzzy = build_fuzzy(setup, [variant])
            out = run_outcomes(setup, fuzzy, {label: slice(0, c.batch)},
                               **{**options, "keep_until": setup.t_end, "keep_every": 1})
            runs.update(out)
            records[bias] = (label, out[label].record["e"])
        (_, e_mean), (label, e_one) = records["mean"], records["paper"]
        diff = (e_one - e_mean).abs().amax(0).amax(-1)  # (S,)
        scale = e_mean.abs().amax(0).amax(-1)
        runs[label].extra["bias_difference"] = {"max_abs": diff.tolist(), "relative": (diff / scale).tolist()}
    for o in runs.values():
        o.record = None
    return runs


def scenario_physical(cfg: ExperimentConfig, options: dict, **_) -> dict[str, Outcome]:
    """``physical`` gravity (g0 = 9.81) with our adaptation gains; prior-knowledge init too."""
    setup = build_setup(cfg)
    return _groups(setup, paper_variants(cfg, ablation=True, prior=True), **options)


def scenario_payload(cfg: ExperimentConfig, options: dict, **_) -> dict[str, Outcome]:
    """``physical`` with m2 multiplied by ``payload_factor`` (2) half-way through."""
    setup = build_setup(cfg)
    return _groups(setup, paper_variants(cfg, ablation=True), **options)


def _train_seeds(cfg: ExperimentConfig) -> AdaptiveFuzzyController:
    """The physical config trained on the paper trajectory, one element per seed of ``cfg``."""
    train_cfg = dataclasses.replace(cfg, trajectory="paper")
    setup = build_setup(train_cfg)
    trained = build_fuzzy(setup, paper_variants(train_cfg)[-1:], cfg.batch)
    n_steps = math.floor(setup.t_end / cfg.control_period + 1e-9)
    q0, qd0 = setup.initial_state(cfg.batch)
    with few_threads(cfg.batch, setup.device, cfg.engine):
        sweep.simulate(_tile_robot(setup.robot, cfg.batch), trained, setup.trajectory, q0, qd0, t_end=setup.t_end,
                       dt=cfg.dt, control_period=cfg.control_period, integrator=cfg.integrator,
                       record_every=max(1, n_steps), events=setup.events, engine=cfg.engine)
    return trained


def scenario_unseen(cfg: ExperimentConfig, options: dict, trained: AdaptiveFuzzyController | None = None,
                    trained_cfg: ExperimentConfig | None = None, **_) -> dict[str, Outcome]:
    """A controller trained on the paper trajectory, on an unseen one: adaptation frozen and on.

    ``trained`` comes from a checkpoint (``eval --checkpoint``: one controller, so the two
    trained rows have one seed, ``cfg.seed``, and its robot) or, without one, from a training run of
    ``trained_cfg`` (the physical config on the paper trajectory, same seeds, so the same sampled
    robots) done here, one trained element per seed.
    """
    setup = build_setup(cfg)
    k = 1 if trained is not None else cfg.batch
    own = setup if k == cfg.batch else build_setup(dataclasses.replace(cfg, batch=k))  # the trained rows' robots
    if trained is None:
        trained = _train_seeds(dataclasses.replace(trained_cfg or cfg, batch=cfg.batch, seed=cfg.seed))
    theta = trained.state_dict()
    base = paper_variants(cfg)[-1]
    frozen = Variant("trained, adaptation frozen", base.rho, [[INF] * (2 + setup.n)] * setup.n, "random")
    adapting = Variant("trained, adaptation on", base.rho, base.weights, "random")
    fuzzy = build_fuzzy(own, [frozen, adapting], k)
    with torch.no_grad():  # both variants start from the trained element of their seed
        for name in ("implication.theta_c", "implication.alpha", "defuzzification.omega", "defuzzification.bias"):
            dst = fuzzy.get_parameter(name) if "bias" not in name else fuzzy.get_buffer(name)
            src = theta[name][:k].to(dst)
            dst.copy_(torch.cat([src, src]))
    runs = run_outcomes(own, fuzzy, _fuzzy_groups([frozen, adapting], k), **options)
    runs.update(_groups(setup, [Variant("fresh fuzzy (untrained)", base.rho, base.weights, "random"),
                                paper_variants(cfg, ablation=True)[-1]], baselines=("ct_nominal",), **options))
    return runs


def scenario_montecarlo(cfg: ExperimentConfig, options: dict, **_) -> dict[str, Outcome]:
    """``cfg.batch`` robots with ±``uncertainty`` inertial error and their own random c_u(0), one batch."""
    setup = build_setup(cfg)
    variants = paper_variants(cfg, ablation=True)
    return _groups(setup, variants, baselines=("ct_nominal",), **options)


def scenario_three_link(cfg: ExperimentConfig, options: dict, **_) -> dict[str, Outcome]:
    """The same code at n = 3: 4^6 = 4096 rules."""
    setup = build_setup(cfg)
    return _groups(setup, paper_variants(cfg, ablation=True), baselines=("pd", "ct_nominal"), **options)


def _stats_from_record(res: SimulationResult, period: float) -> PeriodStats:
    """:class:`~neurofuzzy.sim.period_stats.PeriodStats` of a run recorded at **every** control step
    (``record_every=1``), for plants that ``simulate``'s engines do not run (MuJoCo). The law's
    per-joint quantities come from the recorded per-element diagnostics: ``theta_max`` is the
    largest ``|θ_i|`` over the joints on every joint, ``projecting`` counts on joint 1.
    """
    idx = period_index(res.t.to(torch.float64), period)
    first = int(idx[0])
    idx = idx - first
    P = int(idx[-1]) + 1
    B, n = res.e.shape[1], res.e.shape[2]
    st = PeriodStats.zeros(period, first, B, P, n)
    live = torch.ones(res.e.shape[:2], dtype=torch.bool)
    if bool(res.diverged.any()):  # rows after an element froze do not count
        step = torch.arange(res.e.shape[0])[:, None]
        live = ~res.diverged[None] | (step <= res.diverged_step[None])
    e, u = res.e.to(torch.float64) * live[..., None], res.u.to(torch.float64) * live[..., None]
    for p in range(P):
        rows = idx == p
        st.steps[:, p] = live[rows].sum(0)
        st.e_sq[:, p], st.u_sq[:, p] = e[rows].square().sum(0), u[rows].square().sum(0)
        st.e_max[:, p], st.u_peak[:, p] = e[rows].abs().amax(0), u[rows].abs().amax(0)
        d = res.diagnostics
        if "in_dead_zone" in d:
            adaptive = d["theta_norm"][rows] > 0  # rows of adaptive elements (non-adaptive ones record 0)
            st.law_steps[:, p] = (adaptive & live[rows]).sum(0)
            st.dead_zone[:, p] = (d["in_dead_zone"][rows] & adaptive & live[rows]).sum(0)
            st.projecting[:, p, 0] = (d["projecting"][rows] & live[rows]).sum(0)
            st.theta_max[:, p] = d["theta_norm"][rows].to(torch.float64).amax(0)[:, None]
    return st


def scenario_mujoco(cfg: ExperimentConfig, options: dict, **_) -> dict[str, Outcome]:
    """The physical scenario's controllers on the MuJoCo model of the same arm (:mod:`.mujoco_plant`),
    driven through ``ControlStep``. The fuzzy entries run over the seeds; the baselines, which no
    seed changes on the one (unsampled) plant, run once (seed count 1) unless the plant is sampled.
    The run goes one period at a time, recorded at every step and reduced
    (:func:`_stats_from_record`), so memory stays bounded."""
    integrator = mujoco_integrator(cfg.integrator)
    setup = build_setup(cfg)
    k = cfg.batch
    k_base = baseline_seeds(cfg)
    variants = paper_variants(cfg, ablation=True, prior=True)
    bank = build_baselines(dataclasses.replace(setup, cfg=dataclasses.replace(cfg, batch=k_base)), batched=True)
    controller = ControllerBank({"_fuzzy": build_fuzzy(setup, variants, k), **dict(zip(bank.labels, bank.members))},
                                [k * len(variants)] + [k_base] * len(bank.labels))
    sizes = [k] * len(variants) + [k_base] * len(bank.labels)
    labels = [v.label for v in variants] + list(bank.labels)
    B = sum(sizes)
    robot = _tile_robot(setup.robot, B)  # a sampled plant (batch k) is tiled: every entry sees the same k robots
    q0, qd0 = setup.initial_state(B)
    state, stats, cp = dict(q0=q0, qd0=qd0, t0=0.0), None, cfg.control_period
    div_step = torch.full((B,), -1, dtype=torch.int64)
    reason = torch.zeros(B, dtype=torch.int64)
    window = options.get("window", PERIOD)
    done, total = 0, math.floor(setup.t_end / cp + 1e-9)
    per = max(1, round(window / cp))
    while done < total:
        b = min(total, done + per)
        res = simulate_mujoco(robot, controller, setup.trajectory, t_end=setup.t_end if b == total else b * cp,
                              dt=cfg.dt, control_period=cp, integrator=integrator, record_every=1,
                              events=setup.events, **state)
        if res.n_steps == 0:  # the float chunk ends rounded a step short: simulate's own count is complete
            break
        part = _stats_from_record(res, window)
        stats = part if stats is None else stats.combine(part)
        new = res.diverged & (div_step < 0)
        div_step = torch.where(new, res.diverged_step + done, div_step)
        reason = torch.where(new, res.diverged_reason, reason)
        state, done = res.resume_kwargs(), done + res.n_steps
    whole = Outcome([], stats, res.diverged.clone(), div_step, reason)
    out, start = {}, 0
    for label, size in zip(labels, sizes):
        out[label] = whole.select(slice(start, start + size), cfg.seed)
        start += size
    return _deterministic(out, bank.labels) if k_base == 1 < k else out


def noise_dead_zone(P: torch.Tensor, *, q_sigma: float = 0.0, qd_sigma: float = 0.0, q_step: float = 0.0,
                    k: float = 3.0) -> float:
    """d0 from the measurement noise: ``k`` standard deviations of ``|s|`` that the noise alone makes.

    With the error measured as ``e + ν``, the noise part of ``s_i = bᵀP_i ẽ_i`` is
    ``p_i,21 ν_q + p_i,22 ν_q̇``, of variance ``σ_s,i² = p_i,21² σ_q'² + p_i,22² σ_q̇²``, where
    ``σ_q'² = σ_q² + Δ²/12`` adds the encoder's rounding (uniform over one step Δ). The
    dead-zone tests ``|s| ≤ d0`` over all joints, so ``d0 = k · √(Σ_i σ_s,i²)``: with ``k = 3`` a
    robot tracking perfectly is inside the dead-zone at least 8/9 of the time whatever the noise's
    distribution (Markov's inequality on ``|s|²``), so the law stops learning from noise alone.
    (A delay adds no noise and is not counted.)

    Shape: ``P: (n, 2, 2)``.
    """
    var_q = q_sigma ** 2 + q_step ** 2 / 12.0
    p = P.to(torch.float64)[:, 1, :]  # bᵀP_i = (p21, p22) per joint
    return float(k * (p[:, 0].square() * var_q + p[:, 1].square() * qd_sigma ** 2).sum().sqrt())


def scenario_robust(cfg: ExperimentConfig, options: dict, sensing: dict | None = None, u_max=None,
                    **_) -> dict[str, Outcome]:
    """The physical scenario with a measured state (``sensing``) and/or a torque limit (``u_max``).

    Entries: the fuzzy controller with the default d0 and, where there is noise or quantisation,
    with d0 from :func:`noise_dead_zone`; the ablation; PD and computed torque (nominal model).
    Each fuzzy entry's ``extra["d0"]`` records the d0 it ran with.
    """
    setup = build_setup(cfg)
    base = paper_variants(cfg, ablation=True)
    fuzzy, ablation = base[-2], base[-1]
    variants = [fuzzy]
    noisy = sensing and any(sensing.get(key, 0) for key in ("q_sigma", "qd_sigma", "q_step"))
    if noisy:
        probe = AdaptiveFuzzyController(setup.n, rho=fuzzy.rho, adaptation_weights=fuzzy.weights,
                                        gains=tuple(cfg.gains), q_weight=cfg.q_weight, dtype=torch.float64)
        d0 = noise_dead_zone(probe.P, **{k: v for k, v in sensing.items() if k != "delay"})
        variants.append(dataclasses.replace(fuzzy, label=f"{fuzzy.label}, d0 = {d0:.3g} (3σ of the noise in s)", d0=d0))
    variants.append(ablation)
    k = cfg.batch
    opts = {**options, "sensing": sensing, "u_max": u_max}
    runs = run_outcomes(setup, build_fuzzy(setup, variants, k), _fuzzy_groups(variants, k), **opts)
    for v in variants[:-1]:
        runs[v.label].extra["d0"] = cfg.d0 if v.d0 is None else v.d0
    kb = baseline_seeds(cfg, sensing)
    bank = build_baselines(dataclasses.replace(setup, cfg=dataclasses.replace(cfg, batch=kb)), ("pd", "ct_nominal"))
    runs.update(run_outcomes(setup, bank, {label: slice(i * kb, (i + 1) * kb) for i, label in enumerate(bank.labels)},
                             **opts))
    return _deterministic(runs, bank.labels) if kb == 1 < k else runs


def rule_scaled_radius(n: int, labels: int = 4, radius_2: float = 2000.0) -> float:
    """The radius of ``M_θ`` for ``n`` joints that means what ``radius_2`` means for two.

    With normalised firing, ``F = θ_cᵀ ĝ`` is a convex combination of the rule consequents,
    so what a consequent *value* does is the same for any rule count ``m = labels^(2n)``; the
    norm ``|θ_i|`` of ``m`` values of a given size grows as ``√m``. So the radius scales as
    ``√m``: ``radius_2 · √(m / m_2)`` with ``m_2 = labels⁴`` (2000 → 8000 for n = 3, 32 000 for
    n = 4). c_u(0) keeps its per-rule range (−50, 50), so its norm scales the same way and the
    random start is the same fraction of the radius for every n.
    """
    return radius_2 * math.sqrt(labels ** (2 * n) / labels ** 4)


#: Seeds of every entry of the results tables (the Monte Carlo scenario has its 1000 robots).
SEEDS = 32
#: The plant's inertial uncertainty of the scenarios that sample one robot per seed: every mass and
#: rotor inertia times a factor uniform in ``[1 − 0.2, 1 + 0.2]`` (``PlanarArm.sample_uncertain``).
ROBOT_SPREAD = 0.2
#: Overrides of a scenario that compares on "seeds": ``SEEDS`` seeds, each its own sampled robot.
SAMPLED = {"batch": SEEDS, "uncertainty": ROBOT_SPREAD}

#: Scenario name → (runner, config preset, overrides). ``runner(cfg, options, trained=…, trained_cfg=…)``
#: returns label → :class:`Outcome`; ``options`` go to :func:`run_outcomes`.
#:
#: Which scenarios sample the plant: every one on the ``physical`` arm (and ``three_link``) draws seed
#: ``j``'s robot with ±:data:`ROBOT_SPREAD` inertial error (``montecarlo``: its preset's ±20 %), so
#: every controller has a spread over the seeds. ``paper``, ``paper_long`` and ``bias`` reproduce
#: Sec. 6 on its one printed plant: there the fuzzy entries have seeds (their own random c_u(0) and
#: least-squares points) and each baseline, which no seed changes, is one run ("1 run" in the table).
SCENARIOS: dict[str, tuple[Callable, str, dict]] = {
    "paper": (scenario_paper, "paper", {"batch": SEEDS}),
    "paper_long": (scenario_paper_long, "paper", {"periods": 500.0, "batch": SEEDS}),
    "bias": (scenario_bias, "paper", {"rhos": [0.5], "batch": SEEDS}),
    "physical": (scenario_physical, "physical", {**SAMPLED}),
    "payload": (scenario_payload, "physical", {"payload_factor": 2.0, **SAMPLED}),
    "unseen": (scenario_unseen, "physical", {"trajectory": "unseen", "periods": 5.0, **SAMPLED}),
    "montecarlo": (scenario_montecarlo, "montecarlo", {}),
    "three_link": (scenario_three_link, "three_link", {"radius": rule_scaled_radius(3), **SAMPLED}),
    "payload_mid": (scenario_payload, "physical", {"payload_factor": 2.0, "payload_time": 5.5 * PERIOD,
                                                   **SAMPLED}),
    "far_start": (scenario_physical, "physical", {"q0": [2.5, -2.5], **SAMPLED}),
    "mujoco": (scenario_mujoco, "physical", {**SAMPLED}),
    # robustness: a measured state (noise on q and q̇; a 14-bit encoder; a delay) and a torque limit
    "noise": (functools.partial(scenario_robust, sensing={"q_sigma": 1e-4, "qd_sigma": 1e-2}), "physical",
              {**SAMPLED}),
    "quantised": (functools.partial(scenario_robust, sensing={"q_step": 2 * math.pi / 2 ** 14}), "physical",
                  {**SAMPLED}),
    "delay": (functools.partial(scenario_robust, sensing={"delay": 2}), "physical", {**SAMPLED}),
    "saturation": (functools.partial(scenario_robust, u_max=[300.0, 150.0]), "physical", {**SAMPLED}),
}


def scenario_config(name: str, overrides: dict | None = None) -> ExperimentConfig:
    """The config a scenario runs with (its preset, its own overrides, then the caller's)."""
    if name not in SCENARIOS:
        raise ConfigError(f"unknown scenario {name!r}; choose from {sorted(SCENARIOS)}")
    _, preset, own = SCENARIOS[name]
    data = load_config(preset).to_dict()
    data.update(own)
    data.update(overrides or {})
    return ExperimentConfig.from_dict(data)


def check_evaluation_seeds(cfg: ExperimentConfig) -> None:
    """Evaluation draws stay below :data:`EVAL_SEED_LIMIT`; the tuner's training set uses the seeds from there on."""
    if cfg.seed + cfg.batch > EVAL_SEED_LIMIT:
        raise ConfigError(f"evaluation seeds must stay below {EVAL_SEED_LIMIT} (tuning uses the seeds from there on); "
                          f"seed={cfg.seed} with batch={cfg.batch} reaches {cfg.seed + cfg.batch - 1}")


def evaluate(names, overrides: dict | None = None, *, trained=None, progress=None, **options) -> dict[str, dict]:
    """Run scenarios; returns ``{scenario: {"config": dict, "runs": {label: Outcome}}}``.

    ``options`` go to every :func:`run_outcomes` (``window``, ``keep_until``).
    """
    results = {}
    for name in names:
        runner = SCENARIOS[name][0]
        cfg = scenario_config(name, overrides)
        check_evaluation_seeds(cfg)
        if progress is not None:
            progress(name, cfg)
        runs = runner(cfg, options, trained=trained, trained_cfg=scenario_config("physical", overrides))
        results[name] = {"config": cfg.to_dict(), "runs": runs}
    return results
