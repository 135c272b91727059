"""Sphinx configuration of the mgrs-fmu documentation.

Build (offline, warnings as errors), from the repository root:

    python -m sphinx -W --keep-going -b html docs docs/_build/html
"""

from __future__ import annotations

import os
import shutil
import sys
import types
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE / "_ext"))
sys.path.insert(0, str(HERE.parent))
# Plots made while the API pages import modules go to no window.
os.environ.setdefault("MPLBACKEND", "Agg")
# autosummary imports every module of a package to list it; ``python -m mgrs_fmu.cli``'s
# __main__ runs the program when imported, so an empty module marked as a mock (which
# autosummary leaves out) stands in for it.
_main = types.ModuleType("mgrs_fmu.cli.__main__")
_main.__sphinx_mock__ = True  # type: ignore[attr-defined]
sys.modules.setdefault(_main.__name__, _main)

project = "mgrs-fmu"
author = "the mgrs-fmu authors"
copyright = "the mgrs-fmu authors, BSD-3-Clause"

extensions = [
    "sphinx.ext.autodoc",
    "sphinx.ext.autosummary",
    "numpydoc",
    "myst_parser",
    "mgrs_docs",
]

source_suffix = {".rst": "restructuredtext", ".md": "markdown"}
root_doc = "index"
exclude_patterns = ["_build", "_templates", "Thumbs.db", ".DS_Store"]
templates_path = ["_templates"]

# MyST: anchors for headings (links such as data-format.md#sensor-data-file), and the
# colon fence for directives in markdown.
myst_enable_extensions = ["colon_fence"]
myst_heading_anchors = 3

# The API reference: one page per public module (autosummary, recursive), the module's
# public names only, in the order of the source.
autosummary_generate = True
# autosummary writes a page per module into api/ and never removes one: start afresh, so a
# module renamed or removed leaves no page behind.
shutil.rmtree(HERE / "api", ignore_errors=True)
autosummary_imported_members = False
autodoc_default_options = {
    "members": True,
    "undoc-members": False,
    "show-inheritance": False,
    "member-order": "bysource",
}
autodoc_typehints = "none"
autodoc_preserve_defaults = True
autoclass_content = "class"
numpydoc_show_class_members = False
numpydoc_class_members_toctree = False
numpydoc_xref_param_type = False
numpydoc_validation_checks: set[str] = set()

# Offline: no intersphinx, no MathJax (its script comes from a CDN). Math in docstrings is
# shown as its TeX source by the local 'plain' renderer.
html_math_renderer = "plain"

# Furo: a pure-Python wheel from PyPI whose CSS, JavaScript and fonts are all in the wheel
# (no CDN, no web fonts), readable on a phone, with a search that works from file://.
html_theme = "furo"
html_title = "mgrs-fmu"
html_static_path = ["_static"]
html_css_files = ["mgrs.css"]
html_show_sourcelink = False
html_copy_source = False
