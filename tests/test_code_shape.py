"""Functions short enough to read on one screen: none in the package, the benchmarks, the
examples or the command-line entries is longer than ``MAX_LINES`` (its ``def`` line to its last
line, docstring included)."""
from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
MAX_LINES = 80
SOURCES = sorted(p for d in ("neurofuzzy", "benchmarks", "examples", "train", "eval", "tune")
                 for p in (ROOT / d).rglob("*.py"))


def long_functions(path: Path, limit: int = MAX_LINES) -> list[str]:
    """``name (lines)`` of every function or method in ``path`` longer than ``limit`` lines."""
    tree = ast.parse(path.read_text(encoding="utf-8"))
    return [f"{node.name} ({node.end_lineno - node.lineno + 1} lines, line {node.lineno})"
            for node in ast.walk(tree) if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef))
            and node.end_lineno - node.lineno + 1 > limit]


@pytest.mark.parametrize("path", SOURCES, ids=lambda p: str(p.relative_to(ROOT)))
def test_no_function_is_longer_than_the_limit(path):
    assert long_functions(path) == []


def test_the_count_catches_a_long_function(tmp_path):
    body = "\n".join(f"    x{i} = {i}" for i in range(MAX_LINES))
    (tmp_path / "long.py").write_text(f"def short():\n    return 1\n\n\ndef long():\n{body}\n")
    assert long_functions(tmp_path / "long.py") == [f"long ({MAX_LINES + 1} lines, line 5)"]
