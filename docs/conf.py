"""Sphinx configuration of mirrorenv's documentation (built by ``bash setup.sh docs``
into ``docs/_build``, warnings as errors; ``tests/test_docs.py`` builds it too)."""

from __future__ import annotations

import os
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE / "_ext"))
os.environ.setdefault("MPLBACKEND", "Agg")

import mirrorenv  # noqa: E402  (selects llvm_ad_rgb and registers the plugins for autodoc)

project = "mirrorenv"
author = "the mirrorenv authors"
copyright = "the mirrorenv authors, BSD-3-Clause"
release = version = mirrorenv.__version__

extensions = [
    "myst_nb",                    # Markdown pages and the notebooks (myst-parser included)
    "sphinx.ext.autodoc",
    "sphinx.ext.napoleon",
    "sphinx.ext.mathjax",
    "mirrorenv_docs",             # docs/_ext: the plugin and command-line references
]

source_suffix = {".rst": "restructuredtext", ".md": "myst-nb", ".ipynb": "myst-nb"}
root_doc = "index"
exclude_patterns = ["_build", "**/.ipynb_checkpoints", "notebooks/*.py", "notebooks/*.toml"]

# The notebooks (docs/notebooks is a link to the repository's notebooks/) are shown with
# the outputs stored in them: never executed here (the test suite executes them).
nb_execution_mode = "off"
nb_merge_streams = True
myst_enable_extensions = ["colon_fence", "dollarmath", "deflist"]
myst_heading_anchors = 3

autodoc_default_options = {"members": True, "undoc-members": False, "show-inheritance": False}
autodoc_member_order = "bysource"
autodoc_typehints = "description"
napoleon_google_docstring = False
napoleon_numpy_docstring = True

# Ambiguous short names in docstrings (``resolution`` is an attribute of several classes)
# link to none rather than fail the build; every other warning is an error (-W).
suppress_warnings = ["ref.python"]

html_theme = "furo"
html_title = "mirrorenv"
html_static_path: list[str] = []
