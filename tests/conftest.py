"""Shared fixtures: the engines under test come from the registry, so a new engine is tested
by every engine-comparison test without editing them, and a missing one is a visible skip."""
import os

import pytest

from neurofuzzy.engines import ENGINES

#: ``torch.compile`` takes ~15 s per configuration: its engine runs in the shared tests only
#: with NEUROFUZZY_TEST_COMPILE=1 (``tests/test_engines.py`` always checks it once).
COMPILE = os.environ.get("NEUROFUZZY_TEST_COMPILE") == "1"


def _fast_engine_params():
    for name in ENGINES:
        if name == "eager":
            continue  # the reference every other engine is compared with
        marks = [pytest.mark.skipif(not COMPILE, reason="torch.compile is slow; set NEUROFUZZY_TEST_COMPILE=1")] \
            if name == "compile" else []
        yield pytest.param(name, marks=marks, id=name)


@pytest.fixture(params=list(_fast_engine_params()))
def fast_engine(request) -> str:
    """Every registered engine but the eager reference (see ``neurofuzzy.engines.ENGINES``)."""
    return request.param
