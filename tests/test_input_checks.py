"""Bad starts and bad arguments of ``simulate`` and the controller: a bad start freezes only its robot,
a bad argument is a clear error that changes nothing."""
import math

import pytest
import torch

from neurofuzzy.experiments import scenarios as ex
from neurofuzzy.experiments.config import apply_overrides, load_config
from neurofuzzy.control.controller import AdaptiveFuzzyController
from neurofuzzy.errors import ConfigError, ShapeError
from neurofuzzy.sim.simulation import Divergence, simulate
from neurofuzzy.sim.trajectories import PaperTrajectory


def setup_and_controller(engine):
    cfg = apply_overrides(load_config("quick"), ["periods=0.01", f"engine={engine}", "batch=2"])
    setup = ex.build_setup(cfg)
    variants = ex.paper_variants(cfg)
    return setup, variants


@pytest.mark.parametrize("engine", ["eager", "fused", "numba"])
@pytest.mark.parametrize("bad", [float("nan"), float("inf"), 1e6])
def test_bad_starts_are_isolated_per_robot(engine, bad):
    """A NaN, infinite or huge start freezes only the robots it is in (at step 0, with the reason); the
    other robots run bit for bit as without it and θ stays finite."""
    setup, variants = setup_and_controller(engine)
    B = 4
    q0, qd0 = setup.initial_state(B)
    q0, qd0 = q0.clone(), qd0.clone()
    q0[1, 0] = bad
    qd0[2, 1] = bad if not math.isfinite(bad) else 0.0
    ctrl = ex.build_fuzzy(setup, variants)
    res = ex.run(setup, ctrl, B=B, state=dict(q0=q0, qd0=qd0, t0=0.0))
    good = ex.run(setup, ex.build_fuzzy(setup, variants), B=B,
                  state=dict(zip(("q0", "qd0"), setup.initial_state(B)), t0=0.0))
    expect = [False, True, not math.isfinite(bad), False]
    assert res.diverged.tolist() == expect
    code = Divergence.NONFINITE_STATE if not math.isfinite(bad) else Divergence.STATE_LIMIT
    assert res.diverged_reason[1] == code and res.diverged_step[1] == 0
    keep = [b for b in range(B) if not expect[b]]
    assert torch.equal(res.e[:, keep], good.e[:, keep])  # the others are unaffected, bit for bit
    assert torch.isfinite(ctrl.theta).all()


@pytest.mark.parametrize("kwargs, match", [
    ({"t_end": float("nan")}, "t_end must be a finite number"),
    ({"t_end": float("inf")}, "t_end must be a finite number"),
    ({"t_end": 0.1, "t0": float("nan")}, "t0 must be a finite number"),
    ({"t_end": 0.1, "dt": float("nan")}, "dt must be a finite positive"),
    ({"t_end": 0.1, "control_period": float("inf")}, "control_period must be a finite positive"),
    ({"t_end": "soon"}, "t_end must be a finite number"),
])
def test_simulate_time_arguments_get_clear_errors(kwargs, match):
    """A non-finite or non-numeric time argument is a ConfigError that names the argument."""
    setup, variants = setup_and_controller("eager")
    q0, qd0 = setup.initial_state(2)
    with pytest.raises(ConfigError, match=match):
        simulate(setup.robot, ex.build_fuzzy(setup, variants[:1], 2), setup.trajectory, q0, qd0, **kwargs)


def controller_and_inputs(dtype=torch.float64, B=2):
    ctrl = AdaptiveFuzzyController(2, batch_shape=(B,), dtype=dtype)
    ref = PaperTrajectory(dtype=dtype)(torch.tensor(0.0, dtype=dtype))
    ref = type(ref)(*(x.expand(B, 2) for x in ref))
    q = torch.zeros(B, 2, dtype=dtype)
    return ctrl, q, ref


@pytest.mark.parametrize("dt", [-1e-3, 0.0, float("nan"), float("inf"), None, True])
def test_adapt_needs_a_finite_positive_dt(dt):
    """adapt_ refuses a dt that is not finite and positive, and θ is unchanged."""
    ctrl, q, ref = controller_and_inputs()
    theta = ctrl.theta.clone()
    u = ctrl(0.0, q, q, ref)
    with pytest.raises(ValueError, match="finite positive"):
        ctrl.adapt_(0.0, q, q, ref, u, dt)
    assert torch.equal(ctrl.theta, theta)
    ctrl.adapt_(0.0, q, q, ref, u, 1e-3)  # a good dt works


def test_float32_controller_refuses_float64_inputs():
    """A float32 controller refuses float64 inputs (as simulate and ControlStep do) instead of returning float64."""
    ctrl, q, ref = controller_and_inputs(torch.float32)
    with pytest.raises(ValueError, match="float64 but this controller's parameters are torch.float32"):
        ctrl(0.0, q.double(), q.double(), type(ref)(*(x.double() for x in ref)))
    assert ctrl(0.0, q, q, ref).dtype == torch.float32


@pytest.mark.parametrize("batch_shape", [(-1,), (0,), (2.5,), ("2",), 3])
def test_batch_shape_must_be_positive_ints(batch_shape):
    """A batch_shape that is not a tuple of positive ints is a ShapeError that says so."""
    with pytest.raises(ShapeError, match="batch_shape must be a tuple of positive ints"):
        AdaptiveFuzzyController(2, batch_shape=batch_shape)
