"""Sphinx configuration of the neurofuzzy documentation.

Build: ``python -m sphinx -W -b html docs docs/_build/html`` (after ``pip install -e ".[docs]"``).

- The API reference (``api/``) is generated at build time from the lazy ``_EXPORTS`` table of
  ``neurofuzzy/__init__.py`` (every exported name, grouped by the package layer it is defined in)
  and from the modules of the ``experiments`` and ``app`` layers; nothing there is typed by hand.
- The gallery (``auto_examples/``) runs every script of ``examples/`` at build time with the quick
  arguments of ``docs/gallery_argv.py``.
- Intersphinx (links into the torch, NumPy and scikit-learn documentation) needs the internet,
  which neither CI nor the development machines have: it is off unless the environment variable
  ``NEUROFUZZY_DOCS_INTERSPHINX=1`` asks for it. Without it, a reference to a torch or NumPy name
  renders as plain code text, not as a link, and no warning is raised.
"""
from __future__ import annotations

import os
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(HERE))

import neurofuzzy  # noqa: E402  (imports neither torch nor numba)

project = "neurofuzzy"
author = "the neurofuzzy authors"
copyright = "the neurofuzzy authors, MIT licence"
release = version = neurofuzzy.__version__

extensions = [
    "sphinx.ext.autodoc",
    "sphinx.ext.autosummary",
    "sphinx.ext.napoleon",
    "sphinx.ext.mathjax",
    "sphinx.ext.viewcode",
    "myst_parser",
    "sphinx_gallery.gen_gallery",
]
source_suffix = {".rst": "restructuredtext", ".md": "markdown"}
exclude_patterns = ["_build", "Thumbs.db", ".DS_Store", "auto_examples/*.ipynb", "auto_examples/*.py",
                    "auto_examples/*.zip", "auto_examples/*.json", "auto_examples/*.md5", "sg_execution_times.rst"]
templates_path = ["_templates"]
html_theme = "furo"
html_title = f"neurofuzzy {release}"

# The docstrings are Google style (Args:, Returns:, Raises:) with a "Shape:" section of their own.
napoleon_google_docstring = True
napoleon_numpy_docstring = False
napoleon_custom_sections = ["Shape"]
napoleon_use_rtype = False
autodoc_member_order = "bysource"
autodoc_typehints = "description"
autodoc_typehints_description_target = "documented"
autodoc_default_options = {"members": True, "show-inheritance": True}
autosummary_generate = True
autosummary_imported_members = False

myst_enable_extensions = ["dollarmath", "colon_fence", "deflist"]
myst_heading_anchors = 3

# ------------------------------------------------------------------------------ intersphinx
if os.environ.get("NEUROFUZZY_DOCS_INTERSPHINX") == "1":
    extensions.append("sphinx.ext.intersphinx")
    intersphinx_mapping = {
        "python": ("https://docs.python.org/3", None),
        "torch": ("https://docs.pytorch.org/docs/stable", None),
        "numpy": ("https://numpy.org/doc/stable", None),
        "sklearn": ("https://scikit-learn.org/stable", None),
    }

# ------------------------------------------------------------------------------ gallery
sphinx_gallery_conf = {
    "examples_dirs": str(ROOT / "examples"),
    "gallery_dirs": "auto_examples",
    "filename_pattern": r".*\.py$",       # execute every example, not only plot_*.py
    "reset_argv": "gallery_argv.reset_argv",   # docs/gallery_argv.py: the quick settings
    "download_all_examples": False,
    "remove_config_comments": True,
    "within_subsection_order": "FileNameSortKey",
    "image_scrapers": ("matplotlib",),
    "matplotlib_animations": False,
    "abort_on_example_error": True,
    "min_reported_time": 1,
    "show_memory": False,
    "plot_gallery": "True",
}

# ------------------------------------------------------------------------------ API pages
import api_pages  # noqa: E402

api_pages.write(HERE / "api", neurofuzzy._EXPORTS, neurofuzzy._MODULES)


# ------------------------------------------------------------------------------ narrow fixes
def _skip_sklearn_request_methods(app, what, name, obj, skip, options):
    """scikit-learn generates ``set_fit_request``/``set_score_request`` on every estimator; their
    docstrings refer to scikit-learn's own glossary, which this site does not have."""
    if name.startswith("set_") and name.endswith("_request"):
        return True
    return None


def _escape_trailing_underscore_attributes(app, what, name, obj, options, lines):
    """``TSKRegressor``'s Attributes list two fitted attributes in one entry (``model_: …;
    history_: …``); the second ``history_`` would be read as a reST link target. Quote it."""
    if name == "neurofuzzy.TSKRegressor":
        lines[:] = [line.replace("; history_:", "; ``history_``:") for line in lines]


def _summary_without_abbreviation_stops():
    """autosummary's one-line summaries end at the first ". " that is not a known abbreviation; the
    docstrings cite "eq. (18)" and "Sec. 6", so add those to the abbreviations it knows."""
    import sphinx.ext.autosummary as autosummary

    extra = tuple(f"{pre}{word}." for word in ("eq", "eqs", "Eq", "Sec", "Fig") for pre in (" ", "("))
    autosummary.WELL_KNOWN_ABBREVIATIONS = (*autosummary.WELL_KNOWN_ABBREVIATIONS, *extra)


def setup(app):
    _summary_without_abbreviation_stops()
    app.connect("autodoc-skip-member", _skip_sklearn_request_methods)
    app.connect("autodoc-process-docstring", _escape_trailing_underscore_attributes)
