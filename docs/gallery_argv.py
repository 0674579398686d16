"""The command-line arguments each gallery example runs with at build time (quick settings).

Each example's page states the settings it ran with; the full-size commands are in the
example's own docstring. sphinx-gallery calls :func:`reset_argv` by its name (a string in
``conf.py``), so the configuration stays picklable.
"""
from __future__ import annotations

from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent

#: ``{example file name: argv}``; an example not listed runs with no arguments.
ARGV = {
    "controller_rules.py": ["--periods", "1", "--top", "5"],
    "mujoco_plant.py": ["--states", "100", "--sampled", "2"],
    "tsk_quickstart.py": ["--out", str(HERE / "_build" / "tsk_quickstart")],
    "compare_plants.py": [f"analytic RK4={ROOT}/results/metrics.json:physical",
                          f"MuJoCo RK4={ROOT}/results/metrics.json:mujoco"],
}


def reset_argv(gallery_conf, script_vars) -> list[str]:
    """``sys.argv[1:]`` for the example being run."""
    return ARGV.get(Path(script_vars["src_file"]).name, [])
