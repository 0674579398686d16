"""``neurofuzzy.sim.engines.vector_width``: 512-bit vectors for numba on AVX-512 processors, chosen when the
package's first numba module is loaded (never at import), and when the package leaves numba's setting alone. The process-level cases run in a fresh interpreter, since
numba makes its code generator once per process; they check the machine code too (a float32 dot
product's loop in ``zmm`` registers or not), so a feature string that LLVM ignores fails them."""
import json
import os
import subprocess
import sys

import pytest

from neurofuzzy.sim.engines.vector_width import features_with_512_bit_vectors

#: A float32 fast-math dot product compiled in the probe's process; ``asm`` is its machine code.
DOT_ASM = """
@numba.njit(fastmath=True)
def dot(a, b):
    s = np.float32(0)
    for i in range(a.shape[0]):
        s += a[i] * b[i]
    return s

x = np.ones(1024, np.float32)
dot(x, x)
asm = next(iter(dot.inspect_asm().values()))
"""
PROBE = """
import json, sys
import neurofuzzy
from neurofuzzy.sim.engines import jit, vector_width
import numba, numpy as np
from numba.core import config
at_import = config.CPU_FEATURES
{before}
jit.load("noise")
""" + DOT_ASM.replace("{", "{{").replace("}", "}}") + """zmm = "zmm" in asm
print(json.dumps({{"in_use": vector_width.in_use(), "config": config.CPU_FEATURES, "zmm": zmm,
                  "at_import": at_import}}))
"""
# settings that would change what numba compiles for
NUMBA_VARS = ("NUMBA_CPU_FEATURES", "NUMBA_CPU_NAME", "NUMBA_DISABLE_JIT", "NUMBA_OPT")


def host_features() -> str:
    from numba.core import codegen

    return codegen.get_host_cpu_features()


def probe(before: str = "", env: dict | None = None) -> dict:
    full = {k: v for k, v in os.environ.items() if k not in NUMBA_VARS}
    full.update(env or {})
    out = subprocess.run([sys.executable, "-c", PROBE.format(before=before)], env=full, capture_output=True,
                         text=True, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


AVX512 = "+avx512f" in host_features().split(",")
needs_avx512 = pytest.mark.skipif(not AVX512, reason="the setting only applies on AVX-512 processors")


@pytest.fixture(scope="module")
def default_zmm() -> bool:
    """Whether LLVM's own tuning for this processor already fills 512-bit registers (AMD's Zen 4
    and Zen 5 do; Intel's AVX-512 cores prefer 256 bits): the dot product compiled by numba
    alone, in a process without neurofuzzy and with nothing configured."""
    script = "import numba, numpy as np\n" + DOT_ASM + "print('zmm' in asm)"
    env = {k: v for k, v in os.environ.items() if k not in NUMBA_VARS}
    out = subprocess.run([sys.executable, "-c", script], env=env, capture_output=True, text=True, check=True)
    return out.stdout.strip().splitlines()[-1] == "True"


def test_the_decision_adds_the_flag_only_for_avx512_hosts_with_nothing_configured():
    assert features_with_512_bit_vectors("+avx,+avx2,+avx512f,-amx", None) == "+avx,+avx2,+avx512f,-amx,-prefer-256-bit"
    assert features_with_512_bit_vectors("+avx,+avx2,-avx512f", None) is None
    assert features_with_512_bit_vectors("", None) is None  # NUMBA_CPU_NAME=generic
    assert features_with_512_bit_vectors("+avx512f", "+avx512f") is None  # the user's setting wins


def test_loading_the_first_numba_module_prefers_512_bit_vectors_exactly_on_avx512_processors():
    got = probe()
    assert got["at_import"] is None  # import neurofuzzy left numba's setting alone
    assert got["in_use"] is AVX512 and got["zmm"] is AVX512
    assert got["config"] == (host_features() + ",-prefer-256-bit" if AVX512 else None)


@needs_avx512
def test_the_users_numba_cpu_features_win(default_zmm):
    assert probe(env={"NUMBA_CPU_FEATURES": host_features()}) == {"in_use": False, "config": host_features(),
                                                                  "zmm": default_zmm, "at_import": host_features()}


@needs_avx512
def test_a_feature_string_set_in_numbas_config_wins(default_zmm):
    got = probe(before=f"from numba.core import config\nconfig.CPU_FEATURES = {host_features()!r}")
    assert got == {"in_use": False, "config": host_features(), "zmm": default_zmm, "at_import": None}


@needs_avx512
def test_numba_code_compiled_before_the_first_load_keeps_numbas_generator_and_setting(default_zmm):
    got = probe(before="@numba.njit\ndef f(x):\n    return x\nf(1)")
    assert got == {"in_use": False, "config": None, "zmm": default_zmm, "at_import": None}


def test_describing_the_width_first_makes_the_same_choice_the_first_load_makes():
    """A benchmark prints ``describe()`` before any kernel compiles: it must not make numba's
    generator (and so fix its width) before the package's choice."""
    got = probe(before="described = vector_width.describe()")
    assert got["in_use"] is AVX512 and got["zmm"] is AVX512


class _Target:
    """A stand-in for numba's CPU target whose code generator reports ``features``."""

    def __init__(self, features):
        codegen = type("Codegen", (), {"magic_tuple": lambda self: ("x86_64-unknown-linux-gnu", "cpu", features)})()
        self.target_context = type("Context", (), {"codegen": lambda self: codegen})()


@pytest.mark.parametrize("features, expected", [
    ("+avx,+avx2,+avx512f,+fma", True),
    ("+avx,+avx2,+avx512f,-prefer-256-bit", True),  # the preferred width does not matter
    ("+avx,+avx2,-avx512f,+fma", False),
    ("+avx,+avx2,+avx512fp16,+fma", False),  # another feature that begins alike
    ("", False),  # NUMBA_CPU_NAME=generic
])
def test_the_kernels_see_avx512_exactly_when_the_code_generator_compiles_for_it(features, expected):
    from neurofuzzy.sim.engines.vector_width import avx512_target
    assert avx512_target(_Target(features)) is expected
