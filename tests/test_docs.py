"""The README's code runs as written, every exported name is documented (with examples that run),
and the results writer fills the README's headline table and the documentation's results page from
one run.

The examples of the exported classes and functions (their docstrings' ``Examples:`` sections) run
here, one test per exported name, through the standard ``doctest`` module
(``DocTestFinder().find(obj)`` with ``neurofuzzy``, ``torch`` and ``np`` as the examples'
globals, ``ELLIPSIS | NORMALIZE_WHITESPACE``), and not by pytest's ``--doctest-modules``: that
would import every module of the package, the numba kernels outside the engine that loads them and
the modules of optional extras included. They therefore run in the ordinary test command. The
examples of ``TSKRegressor`` and ``TSKClassifier`` need scikit-learn and are skipped without it."""
from __future__ import annotations

import doctest
import inspect
import json
import re
from pathlib import Path

import pytest

import neurofuzzy

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"


def _python_blocks(text: str) -> list[str]:
    return re.findall(r"^```python\n(.*?)^```", text, flags=re.S | re.M)


def test_readme_is_a_front_page_of_at_most_250_lines():
    """The README stays a front page; the rest of the documentation lives in docs/."""
    assert len(README.read_text().splitlines()) <= 250


@pytest.mark.parametrize("index", range(len(_python_blocks(README.read_text()))))
def test_readme_python_block_runs_as_written(index, tmp_path, monkeypatch, capsys):
    """Every ```python block of the README runs in a fresh namespace and prints what it says it prints."""
    if "sklearn" in _python_blocks(README.read_text())[index]:
        pytest.importorskip("sklearn")
    monkeypatch.chdir(tmp_path)
    exec(compile(_python_blocks(README.read_text())[index], f"README.md block {index}", "exec"), {"__name__": "readme"})
    assert capsys.readouterr().out.strip(), "each README example prints its result"


def test_readme_layers_example_fits_the_function():
    """The layers example of the README fits sin(x)cos(y) well below the MSE of a zero predictor (1/4)."""
    block = next(b for b in _python_blocks(README.read_text()) if "RuleMatchingLayer" in b)
    scope: dict = {}
    exec(compile(block, "README.md layers block", "exec"), scope)
    assert scope["loss"].item() < 0.25 / 20


def _documentable():
    for name in sorted(neurofuzzy._WHERE):
        value = getattr(neurofuzzy, name)
        if inspect.isclass(value) or inspect.isroutine(value):
            yield name, value


def test_every_exported_class_and_function_has_a_docstring():
    """An exported class or function without a docstring would render as an empty API entry.
    (The registries, e.g. MEMBERSHIPS, are dicts: their API entry lists their keys.)"""
    missing = [name for name, value in _documentable() if not (value.__doc__ or "").strip()]
    assert not missing, f"exported names without a docstring: {missing}"


def test_every_exported_class_and_function_has_an_examples_section():
    """Each exported class or function shows its use in an ``Examples:`` section (napoleon style),
    which the next test runs."""
    missing = [name for name, value in _documentable()
               if not re.search(r"^\s*Examples:\s*$", value.__doc__ or "", flags=re.M)]
    assert not missing, f"exported names without an Examples section: {missing}"


#: The modules of ``neurofuzzy._EXPORTS`` whose examples need an optional extra.
_EXTRA = {".fuzzy.tsk.estimator": "sklearn", ".fuzzy.tsk.classifier": "sklearn"}


@pytest.mark.parametrize("name", [n for n in sorted(neurofuzzy._WHERE) if not n.isupper()])
def test_exported_examples_run_and_pass(name, one_torch_thread):
    """The examples of every exported class and function (all but the upper-case registries) run
    under ``doctest`` and print what they say; each object has at least one."""
    if neurofuzzy._WHERE[name] in _EXTRA:
        pytest.importorskip(_EXTRA[neurofuzzy._WHERE[name]])
    import numpy
    import torch

    obj = getattr(neurofuzzy, name)
    assert inspect.isclass(obj) or inspect.isroutine(obj), f"{name} is neither a class nor a function"
    tests = doctest.DocTestFinder().find(obj, name, globs={"neurofuzzy": neurofuzzy, "torch": torch, "np": numpy})
    runner = doctest.DocTestRunner(optionflags=doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE)
    report: list[str] = []
    for test in tests:
        runner.run(test, out=report.append)
    result = runner.summarize(verbose=False)
    assert result.failed == 0, "".join(report)
    assert result.attempted >= 1, f"{name} has no examples"


def test_api_pages_list_every_exported_name(tmp_path):
    """docs/api_pages.py writes an entry for every name of neurofuzzy._EXPORTS, under its layer."""
    pytest.importorskip("sphinx")
    import importlib.util

    spec = importlib.util.spec_from_file_location("api_pages", ROOT / "docs" / "api_pages.py")
    api_pages = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(api_pages)
    api_pages.write(tmp_path, neurofuzzy._EXPORTS, neurofuzzy._MODULES)
    for module, names in neurofuzzy._EXPORTS.items():
        page = (tmp_path / f"{module.lstrip('.').split('.')[0]}.rst").read_text()
        for name in names:
            assert f"neurofuzzy.{name}" in page, (module, name)


def test_results_writer_fills_the_readme_headline_and_the_results_page(tmp_path):
    """--update-readme README.md writes the headline table into the README and the full tables
    into docs/results.md beside it, each between its markers, leaving the rest of both files alone."""
    from neurofuzzy.experiments.report.strict_json import from_strict_json
    from neurofuzzy.experiments.report.tables import (HEADLINE_END, HEADLINE_START, README_END, README_START,
                                                      markdown_tables, update_readme)

    data = from_strict_json(json.loads((ROOT / "results" / "metrics.json").read_text()))
    data = {k: data[k] for k in ("paper", "physical")}
    markdown = markdown_tables(data)
    readme = tmp_path / "README.md"
    readme.write_text(f"# x\n{HEADLINE_START}\nold headline\n{HEADLINE_END}\nmiddle\n")
    (tmp_path / "docs").mkdir()
    page = tmp_path / "docs" / "results.md"
    page.write_text(f"# Results\nintro\n{README_START}\nold tables\n{README_END}\ntail\n")
    update_readme(readme, markdown)
    head, full = readme.read_text(), page.read_text()
    assert "old headline" not in head and head.startswith("# x\n") and head.endswith(f"{HEADLINE_END}\nmiddle\n")
    assert "| fuzzy ρ=0.5 |" in head and "**paper**" not in head  # the headline only
    assert "old tables" not in full and full.startswith("# Results\nintro\n") and full.endswith(f"{README_END}\ntail\n")
    assert "**paper**" in full and "**physical**" in full and "--update-readme README.md" in full


def test_headline_table_has_a_row_for_every_controller_of_any_headline_scenario():
    """A controller that only some headline scenarios ran (the tuned presets of payload) gets its own
    row, with a dash in the columns of the scenarios without it."""
    from neurofuzzy.experiments.report.tables import headline_table

    def scenario(*labels):
        row = {"seeds": 4, "summary": {"rms_last_period": [{"median": 0.5}, {"median": 0.25}]}}
        return {"metrics": {label: row for label in labels}}

    table = headline_table({"physical": scenario("a", "b"), "payload": scenario("a", "b", "c (tuned)")})
    rows = [line for line in table.splitlines() if line.startswith("| ") and "controller" not in line]
    assert [r.split(" | ")[0] for r in rows] == ["| a", "| b", "| c (tuned)"]
    assert rows[2] == "| c (tuned) | — | 5.00e-01, 2.50e-01 |"


def test_results_writer_refuses_a_file_without_markers(tmp_path):
    """A file with neither pair of markers is refused with a ConfigError naming both."""
    from neurofuzzy.errors import ConfigError
    from neurofuzzy.experiments.report.tables import update_readme

    path = tmp_path / "notes.md"
    path.write_text("# nothing to replace\n")
    with pytest.raises(ConfigError, match="results-headline:start"):
        update_readme(path, "tables\n")
