"""Write the API reference pages (``docs/api/``) from the package's own tables at build time.

The exported names come from ``neurofuzzy._EXPORTS`` (``{module: names}``) and ``neurofuzzy._MODULES``;
each is listed under the layer its defining module belongs to (the first part of the module
path: ``errors``, ``fuzzy``, ``control``, ``plants``, ``sim``). The ``experiments`` and ``app``
layers export nothing from ``neurofuzzy``: their pages document every module of the subpackage,
found by walking it. Nothing here names a class or function by hand, so a new export gets its
page without an edit.
"""
from __future__ import annotations

import importlib
import inspect
import pkgutil
from pathlib import Path

#: The layers in rank order: ``(key, title, what the page says about the layer)``.
LAYERS = [
    ("errors", "Errors and warnings", "Rank 0: every exception and warning of the package."),
    ("fuzzy", "Fuzzy layers and TSK models", "Rank 1: membership functions, the four layers of Fig. 3, TSK/ANFIS."),
    ("control", "Controllers", "Rank 2: the adaptive fuzzy controller, its law, Riccati, the baselines."),
    ("plants", "Plants", "Rank 2: the arms of eq. (1) and their disturbances."),
    ("sim", "Simulation", "Rank 3: the simulation loop, its engines, measurement, trajectories, ControlStep."),
    ("experiments", "Experiments", "Rank 4: configs, scenarios, intervals, results, tuning and reports "
                                   "(modules, not exported from ``neurofuzzy``)."),
    ("app", "Command lines and runs", "Rank 5: ``python -m train|eval|tune``, run directories, checkpoints, "
                                      "history, TensorBoard (modules, not exported from ``neurofuzzy``)."),
]
#: Layers documented module by module (they export nothing from ``neurofuzzy``).
MODULE_LAYERS = ("experiments", "app")


def _underline(text: str, char: str) -> str:
    return f"{text}\n{char * len(text)}\n"


def _layer_of(module: str) -> str:
    return module.lstrip(".").split(".")[0]


def _data_block(module: str, name: str) -> list[str]:
    """A registry dict: its ``#:`` comment in the defining module and its keys."""
    from sphinx.pycode import ModuleAnalyzer

    full = "neurofuzzy" + module
    doc = ModuleAnalyzer.for_module(full).find_attr_docs().get(("", name), [])
    value = getattr(importlib.import_module(full), name)
    lines = [f".. py:data:: neurofuzzy.{name}", ""]
    lines += [f"   {line}" for line in doc if line.strip()] + ([""] if doc else [])
    if isinstance(value, dict):
        kinds = sorted({"class" if inspect.isclass(v) else "function" if callable(v) else type(v).__name__
                        for v in value.values()})
        lines += ["   A registry, ``{name: " + " | ".join(kinds) + "}``. Keys: "
                  + ", ".join(f"``{k}``" for k in value) + ".", ""]
    lines += [f"   Defined in ``{full}``.", ""]
    return lines


def _export_page(key: str, title: str, about: str, exports: dict, modules: dict) -> str:
    out = [_underline(title, "="), about, ""]
    for module, names in exports.items():
        if _layer_of(module) != key:
            continue
        full = "neurofuzzy" + module
        out += [_underline(f"From ``{full}``", "-")]
        value_names = [n for n in names if not _is_data(full, n)]
        if value_names:
            out += [".. autosummary::", "   :toctree: generated", "   :nosignatures:", ""]
            out += [f"   neurofuzzy.{n}" for n in value_names] + [""]
        for n in names:
            if _is_data(full, n):
                out += _data_block(module, n)
    exported = {n for names in exports.values() for n in names}
    for alias, module in modules.items():
        if _layer_of(module) == key:
            # the names exported from neurofuzzy itself have their entries above: one description each
            again = sorted(exported & set(getattr(importlib.import_module("neurofuzzy" + module), "__all__", ())))
            out += [_underline(f"``neurofuzzy.{alias}`` (module ``neurofuzzy{module}``)", "-"),
                    f".. automodule:: neurofuzzy{module}", "   :members:"]
            out += [f"   :exclude-members: {', '.join(again)}", ""] if again else [""]
    return "\n".join(out) + "\n"


def _is_data(full: str, name: str) -> bool:
    value = getattr(importlib.import_module(full), name)
    return not (inspect.isclass(value) or inspect.isroutine(value))


def _module_page(key: str, title: str, about: str) -> str:
    package = importlib.import_module(f"neurofuzzy.{key}")
    names = sorted(m.name for m in pkgutil.walk_packages(package.__path__, f"neurofuzzy.{key}."))
    out = [_underline(title, "="), about, "", f".. automodule:: neurofuzzy.{key}", ""]
    for name in names:
        # :ignore-module-all: documents what the module defines, not the names it re-exports
        out += [_underline(f"``{name}``", "-"), f".. automodule:: {name}", "   :members:",
                "   :ignore-module-all:", ""]
    return "\n".join(out) + "\n"


def write(folder: Path, exports: dict, modules: dict) -> None:
    """Write ``index.rst`` and one page per layer into ``folder`` (rewritten only where changed)."""
    folder.mkdir(parents=True, exist_ok=True)
    pages = {"index": "\n".join([_underline("API reference", "="),
                                 "Every name exported from ``neurofuzzy`` (``import neurofuzzy`` loads each on "
                                 "first use), grouped by the layer of the package it is defined in, then the "
                                 "modules of the experiments and app layers. Shape symbols are those of "
                                 ":doc:`../concepts`.", "",
                                 ".. toctree::", "   :maxdepth: 1", ""] + [f"   {k}" for k, _, _ in LAYERS]) + "\n"}
    for key, title, about in LAYERS:
        pages[key] = _module_page(key, title, about) if key in MODULE_LAYERS else \
            _export_page(key, title, about, exports, modules)
    for name, text in pages.items():
        path = folder / f"{name}.rst"
        if not path.is_file() or path.read_text() != text:
            path.write_text(text)
