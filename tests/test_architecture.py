"""The package's dependency rule, checked on every import statement of its source.

``neurofuzzy`` is built in layers; a module may import its own layer and the layers below it,
never one above (``docs/architecture.md``):

====  ===============================================================================
rank  subpackages
====  ===============================================================================
0     the foundation: ``errors``, ``_checks``, ``_files``, ``_version`` (import only each other)
1     ``fuzzy`` (membership, functional, layers, tsk: the reusable toolkit), ``datasets``
2     ``control`` (controllers, the law) and ``plants`` (arms, disturbances, MuJoCo model),
      which do not import each other
3     ``sim`` (simulate, engines, ControlStep, sweeps)
4     ``experiments`` (configs, scenarios, tuning, report writers)
5     ``app`` (command lines, run directories, checkpoints, TensorBoard)
====  ===============================================================================

``testing`` (the NumPy oracles) imports nothing of the package, so that it stays independent of
what it checks. The package's front door ``neurofuzzy/__init__.py`` re-exports the library
(ranks 0-3) and reaches nothing above it at import time.
"""
from __future__ import annotations

import ast
import sys
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "neurofuzzy"

#: The rule, written once: the rank of each top-level part of the package.
RANK = {"errors": 0, "_checks": 0, "_files": 0, "_version": 0, "fuzzy": 1, "datasets": 1, "control": 2, "plants": 2, "sim": 3,
        "experiments": 4, "app": 5}


def _part(module: str) -> str | None:
    """``neurofuzzy.sim.engines.base`` -> ``sim``; ``neurofuzzy`` -> ``""``; foreign -> None."""
    parts = module.split(".")
    if parts[0] != "neurofuzzy":
        return None
    return parts[1] if len(parts) > 1 else ""


def _module_of(path: Path) -> tuple[str, bool]:
    rel = path.relative_to(PACKAGE.parent).with_suffix("").parts
    is_pkg = rel[-1] == "__init__"
    return ".".join(rel[:-1] if is_pkg else rel), is_pkg


def _imports(path: Path) -> list[tuple[int, str]]:
    """Every package module that ``path`` imports (function-level imports too), with its line."""
    module, is_pkg = _module_of(path)
    package = module if is_pkg else module.rpartition(".")[0]
    found = []
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            found += [(node.lineno, a.name) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[: len(package.split(".")) - node.level + 1]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module
            found.append((node.lineno, target))
            # ``from . import sim`` names a subpackage: count it as the import of that part
            if _part(target) == "":
                found += [(node.lineno, f"neurofuzzy.{a.name}") for a in node.names]
    return found


def _violations(path: Path) -> list[str]:
    module, _ = _module_of(path)
    own = _part(module)
    bad = []
    for line, target in _imports(path):
        other = _part(target)
        if other is None or other == own:
            continue
        where = f"{path.relative_to(PACKAGE.parent)}:{line} imports {target}"
        if own == "testing":
            bad.append(f"{where}, but the oracles import nothing of the package")
        elif other == "":
            bad.append(f"{where}: import the defining module, not the package's front door")
        elif other not in RANK:
            bad.append(f"{where}: only the tests import {other}")
        elif own == "":
            if RANK[other] > RANK["sim"]:
                bad.append(f"{where}: the front door re-exports the library only (ranks 0-3)")
        elif RANK[other] > 0 and RANK[other] >= RANK[own]:
            bad.append(f"{where}: {own} (rank {RANK[own]}) may import only lower ranks, {other} is rank {RANK[other]}")
    return bad


SOURCES = sorted(PACKAGE.rglob("*.py"))


def test_every_part_of_the_package_has_a_rank():
    parts = {p.relative_to(PACKAGE).parts[0].removesuffix(".py") for p in SOURCES} - {"__init__"}
    assert parts == set(RANK) | {"testing"}


@pytest.mark.parametrize("path", SOURCES, ids=lambda p: str(p.relative_to(PACKAGE)))
def test_imports_run_down_the_layers(path):
    assert _violations(path) == []


def test_the_rule_catches_an_upward_import(tmp_path, monkeypatch):
    """The check itself: a fuzzy module importing control, and one importing the front door."""
    fake = tmp_path / "neurofuzzy"
    (fake / "fuzzy").mkdir(parents=True)
    (fake / "fuzzy" / "bad.py").write_text("from ..control import controller\nfrom .. import sim\n")
    monkeypatch.setattr(sys.modules[__name__], "PACKAGE", fake)
    found = _violations(fake / "fuzzy" / "bad.py")
    assert len(found) == 3 and "rank 2" in found[0] and "front door" in found[1]
