# Sphinx configuration of the photocharge documentation site (built by scripts/docs into
# build/docs/html; every warning is an error there).
import os
import sys

project = "photocharge"
author = "the photocharge authors"
copyright = "the photocharge authors, GPL-3.0-or-later"
release = os.environ.get("PHOTOCHARGE_VERSION", "")

extensions = ["myst_parser", "sphinx.ext.autodoc", "sphinx.ext.napoleon", "breathe", "nbsphinx"]
source_suffix = {".md": "markdown", ".rst": "restructuredtext"}
myst_enable_extensions = ["dollarmath"]
myst_heading_anchors = 3
html_theme = "furo"
html_title = "photocharge"
exclude_patterns = ["_build", "**.ipynb_checkpoints"]

# The notebook is rendered with the outputs of its executed copy (scripts/docs puts it there).
nbsphinx_execute = "never"

# The C++ API: doxygen's XML of the public headers (scripts/docs runs doxygen first).
breathe_projects = {"photocharge": os.environ.get("PHOTOCHARGE_DOXYGEN_XML", "")}
breathe_default_project = "photocharge"
breathe_default_members = ("members",)

# The Python API: the built module (scripts/docs puts build/release/python first on the path).
autodoc_member_order = "bysource"
autodoc_typehints = "description"
