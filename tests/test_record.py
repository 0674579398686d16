"""``simulate(record=...)``: only the named fields are recorded, the others come back ``None``,
and what is recorded (and the run itself) is bit for bit what a full recording gives, on every
engine; names outside ``RECORDABLE`` are refused with the allowed list."""
import pytest
import torch

import neurofuzzy as nf
from neurofuzzy.errors import ConfigError
from neurofuzzy.sim.engines.base import RECORD, RECORDABLE
from neurofuzzy.sim.sweep import merge

F64 = torch.float64


def _run(engine, record, controller=None, record_every=1):
    arm = nf.TwoLinkArm(dtype=F64).sample_uncertain(3, generator=torch.Generator().manual_seed(1))
    c = controller or nf.AdaptiveFuzzyController(2, batch_shape=(3,), dtype=F64, d0=1e-4, validate=False)
    q0 = torch.tensor([[-1.5, -1.2]] * 3, dtype=F64)
    return nf.simulate(arm, c, nf.PaperTrajectory(dtype=F64), q0, torch.zeros_like(q0), t_end=0.06,
                       engine=engine, record=record, record_every=record_every)


@pytest.mark.parametrize("engine", ["eager", "numba"])
@pytest.mark.parametrize("record", [("q", "e"), ("u",), ("ed", "diagnostics", "q_ref"), ()])
def test_recorded_fields_equal_the_full_recording_and_the_rest_are_none(engine, record):
    full, part = _run(engine, None), _run(engine, record, record_every=2 if engine == "numba" else 1)
    every = full if engine == "eager" else _run(engine, None, record_every=2)
    for key in RECORD:
        got = getattr(part, key)
        assert (got is None) == (key not in record), key
        if got is not None:
            assert torch.equal(got, getattr(every, key)), key
    assert (part.diagnostics == {}) == ("diagnostics" not in record)
    for key, v in part.diagnostics.items():
        assert torch.equal(v, every.diagnostics[key]), key
    assert torch.equal(part.q_final, full.q_final) and torch.equal(part.t, every.t)


def test_a_baseline_on_the_numba_engine_records_only_what_was_asked():
    pd = nf.PDController(2, batch_shape=(3,), dtype=F64)
    full, part = _run("numba", None, pd), _run("numba", ("u",), nf.PDController(2, batch_shape=(3,), dtype=F64))
    assert part.q is None and part.diagnostics == {} and torch.equal(part.u, full.u)


def test_shards_with_fields_left_out_merge():
    a, b = _run("eager", ("q",)), _run("eager", ("q",))
    m = merge([a, b])
    assert m.e is None and m.q.shape == (a.q.shape[0], 6, 2)


@pytest.mark.parametrize("bad, says", [(("q", "torque"), "unknown ['torque']"), (("q", "q"), "repeated"),
                                       ("q", "not the string")])
def test_a_bad_record_names_what_is_allowed(bad, says):
    with pytest.raises(ConfigError, match="record") as err:
        _run("eager", bad)
    assert says in str(err.value) and ", ".join(RECORDABLE) in str(err.value)


def test_the_kernels_field_count_is_the_records():
    """The numba kernel's bit mask of recordable fields covers exactly ``base.RECORD``."""
    from neurofuzzy.sim.engines import jit

    assert jit.load("kernels").N_FIELDS == len(RECORD)
