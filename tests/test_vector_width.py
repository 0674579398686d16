"""``neurofuzzy.vector_width``: 512-bit vectors for numba on AVX-512 processors, and when the
package leaves numba's setting alone. Each case runs in a fresh interpreter, since numba makes
its code generator once per process."""
import json
import os
import subprocess
import sys

import pytest

PROBE = """
import json, sys
{before}
import neurofuzzy
from neurofuzzy import vector_width
from numba.core import config
print(json.dumps({{"in_use": vector_width.in_use(), "config": config.CPU_FEATURES}}))
"""


def host_features() -> str:
    from numba.core import codegen

    return codegen.get_host_cpu_features()


def probe(before: str = "", env: dict | None = None) -> dict:
    full = {k: v for k, v in os.environ.items() if k != "NUMBA_CPU_FEATURES"}
    full.update(env or {})
    out = subprocess.run([sys.executable, "-c", PROBE.format(before=before)], env=full, capture_output=True,
                         text=True, check=True, timeout=300)
    return json.loads(out.stdout.strip().splitlines()[-1])


AVX512 = "+avx512f" in host_features().split(",")


def test_importing_the_package_prefers_512_bit_vectors_exactly_on_avx512_processors():
    got = probe()
    assert got["in_use"] is AVX512
    if AVX512:
        assert got["config"] == host_features() + ",-prefer-256-bit"
    else:
        assert got["config"] is None


def test_the_users_numba_cpu_features_win():
    got = probe(env={"NUMBA_CPU_FEATURES": host_features()})
    assert got == {"in_use": False, "config": host_features()}


@pytest.mark.skipif(not AVX512, reason="the setting only applies on AVX-512 processors")
def test_numba_code_defined_before_the_import_keeps_numbas_generator_and_setting():
    got = probe(before="import numba\n@numba.njit\ndef f(x):\n    return x")
    assert got == {"in_use": False, "config": None}
