"""``import neurofuzzy`` is cheap and changes nothing outside the package; its names load on first use."""
import importlib
import json
import os
import subprocess
import sys

import pytest

import neurofuzzy
from test_architecture import RANK

PROBE = """
import json, sys
import neurofuzzy
loaded = sorted(m for m in ("torch", "numba", "numpy", "matplotlib", "sklearn", "mujoco", "ray") if m in sys.modules)
from numba.core import config
from numba.core.registry import cpu_target
print(json.dumps({"loaded": loaded, "features": config.CPU_FEATURES,
                  "codegen": "_toplevel_target_context" in vars(cpu_target)}))
"""


def test_importing_the_package_loads_no_heavy_module_and_changes_no_numba_setting():
    env = {k: v for k, v in os.environ.items() if not k.startswith("NUMBA_")}
    out = subprocess.run([sys.executable, "-c", PROBE], capture_output=True, text=True, check=True, env=env)
    got = json.loads(out.stdout.strip().splitlines()[-1])
    assert got["loaded"] == []
    assert got["features"] is None  # numba's CPU features as numba chose them (no NUMBA_CPU_FEATURES in the test env)
    assert got["codegen"] is False  # numba's CPU code generator not made yet: its features are still open


def test_the_entry_points_import_nothing_heavy():
    code = ("import sys\nfrom neurofuzzy.app import entry\n"
            "print(sorted(m for m in ('torch', 'numba', 'numpy') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"


@pytest.mark.parametrize("name", neurofuzzy.__all__)
def test_every_exported_name_resolves_to_its_defining_module(name):
    value = getattr(neurofuzzy, name)
    assert value is not None
    if name in neurofuzzy._WHERE:
        module = importlib.import_module(neurofuzzy._WHERE[name], "neurofuzzy")
        assert getattr(module, name) is value


def test_the_front_door_exports_only_the_library():
    for module in {*neurofuzzy._WHERE.values(), *neurofuzzy._MODULES.values()}:
        part = module.split(".")[1]
        assert RANK[part] <= RANK["sim"], module


def test_an_unknown_name_is_an_attribute_error_naming_it():
    with pytest.raises(AttributeError, match="no_such_name"):
        neurofuzzy.no_such_name  # noqa: B018
