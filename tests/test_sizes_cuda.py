"""The CUDA branch of the memory check (:mod:`neurofuzzy.app.sizes`), exercised without a GPU.

``torch.cuda.mem_get_info`` and ``torch.cuda.is_available`` are replaced by stubs, and the
``torch.device("cuda")`` handed to the check is never allocated on: these tests show which
number the check compares with, what its refusal says and that a run that fits passes; they do
not show that the estimate matches what a real GPU allocates.
"""
import pytest
import torch

from neurofuzzy.app import sizes
from neurofuzzy.errors import ConfigError
from neurofuzzy.experiments.config import apply_overrides, load_config

TINY = ["periods=0.0105", "engine=eager", "checkpoint_every=0.002", "record_every=10"]
GB = 10**9


def tiny(*more):
    return apply_overrides(load_config("quick"), [*TINY, *more])


@pytest.fixture
def fake_gpu(monkeypatch):
    """A CUDA device that reports ``free`` bytes free of ``total`` (settable), and records each query."""
    state = {"free": 0, "total": 80 * GB, "asked": []}

    def mem_get_info(device=None):
        state["asked"].append(device)
        return state["free"], state["total"]

    monkeypatch.setattr(torch.cuda, "mem_get_info", mem_get_info)
    monkeypatch.setattr(torch.cuda, "is_available", lambda: True)
    return state


def test_on_a_cuda_device_the_free_device_memory_is_compared_not_the_total(fake_gpu):
    """``available_bytes(cuda)`` is the *free* half of ``mem_get_info``, asked of that very device."""
    fake_gpu["free"] = 3 * GB
    device = torch.device("cuda", 1)
    assert sizes.available_bytes(device) == 3 * GB
    assert fake_gpu["asked"] == [device]


def test_a_cpu_run_never_asks_the_cuda_device(fake_gpu):
    """Without a CUDA device (none given, or the CPU) the check reads host memory, not the device."""
    sizes.available_bytes()
    sizes.available_bytes(torch.device("cpu"))
    assert fake_gpu["asked"] == []


def test_a_cuda_run_that_does_not_fit_is_refused_with_both_numbers_and_what_to_change(fake_gpu):
    """The refusal names the sizes, the bytes needed, the device and its free bytes, and what to change."""
    need = 5 * GB
    fake_gpu["free"] = 2 * GB
    with pytest.raises(ConfigError) as err:
        sizes.check_fits(need, "batch=7", torch.device("cuda", 0))
    message = str(err.value)
    assert message == ("batch=7 needs about 5 GB of memory on cuda:0, but 2 GB is available: "
                       "choose smaller sizes or run on the CPU (device=cpu)")
    assert "\n" not in message


def test_a_cuda_run_that_fits_passes(fake_gpu):
    """Free device memory at or above the estimate: nothing is refused (the boundary is inclusive)."""
    fake_gpu["free"] = 5 * GB
    sizes.check_fits(5 * GB, "batch=7", torch.device("cuda"))
    sizes.check_fits(5 * GB - 1, "batch=7", torch.device("cuda"))
    assert len(fake_gpu["asked"]) == 2


def test_check_run_of_a_cuda_config_compares_its_estimate_with_the_device(fake_gpu):
    """``device=cuda``: the run's estimate (made on the CPU, nothing allocated on the device) is checked
    against the device's free memory; one byte less than the estimate is refused, the estimate itself passes."""
    cfg = tiny("device=cuda")
    need, what = sizes.run_bytes(cfg)
    assert (need, what) == sizes.run_bytes(tiny())  # the estimate does not depend on the device
    fake_gpu["free"] = need
    sizes.check_run(cfg)
    fake_gpu["free"] = need - 1
    with pytest.raises(ConfigError, match=rf"needs about {sizes.human(need)} of memory on cuda, but "
                                          rf"{sizes.human(need - 1)} is available"):
        sizes.check_run(cfg)
    assert fake_gpu["asked"] == [torch.device("cuda")] * 2


def test_a_cuda_config_without_cuda_is_refused_by_the_check(monkeypatch):
    """``device=cuda`` where torch has no CUDA is a ``ConfigError`` naming the device setting, not a crash
    of the device query."""
    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)
    with pytest.raises(ConfigError, match="device='cuda'"):
        sizes.check_run(tiny("device=cuda"))
