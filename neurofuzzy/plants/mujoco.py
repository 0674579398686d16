"""An independent plant: the planar arm of eq. (1) as a MuJoCo model, stepped by MuJoCo.

Every other plant of the package is our own analytic model (:mod:`neurofuzzy.plants.arms`), written
next to the controller. Here MuJoCo builds ``M(q)``, ``c(q, q̇)`` and ``g(q)`` itself from a
body tree and integrates them with its own integrator, while the controllers run through
:class:`~neurofuzzy.sim.control_step.ControlStep`, the path a controller on hardware takes.

The model (:func:`arm_mjcf`) is generated from the robot object, element by element, so no
number is typed twice:

* body ``k`` hangs at the end of segment ``k − 1`` (``lengths[k − 1]`` along the parent's x
  axis; body 1 at the origin) and turns about a hinge along z at its origin: joint angles are
  relative, ``q_1`` is measured from the world x axis, ``q = 0`` is the arm stretched along x;
* its inertial frame (the point mass ``masses[k]``) sits at ``lengths[k]`` along its x axis,
  where the next joint is: the :class:`~neurofuzzy.plants.arms.PlanarArm` point-mass chain;
* the rotor inertia ``armature[k]`` is the joint's ``armature`` (MuJoCo adds it to the
  diagonal of ``M``, exactly as ``J_k`` enters eq. (1));
* gravity is ``(0, −g0, 0)``, as ``PlanarArm.potential`` has it; contacts are off (the
  visual capsules have ``contype = conaffinity = 0``);
* one ``motor`` per joint (gear 1, no control range): ``ctrl = u``.

What is not the same as :class:`~neurofuzzy.plants.arms.TwoLinkArm` (``"physical"``):

* **Point masses.** MuJoCo refuses a moving body with a zero inertia
  (``mjMINVAL``), so each point mass gets :data:`POINT_INERTIA` (1e-12 kg m²) on every
  principal axis. It enters ``M`` at about 1e-12 against entries of 5 to 24 kg m².
* **The disturbance** ``d(q, q̇, t)`` (Sec. 6: ``K sin q̇ + k_t sin t``) is not something MuJoCo
  models. Its passive forces are joint ``damping`` (``−b q̇``, linear and diagonal) and
  ``frictionloss`` (dry friction through the constraint solver), both dissipative; the paper's
  term is coupled across joints, saturating in ``q̇``, injects energy (``q̇ᵀ K sin q̇ > 0``) and
  depends on time. So the robot's own disturbance module is evaluated at the start of every
  MuJoCo step and applied as a generalized force (``qfrc_applied``), held over that step,
  whereas the analytic plant's RK4 evaluates it at each of its four stages. ``disturbance=None``
  on the robot turns it off here too.
* **The integrator** is MuJoCo's (``"RK4"`` by default, at ``dt``; also ``"Euler"``, which is
  MuJoCo's semi-implicit Euler, ``"implicit"`` and ``"implicitfast"``), not
  :mod:`neurofuzzy.sim.integrators`.
* The ``"paper"`` gravity preset has no potential, so no rigid body has it: refused.

:func:`neurofuzzy.sim.engines.mujoco.simulate_mujoco` runs the controllers against it.

``mujoco`` is an optional dependency (``pip install -e ".[mujoco]"``); it is imported when a
plant is built, and its absence is a ``ConfigError`` that says how to install it.

Shape symbols: ``B`` robots (one ``MjData`` each), ``n`` joints, ``T`` recorded samples.
"""
from __future__ import annotations

import math

import numpy as np
import torch

from ..errors import ConfigError, ShapeError
from .arms import PlanarArm, TwoLinkArm
from .disturbances import FrictionDisturbance, NoDisturbance, PaperDisturbance

__all__ = ["POINT_INERTIA", "MUJOCO_INTEGRATORS", "arm_mjcf", "MujocoArm", "mujoco_integrator", "import_mujoco"]

#: Principal inertia (kg m²) given to each point mass: MuJoCo needs every one above ``mjMINVAL`` (1e-15).
POINT_INERTIA = 1e-12
#: ``integrator=`` names: MuJoCo's own integrators (``mjtIntegrator``).
MUJOCO_INTEGRATORS = ("RK4", "Euler", "implicit", "implicitfast")


def mujoco_integrator(name: str) -> str:
    """The MuJoCo integrator for an :data:`~neurofuzzy.sim.integrators.INTEGRATORS` name: ``"rk4"`` →
    ``"RK4"``, ``"semi_implicit"`` → ``"Euler"`` (MuJoCo's Euler is semi-implicit); MuJoCo has no
    explicit Euler."""
    table = {"rk4": "RK4", "semi_implicit": "Euler"}
    if name not in table:
        raise ConfigError(f"integrator {name!r} has no MuJoCo counterpart; choose one of {sorted(table)}")
    return table[name]


def import_mujoco():
    """The ``mujoco`` module, or a ``ConfigError`` saying how to install it."""
    try:
        import mujoco
    except ImportError:
        raise ConfigError('the MuJoCo plant needs the mujoco package: pip install -e ".[mujoco]"') from None
    return mujoco


def _check_robot(robot) -> None:
    if not isinstance(robot, PlanarArm):
        raise ConfigError(f"the MuJoCo plant is built from a PlanarArm or TwoLinkArm, got {type(robot).__name__}")
    if isinstance(robot, TwoLinkArm) and robot.preset == "paper":
        raise ConfigError("the 'paper' preset's gravity has no potential, so no rigid body has it; "
                          "use TwoLinkArm('physical') for the MuJoCo plant")
    if len(robot.batch_shape) > 1:
        raise ShapeError(f"robot batch_shape must be () or (B,), got {tuple(robot.batch_shape)}")


def _element(robot, b: int) -> dict[str, list[float]]:
    """Robot element ``b``'s masses, segment lengths, armature and ``g0``, as Python floats."""
    def row(x):
        x = x if x.dim() == 1 else x[b]
        return [float(v) for v in x]

    g0 = robot.g0 if robot.g0.dim() == 0 else robot.g0[b]
    return {"masses": row(robot.masses), "lengths": row(robot.lengths), "armature": row(robot.armature),
            "g0": float(g0)}


def _num(x: float) -> str:
    return repr(float(x))  # the shortest text that round-trips the float64 exactly


def arm_mjcf(robot, element: int = 0, *, dt: float = 1e-3, integrator: str = "RK4") -> str:
    """The MJCF text of element ``element`` of ``robot`` (see the module docstring).

    Args:
        robot: a :class:`~neurofuzzy.plants.arms.PlanarArm` or ``TwoLinkArm("physical")``, batch
            ``()`` or ``(B,)``.
        element: which batch element (ignored for batch ``()``).
        dt: MuJoCo's ``timestep`` (s).
        integrator: one of :data:`MUJOCO_INTEGRATORS`.
    """
    _check_robot(robot)
    if integrator not in MUJOCO_INTEGRATORS:
        raise ConfigError(f"unknown MuJoCo integrator {integrator!r}; choose one of {list(MUJOCO_INTEGRATORS)}")
    if not (math.isfinite(dt) and dt > 0):
        raise ConfigError(f"dt must be a finite positive number of seconds, got {dt!r}")
    B = robot.batch_shape[0] if robot.batch_shape else 1
    if not 0 <= element < B:
        raise ConfigError(f"element must be in [0, {B}), got {element}")
    p = _element(robot, element)
    eps = _num(POINT_INERTIA)
    bodies, close = [], []
    parent_end = 0.0
    for k in range(robot.n):
        ind = "  " * (k + 2)
        r = p["lengths"][k]
        bodies.append(
            f'{ind}<body name="link{k + 1}" pos="{_num(parent_end)} 0 0">\n'
            f'{ind}  <joint name="q{k + 1}" type="hinge" axis="0 0 1" armature="{_num(p["armature"][k])}"/>\n'
            f'{ind}  <inertial pos="{_num(r)} 0 0" mass="{_num(p["masses"][k])}" '
            f'diaginertia="{eps} {eps} {eps}"/>\n'
            f'{ind}  <geom type="capsule" fromto="0 0 0 {_num(r)} 0 0" size="{_num(0.04 * r)}" '
            f'contype="0" conaffinity="0"/>')
        close.append(f"{ind}</body>")
        parent_end = r
    motors = "\n".join(f'    <motor name="u{k + 1}" joint="q{k + 1}" gear="1" ctrllimited="false"/>'
                       for k in range(robot.n))
    return (
        f'<mujoco model="planar_arm_{robot.n}">\n'
        f'  <compiler angle="radian" inertiafromgeom="false"/>\n'
        f'  <option timestep="{_num(dt)}" integrator="{integrator}" gravity="0 {_num(-p["g0"])} 0">\n'
        f'    <flag contact="disable" autoreset="disable"/>\n'
        f'  </option>\n'
        f'  <worldbody>\n' + "\n".join(bodies) + "\n" + "\n".join(reversed(close)) + "\n"
        f'  </worldbody>\n'
        f'  <actuator>\n{motors}\n  </actuator>\n'
        f'</mujoco>\n')


class MujocoArm:
    """``B`` MuJoCo copies of a robot: one ``MjModel`` per distinct robot element, one ``MjData``
    per batch element; the robot's disturbance applied as a generalized force.

    Args:
        robot: as :func:`arm_mjcf`; its parameters (batch ``()``: shared, ``(B,)``: per element)
            and its ``disturbance`` are read from it.
        B: batch elements.
        dt: MuJoCo's timestep (s).
        integrator: one of :data:`MUJOCO_INTEGRATORS`.

    Shape: ``q, qd, u: (B, n)`` float64 NumPy arrays.
    """

    def __init__(self, robot, B: int, *, dt: float = 1e-3, integrator: str = "RK4"):
        mujoco = import_mujoco()
        _check_robot(robot)
        if robot.batch_shape and robot.batch_shape[0] != B:
            raise ShapeError(f"robot batch_shape {tuple(robot.batch_shape)} must be () or (B,) = ({B},)")
        self._mj, self.robot, self.B, self.n, self.dt = mujoco, robot, B, robot.n, float(dt)
        shared = not robot.batch_shape
        first = mujoco.MjModel.from_xml_string(arm_mjcf(robot, 0, dt=dt, integrator=integrator))
        self.models = [first] * B if shared else [
            first if b == 0 else mujoco.MjModel.from_xml_string(arm_mjcf(robot, b, dt=dt, integrator=integrator))
            for b in range(B)]
        self.datas = [mujoco.MjData(m) for m in self.models]
        buf = next(iter(robot.buffers()))
        self._factory = dict(dtype=buf.dtype, device=buf.device)
        self._read_disturbance()

    def _read_disturbance(self) -> None:
        dist = self.robot.disturbance
        self._no_disturbance = isinstance(dist, NoDisturbance)
        self._friction = ((dist.velocity_gain.double().cpu().numpy(), dist.time_gain.double().cpu().numpy())
                          if type(dist) in (FrictionDisturbance, PaperDisturbance) else None)

    # -- parameters ------------------------------------------------------------------
    def sync_parameters(self) -> None:
        """Write the robot's current masses, lengths, armature and gravity into the models, and
        read its disturbance again (after an event such as a payload change); MuJoCo recomputes
        ``M``, ``c``, ``g`` from them at every step."""
        self._read_disturbance()
        done = set()
        for b, m in enumerate(self.models):
            if id(m) in done:
                continue
            done.add(id(m))
            p = _element(self.robot, b)
            for k in range(self.n):
                body = k + 1  # body 0 is the world
                m.body_mass[body] = p["masses"][k]
                m.body_ipos[body] = (p["lengths"][k], 0.0, 0.0)
                m.body_pos[body] = (p["lengths"][k - 1] if k else 0.0, 0.0, 0.0)
                m.dof_armature[k] = p["armature"][k]
            m.opt.gravity[:] = (0.0, -p["g0"], 0.0)
        for m, d in zip(self.models, self.datas):  # the derived constants; mj_setConst uses d's state as scratch
            q, qd, t = d.qpos.copy(), d.qvel.copy(), d.time
            self._mj.mj_setConst(m, d)
            d.qpos[:], d.qvel[:], d.time = q, qd, t

    # -- state -------------------------------------------------------------------------
    def set_state(self, q: np.ndarray, qd: np.ndarray, t: float = 0.0, rows=None) -> None:
        """Put the elements ``rows`` (default all) at ``q[b], qd[b]`` (``q, qd: (B, n)``) at time ``t``."""
        for b in range(self.B) if rows is None else rows:
            d = self.datas[b]
            d.qpos[:], d.qvel[:], d.time = q[b], qd[b], t

    # -- dynamics ----------------------------------------------------------------------
    def advance(self, u: np.ndarray, t: float, n_sub: int, rows: np.ndarray, q: np.ndarray, qd: np.ndarray) -> None:
        """``n_sub`` MuJoCo steps of ``dt`` for the elements ``rows``, which are at ``q, qd``
        (``(B, n)``) at time ``t``: torque ``u`` (``(B, n)``) held on the motors, the robot's
        disturbance at the start of each step as ``qfrc_applied``. Their new state is written
        back into ``q, qd``."""
        step, datas, models = self._mj.mj_step, self.datas, self.models
        for j in range(n_sub):
            dist = self._disturbance(q, qd, t + j * self.dt)
            for b in rows:
                d = datas[b]
                d.ctrl[:] = u[b]
                if dist is not None:
                    d.qfrc_applied[:] = dist[b]
                step(models[b], d)
                q[b], qd[b] = d.qpos, d.qvel

    def _disturbance(self, q: np.ndarray, qd: np.ndarray, t: float) -> np.ndarray | None:
        """The robot's ``d(q, q̇, t)`` for all elements (``None`` for ``NoDisturbance``).
        Shape: ``(B, n) -> (B, n)``."""
        if self._no_disturbance:
            return None
        if self._friction is not None:  # FrictionDisturbance's d = K sin(q̇) + k_t sin t, its coefficients
            K, kt = self._friction
            return np.sin(qd) @ K.T + math.sin(t) * kt
        f = self._factory
        with torch.no_grad():
            d = self.robot.disturbance(torch.from_numpy(q).to(**f), torch.from_numpy(qd).to(**f),
                                       torch.tensor(t, dtype=torch.float64))
        return d.to(torch.float64).cpu().numpy()

    def inertia(self, b: int, q) -> np.ndarray:
        """MuJoCo's ``M(q)`` of element ``b`` (``mj_fullM``).  Shape: ``(n,) -> (n, n)``."""
        m, d = self.models[b], self.datas[b]
        d.qpos[:] = q
        self._mj.mj_forward(m, d)
        out = np.zeros((self.n, self.n))
        self._mj.mj_fullM(m, d, out)
        return out

    def inverse_dynamics(self, b: int, q, qd, qdd) -> np.ndarray:
        """MuJoCo's ``mj_inverse`` of element ``b``: the generalized force that gives ``q̈`` at
        ``(q, q̇)``, i.e. ``M q̈ + c + g`` (no passive or constraint forces in this model).
        Shape: ``(n,)`` each -> ``(n,)``."""
        m, d = self.models[b], self.datas[b]
        d.qpos[:], d.qvel[:], d.qacc[:] = q, qd, qdd
        self._mj.mj_inverse(m, d)
        return d.qfrc_inverse.copy()

    def forward_dynamics(self, b: int, q, qd, u, t: float) -> np.ndarray:
        """MuJoCo's ``q̈`` of element ``b`` under torque ``u`` with the disturbance applied as in
        :meth:`advance` (``mj_forward``).  Shape: ``(n,)`` each -> ``(n,)``."""
        m, d = self.models[b], self.datas[b]
        d.qpos[:], d.qvel[:], d.ctrl[:] = q, qd, u
        qs, qds = np.tile(np.asarray(q, float), (self.B, 1)), np.tile(np.asarray(qd, float), (self.B, 1))
        dist = self._disturbance(qs, qds, t)
        d.qfrc_applied[:] = 0.0 if dist is None else dist[b]
        self._mj.mj_forward(m, d)
        return d.qacc.copy()
