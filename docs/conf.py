"""Sphinx configuration of the tdeadrc documentation.

Everything shown is made while the site builds: the gallery examples run (a failing example
fails the build), the paper's experiments are re-run for the reproduction page, the CLI
reference is read from the argparse parser and the scenario schema from the pydantic models.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE / "_ext"))

import tdeadrc  # noqa: E402

project = "tdeadrc"
author = "the tdeadrc authors"
copyright = "the tdeadrc authors, MIT licence"
version = release = tdeadrc.__version__

extensions = [
    "myst_parser",
    "sphinx.ext.autodoc",
    "sphinx.ext.autosummary",
    "sphinx.ext.doctest",
    "sphinx.ext.mathjax",
    "numpydoc",
    "sphinx_gallery.gen_gallery",
    "sphinxarg.ext",
    "matplotlib.sphinxext.plot_directive",
    "tdeadrc_schema",
    "tdeadrc_reproduce",
    "tdeadrc_verification",
]

source_suffix = {".rst": "restructuredtext", ".md": "markdown"}
exclude_patterns = ["_build", "_generated/**/*.md", "gallery/README.txt", "**.ipynb_checkpoints"]
root_doc = "index"

myst_enable_extensions = ["dollarmath", "amsmath", "colon_fence", "deflist"]
myst_heading_anchors = 3
myst_fence_as_directive = []

html_theme = "pydata_sphinx_theme"
html_title = f"tdeadrc {release}"
html_static_path = []
templates_path = ["_templates"]
html_theme_options = {
    "navigation_depth": 2,
    "show_toc_level": 2,
    "secondary_sidebar_items": ["page-toc"],
    "footer_start": ["copyright"],
    "footer_end": [],
}
html_sidebars = {"index": []}

# -- API reference -------------------------------------------------------------------------
autosummary_generate = True
autosummary_imported_members = False
autodoc_typehints = "none"
autodoc_default_options = {"members": False}
numpydoc_show_class_members = False
numpydoc_class_members_toctree = False
numpydoc_validation_checks: set = set()
numpydoc_xref_param_type = False

# -- gallery: the examples run at build time, their figures go on the page --------------------
sphinx_gallery_conf = {
    "examples_dirs": "gallery",
    "gallery_dirs": "auto_examples",
    "filename_pattern": r"/plot_",
    "ignore_pattern": r"__init__\.py",
    "download_all_examples": False,
    "remove_config_comments": True,
    "within_subsection_order": "FileNameSortKey",
    "image_scrapers": ("matplotlib",),
    "matplotlib_animations": False,
    "show_memory": False,
    "min_reported_time": 1e9,
    "plot_gallery": "True",
    "abort_on_example_error": False,
    "only_warn_on_example_error": False,
    "capture_repr": ("_repr_html_", "__repr__"),
}

# -- figures of the concept pages (``plot`` directive: the code runs at build time) -------------
plot_include_source = True
plot_html_show_source_link = False
plot_html_show_formats = False
plot_formats = [("png", 110)]
plot_rcparams = {"figure.figsize": (7.0, 3.6), "figure.autolayout": True}
plot_pre_code = "import numpy as np\nimport matplotlib.pyplot as plt\nimport tdeadrc\n"

# -- the paper reproduction page: `tdeadrc reproduce` into _generated/reproduce ----------------
tdeadrc_reproduce_out = str(HERE / "_generated" / "reproduce")

# -- doctest of the pages' code blocks (``make docs`` runs the doctest builder too) ------------
doctest_global_setup = "import numpy as np\nimport tdeadrc\n"
doctest_test_doctest_blocks = ""

nitpicky = False
# option names such as --set must stay as typed (no en dashes)
smartquotes = False
suppress_warnings: list[str] = []
os.environ.setdefault("TDEADRC_FIGURE_CACHE", "1")
