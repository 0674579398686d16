"""float64 runs of the numba engine give the same bits whatever vector width the CPU's code is
compiled for: its float64 kernels round every operation in the program's order (no fast-math),
so neither the width LLVM vectorises with nor the CPU family (AVX2, AVX-512) changes a result.

Each width runs in a fresh interpreter (numba makes its code generator once per process) with
``NUMBA_CPU_FEATURES`` set to the host's features with AVX off (128-bit SSE vectors, no FMA) and
torch's CPU kernels at their baseline set (``ATEN_CPU_CAPABILITY=default``: torch computes the
reference and the disturbance's stage times), or, on AVX-512 processors, with LLVM's 256-bit
preference and torch's AVX2 kernels; a float32 fast-math dot product compiled
in the same process shows the setting took effect (its loop in ``xmm`` registers only, or in no
``zmm``). The run is the paper's controller (256 rules,
symmetric law, dead-zone, projection active) on sampled two-link arms under the paper's
disturbance, whose records and adapted parameters are compared bit for bit."""
import json
import os
import subprocess
import sys

import numpy as np
import pytest

from tests.test_vector_width import DOT_ASM

PROBE = r"""
import json, sys
import numpy as np, torch
import neurofuzzy as nf
from neurofuzzy.sim.engines import jit
import numba

jit.load("kernels")
F64 = torch.float64
arm = nf.TwoLinkArm(dtype=F64).sample_uncertain(3, generator=torch.Generator().manual_seed(5))
c = nf.AdaptiveFuzzyController(2, batch_shape=(3,), dtype=F64, d0=1e-4, validate=False)
c.randomize_consequents_(generator=torch.Generator().manual_seed(4))
c.radius = 0.999 * float(c.theta.flatten(-2).norm(dim=-1).min())  # every joint at the ball's edge
q0 = torch.tensor([[-1.5, -1.2]] * 3, dtype=F64)
res = nf.simulate(arm, c, nf.PaperTrajectory(dtype=F64), q0, torch.zeros_like(q0), t_end=0.3, engine="numba")
np.savez(sys.argv[1], q=res.q.contiguous().numpy(), u=res.u.contiguous().numpy(), theta=c.theta.numpy(),
         projecting=res.diagnostics["projecting"].contiguous().numpy())
""" + DOT_ASM + """print(json.dumps({"wide": "ymm" in asm or "zmm" in asm, "zmm": "zmm" in asm}))
"""
NUMBA_VARS = ("NUMBA_CPU_FEATURES", "NUMBA_CPU_NAME", "NUMBA_DISABLE_JIT", "NUMBA_OPT")


def host_features() -> str:
    from numba.core import codegen

    return codegen.get_host_cpu_features()


def run_at(preference: str | None, torch_kernels: str | None, out) -> dict:
    """The probe's run in a fresh interpreter; ``preference``: LLVM features added to the host's
    (``None``: the package's default setting); ``torch_kernels``: torch's CPU kernel set
    (``ATEN_CPU_CAPABILITY``; the engine computes the reference and the disturbance's stage
    times with torch)."""
    env = {k: v for k, v in os.environ.items() if k not in NUMBA_VARS + ("ATEN_CPU_CAPABILITY",)}
    if preference is not None:
        env["NUMBA_CPU_FEATURES"] = f"{host_features()},{preference}"
    if torch_kernels is not None:
        env["ATEN_CPU_CAPABILITY"] = torch_kernels
    done = subprocess.run([sys.executable, "-c", PROBE, str(out)], env=env, capture_output=True, text=True,
                          timeout=1800)
    assert done.returncode == 0, done.stderr[-2000:]
    return json.loads(done.stdout.strip().splitlines()[-1])


AVX2 = "+avx2" in host_features().split(",")


@pytest.mark.slow  # each probe is a process of its own, compiling for its CPU features
@pytest.mark.skipif(not AVX2, reason="the widths compared need AVX2 (256-bit vectors)")
def test_float64_runs_are_bitwise_the_same_at_every_vector_width(tmp_path):
    widths = {"default": (None, None), "128-bit": ("-avx", "default")}
    if "+avx512f" in host_features().split(","):
        widths["256-bit"] = ("+prefer-256-bit", "avx2")  # the package prefers 512 bits on AVX-512 processors
    asm = {name: run_at(*how, tmp_path / f"{name}.npz") for name, how in widths.items()}
    assert asm["default"]["wide"] and not asm["128-bit"]["wide"]  # the preference changed the machine code
    if "256-bit" in asm:
        assert asm["default"]["zmm"] and not asm["256-bit"]["zmm"]
    runs = {name: np.load(tmp_path / f"{name}.npz") for name in widths}
    base = runs["default"]
    assert np.isfinite(base["q"]).all() and base["projecting"].any()  # the projection ran
    for name, got in runs.items():
        for key in base.files:
            assert got[key].tobytes() == base[key].tobytes(), f"{key} differs at {name} from the default width"
